//! `[collision]` and `[[fixture]]`: the arm's capsules, the cell's objects
//! and how close they may come.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::{JobFileError, check, invalid};
use crate::part::{Pose, Units};

/// Whether clearance is part of the solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CollisionMode {
    /// On when the robot has capsules (from its URDF or the job).
    Auto,
    On,
    Off,
}

/// `[collision]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CollisionKeys {
    pub mode: CollisionMode,
    /// Added to every capsule radius, m.
    pub padding: f64,
    /// Clearance below which a pair costs: the arm against itself, against the cell, m.
    pub margin_self: f64,
    pub margin_world: f64,
    /// The tool head against the part, m.
    pub tool_margin: f64,
    /// Height of the floor the robot stands on, m (world frame); `None`: no floor.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub floor_z: Option<f64>,
    /// Link pairs never checked, besides neighbours and the SRDF's.
    pub ignore: Vec<[String; 2]>,
    /// Capsules that add to or replace (per link) the URDF's.
    pub capsule: Vec<CapsuleKeys>,
    /// SRDF with disabled pairs; `None`: the URDF's name with `.srdf`, if it exists.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub srdf: Option<PathBuf>,
    /// Node spacing of the distance field of mesh objects, mm.
    pub grid_mm: f64,
    /// Keep distance fields on disk between runs (`ENGRAVE_FIELD_CACHE`, else
    /// the user's cache folder) and read them back for the same mesh and grid.
    pub field_cache: bool,
}

/// `[[collision.capsule]]`: a segment a-b swept by `radius`, in the link's frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CapsuleKeys {
    pub link: String,
    pub a: [f64; 3],
    pub b: [f64; 3],
    pub radius: f64,
}

/// What a fixture is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FixtureKind {
    Box,
    Plane,
    Mesh,
}

/// `[[fixture]]`: an object of the cell, in the world frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FixtureKeys {
    pub name: String,
    #[serde(rename = "type")]
    pub kind: FixtureKind,
    /// Box sides [x, y, z], m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub size: Option<[f64; 3]>,
    /// Box centre or mesh frame, written like `part.pose`.
    #[serde(default = "identity")]
    pub pose: Pose,
    /// Plane: solid below `normal . p = offset` (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub normal: Option<[f64; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset: Option<f64>,
    /// Mesh file (OBJ or STL) and its length unit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub file: Option<PathBuf>,
    #[serde(default)]
    pub units: Units,
}

fn identity() -> Pose {
    Pose::IDENTITY
}

impl Default for CollisionKeys {
    fn default() -> Self {
        Self {
            mode: CollisionMode::Auto,
            padding: 0.01,
            margin_self: 0.02,
            margin_world: 0.03,
            tool_margin: 0.01,
            floor_z: None,
            ignore: Vec::new(),
            capsule: Vec::new(),
            srdf: None,
            grid_mm: 4.0,
            field_cache: true,
        }
    }
}

/// The sample cell's clamp: a block at the dome's rim, where the forearm
/// passes when nothing keeps it away.
pub fn sample_fixtures() -> Vec<FixtureKeys> {
    vec![FixtureKeys {
        name: "clamp".into(),
        kind: FixtureKind::Box,
        size: Some(super::sample::SAMPLE_CLAMP_SIZE),
        pose: super::sample::SAMPLE_CLAMP_POSE,
        normal: None,
        offset: None,
        file: None,
        units: Units::M,
    }]
}

impl CollisionKeys {
    pub(super) fn validate(&self) -> Result<(), JobFileError> {
        for (key, value, what) in [
            ("collision.padding", self.padding, ">= 0"),
            ("collision.margin_self", self.margin_self, "> 0"),
            ("collision.margin_world", self.margin_world, "> 0"),
            ("collision.tool_margin", self.tool_margin, "> 0"),
        ] {
            let ok = value.is_finite() && if what == ">= 0" { value >= 0.0 } else { value > 0.0 };
            check(ok, key, value, &format!("must be a number of metres {what}"))?;
        }
        if let Some(z) = self.floor_z {
            check(z.is_finite(), "collision.floor_z", z, "must be a finite height in metres")?;
        }
        let grid = self.grid_mm;
        check(grid.is_finite() && (0.5..=100.0).contains(&grid), "collision.grid_mm", grid, "must be 0.5 to 100 mm")?;
        for (i, c) in self.capsule.iter().enumerate() {
            let key = format!("collision.capsule[{i}]");
            for v in c.a.iter().chain(&c.b) {
                check(v.is_finite(), &format!("{key}.a/b"), *v, "must be finite [x, y, z] in metres")?;
            }
            check(c.radius.is_finite() && c.radius >= 0.0, &format!("{key}.radius"), c.radius, "must be metres >= 0")?;
        }
        Ok(())
    }
}

pub(super) fn validate_fixtures(fixtures: &[FixtureKeys]) -> Result<(), JobFileError> {
    for (i, f) in fixtures.iter().enumerate() {
        let key = |name: &str| format!("fixture[{i}].{name}");
        for (name, value) in ["x", "y", "z", "roll", "pitch", "yaw"].into_iter().zip(f.pose.to_array()) {
            check(value.is_finite(), &key(&format!("pose.{name}")), value, "must be a finite number")?;
        }
        match f.kind {
            FixtureKind::Box => {
                let Some(size) = f.size else {
                    return Err(invalid(&key("size"), "none", "a box needs size = [x, y, z] in metres"));
                };
                for v in size {
                    check(v.is_finite() && v > 0.0, &key("size"), v, "must be [x, y, z], positive metres")?;
                }
            }
            FixtureKind::Plane => {
                let normal = f.normal.unwrap_or([0.0, 0.0, 0.0]);
                let length = normal.iter().map(|v| v * v).sum::<f64>().sqrt();
                if !(length.is_finite() && length > 1e-9) {
                    let value = toml::Value::from(normal.to_vec());
                    return Err(invalid(&key("normal"), value, "a plane needs a nonzero normal [x, y, z]"));
                }
                let offset = f.offset.unwrap_or(0.0);
                check(offset.is_finite(), &key("offset"), offset, "must be a finite number of metres")?;
            }
            FixtureKind::Mesh => {
                if f.file.is_none() {
                    return Err(invalid(&key("file"), "none", "a mesh fixture needs file = \"clamp.stl\""));
                }
            }
        }
    }
    Ok(())
}
