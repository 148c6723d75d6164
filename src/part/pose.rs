use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};

/// A placement in the world (cell) frame: translation in metres,
/// then rotation Rz(yaw) Ry(pitch) Rx(roll) in radians (the URDF convention).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pose {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub roll: f64,
    pub pitch: f64,
    pub yaw: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum PoseError {
    #[error("a pose needs 6 comma-separated numbers x,y,z,roll,pitch,yaw (m, m, m, rad, rad, rad); got {0} in '{1}'")]
    Count(usize, String),
    #[error("pose {field} is '{text}', expected a finite number")]
    Value { field: &'static str, text: String },
}

const FIELDS: [&str; 6] = ["x", "y", "z", "roll", "pitch", "yaw"];

impl Pose {
    /// The placed frame coincides with the world frame.
    pub const IDENTITY: Pose = Pose { x: 0.0, y: 0.0, z: 0.0, roll: 0.0, pitch: 0.0, yaw: 0.0 };

    pub fn isometry(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(self.x, self.y, self.z),
            UnitQuaternion::from_euler_angles(self.roll, self.pitch, self.yaw),
        )
    }

    pub fn to_array(&self) -> [f64; 6] {
        [self.x, self.y, self.z, self.roll, self.pitch, self.yaw]
    }
}

impl std::str::FromStr for Pose {
    type Err = PoseError;

    fn from_str(text: &str) -> Result<Self, PoseError> {
        let parts: Vec<&str> = text.split(',').map(str::trim).collect();
        if parts.len() != 6 {
            return Err(PoseError::Count(parts.len(), text.to_string()));
        }
        let mut v = [0.0; 6];
        for (i, part) in parts.iter().enumerate() {
            v[i] = part
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| PoseError::Value { field: FIELDS[i], text: part.to_string() })?;
        }
        let [x, y, z, roll, pitch, yaw] = v;
        Ok(Self { x, y, z, roll, pitch, yaw })
    }
}

impl std::fmt::Display for Pose {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let [x, y, z, r, p, w] = self.to_array();
        write!(f, "{x},{y},{z},{r},{p},{w}")
    }
}
