//! Derating of a robot's rate limits: the fractions of them a program may use.

use super::JointRateLimits;

/// Fractions of each joint's URDF velocity, acceleration and jerk limits
/// that the retimed program may use (1: the full limits).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LimitScale {
    pub velocity_scale: f64,
    pub acceleration_scale: f64,
    pub jerk_scale: f64,
}

impl Default for LimitScale {
    fn default() -> Self {
        Self { velocity_scale: 1.0, acceleration_scale: 1.0, jerk_scale: 1.0 }
    }
}

impl LimitScale {
    pub fn apply(&self, mut limits: JointRateLimits) -> JointRateLimits {
        for (values, scale) in [
            (&mut limits.velocity, self.velocity_scale),
            (&mut limits.acceleration, self.acceleration_scale),
            (&mut limits.jerk, self.jerk_scale),
        ] {
            values.iter_mut().for_each(|v| *v *= scale);
        }
        limits
    }
}
