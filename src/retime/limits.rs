//! The rate limits a program may use: the robot's, or per-joint values of
//! the job instead, then derated by fractions.

use super::JointRateLimits;

/// `[limits]` of a job: per-joint velocity (rad/s), acceleration (rad/s^2)
/// and jerk (rad/s^3) limits that replace the robot's (one value per chain
/// joint, one value for all, or none: the robot's own), and the fractions
/// of them that the retimed program may use (1: the full limits).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LimitSettings {
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub velocity: Vec<f64>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub acceleration: Vec<f64>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub jerk: Vec<f64>,
    pub velocity_scale: f64,
    pub acceleration_scale: f64,
    pub jerk_scale: f64,
}

impl Default for LimitSettings {
    fn default() -> Self {
        Self {
            velocity: Vec::new(),
            acceleration: Vec::new(),
            jerk: Vec::new(),
            velocity_scale: 1.0,
            acceleration_scale: 1.0,
            jerk_scale: 1.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("limits.{key} has {got} values; the robot has {joints} joints (give one per joint, or one for all)")]
pub struct LimitsError {
    pub key: &'static str,
    pub got: usize,
    pub joints: usize,
}

impl LimitSettings {
    /// The limits of a robot whose own are `robot`: the job's values where
    /// it gives them, then the fractions.
    pub fn apply(&self, mut robot: JointRateLimits) -> Result<JointRateLimits, LimitsError> {
        for (key, given, values, scale) in [
            ("velocity", &self.velocity, &mut robot.velocity, self.velocity_scale),
            ("acceleration", &self.acceleration, &mut robot.acceleration, self.acceleration_scale),
            ("jerk", &self.jerk, &mut robot.jerk, self.jerk_scale),
        ] {
            let joints = values.len();
            match given.len() {
                0 => {}
                1 => values.iter_mut().for_each(|v| *v = given[0]),
                n if n == joints => values.copy_from_slice(given),
                got => return Err(LimitsError { key, got, joints }),
            }
            values.iter_mut().for_each(|v| *v *= scale);
        }
        Ok(robot)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_job_replaces_the_robots_limits_then_derates_them() {
        let robot = JointRateLimits {
            velocity: vec![2.0, 3.0],
            acceleration: vec![f64::INFINITY; 2],
            jerk: vec![f64::INFINITY; 2],
        };
        let job =
            LimitSettings { acceleration: vec![10.0], jerk: vec![100.0, 200.0], jerk_scale: 0.5, ..Default::default() };
        let limits = job.apply(robot.clone()).unwrap();
        assert_eq!(
            (limits.velocity, limits.acceleration, limits.jerk),
            (vec![2.0, 3.0], vec![10.0; 2], vec![50.0, 100.0])
        );
        let wrong = LimitSettings { jerk: vec![1.0, 2.0, 3.0], ..Default::default() };
        assert_eq!(wrong.apply(robot).unwrap_err(), LimitsError { key: "jerk", got: 3, joints: 2 });
    }
}
