//! Objective weights, from defaults, a JSON file or a job file's `[weights]`.

use serde::{Deserialize, Serialize};

/// Weights of every objective. Residuals are weight x quantity, so a
/// weight is "1 / (the size of error that costs 1)".
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Weights {
    /// Tool position inside the image, 1/m.
    pub position: f64,
    /// Tool axis inside the image, 1/(unit-vector difference).
    pub axis: f64,
    /// The same in overscan frames: loose, they only need continuity.
    pub overscan_position: f64,
    pub overscan_axis: f64,
    /// One-sided joint-limit penalty, 1/rad, starting `limit_margin` rad inside each limit.
    pub limit: f64,
    pub limit_margin: f64,
    /// Attraction to the rest pose, 1/rad.
    pub rest: f64,
    /// Smoothness of joint velocity (s/rad), acceleration (s^2/rad), jerk (s^3/rad); 0 turns a term off.
    pub velocity: f64,
    pub acceleration: f64,
    pub jerk: f64,
    /// One-sided penalty on joint speed beyond `velocity_limit_fraction` of each joint's limit, s/rad.
    pub velocity_limit: f64,
    pub velocity_limit_fraction: f64,
    /// Collision clearance hinge (see `[collision]`), 1/m.
    pub collision: f64,
    /// Per-joint factors on the smoothness weights (empty: all 1).
    pub dof_scale: Vec<f64>,
}

impl crate::error::Kinded for WeightError {
    fn kind(&self) -> crate::error::ErrorKind {
        crate::error::ErrorKind::Input
    }
}

impl Default for Weights {
    fn default() -> Self {
        Self {
            position: 1e3,
            axis: 30.0,
            overscan_position: 1.0,
            overscan_axis: 0.3,
            limit: 1e3,
            limit_margin: 0.1,
            rest: 1e-2,
            velocity: 1e-3,
            acceleration: 1e-3,
            jerk: 0.0,
            velocity_limit: 10.0,
            velocity_limit_fraction: 0.9,
            collision: 3e3,
            dof_scale: Vec::new(),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum WeightError {
    #[error("cannot read weights file {path}: {message}")]
    File { path: std::path::PathBuf, message: String },
    #[error("weight {name} = {value} is out of range: {range}")]
    Range { name: String, value: f64, range: &'static str },
}

const SCALARS: [&str; 13] = [
    "position",
    "axis",
    "overscan_position",
    "overscan_axis",
    "limit",
    "limit_margin",
    "rest",
    "velocity",
    "acceleration",
    "jerk",
    "velocity_limit",
    "velocity_limit_fraction",
    "collision",
];

impl Weights {
    pub fn from_file(path: &std::path::Path) -> Result<Self, WeightError> {
        let file_error = |message: String| WeightError::File { path: path.to_path_buf(), message };
        let text = std::fs::read_to_string(path).map_err(|e| file_error(e.to_string()))?;
        // By name only: serde would also read an array by position.
        let value: serde_json::Value = serde_json::from_str(&text).map_err(|e| file_error(e.to_string()))?;
        if !value.is_object() {
            return Err(file_error("expected an object of named weights, e.g. {\"axis\": 30}".into()));
        }
        let weights: Weights = serde_json::from_value(value).map_err(|e| file_error(e.to_string()))?;
        weights.validate()?;
        Ok(weights)
    }

    fn slot(&mut self, name: &str) -> Option<&mut f64> {
        Some(match name {
            "position" => &mut self.position,
            "axis" => &mut self.axis,
            "overscan_position" => &mut self.overscan_position,
            "overscan_axis" => &mut self.overscan_axis,
            "limit" => &mut self.limit,
            "limit_margin" => &mut self.limit_margin,
            "rest" => &mut self.rest,
            "velocity" => &mut self.velocity,
            "acceleration" => &mut self.acceleration,
            "jerk" => &mut self.jerk,
            "velocity_limit" => &mut self.velocity_limit,
            "velocity_limit_fraction" => &mut self.velocity_limit_fraction,
            "collision" => &mut self.collision,
            _ => return None,
        })
    }

    /// Every weight finite and non-negative; tracking and rest weights
    /// positive (the rest term keeps the Gauss-Newton matrix definite).
    pub fn validate(&self) -> Result<(), WeightError> {
        let mut copy = self.clone();
        for name in SCALARS {
            let value = *copy.slot(name).expect("every listed name has a slot");
            let positive = matches!(name, "position" | "axis" | "rest" | "overscan_position" | "overscan_axis");
            let (ok, range) = match name {
                "velocity_limit_fraction" => (value > 0.0 && value <= 1.0, "0 < value <= 1"),
                _ if positive => (value > 0.0 && value.is_finite(), "a positive finite number"),
                _ => (value >= 0.0 && value.is_finite(), "a finite number >= 0"),
            };
            if !ok {
                return Err(WeightError::Range { name: name.to_string(), value, range });
            }
        }
        for (j, &s) in self.dof_scale.iter().enumerate() {
            if !(s >= 0.0 && s.is_finite()) {
                return Err(WeightError::Range {
                    name: format!("dof_scale[{j}]"),
                    value: s,
                    range: "a finite number >= 0",
                });
            }
        }
        Ok(())
    }

    /// Frames per superblock of the band these weights give: the highest
    /// smoothness order with a positive weight (at least 1).
    pub fn frames_per_block(&self) -> usize {
        [self.velocity, self.acceleration, self.jerk].iter().rposition(|&w| w > 0.0).map_or(1, |i| i + 1)
    }

    /// Per-joint smoothness factor.
    pub fn dof_scale(&self, joint: usize) -> f64 {
        self.dof_scale.get(joint).copied().unwrap_or(1.0)
    }
}
