//! A pose as people type it: `X Y Z ROLL PITCH YAW`, metres, then degrees
//! (the `repose` command `pose`, `search-pose --candidates` lines, what
//! `show` prints).

use super::Pose;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseWordsError {
    #[error("pose takes 6 numbers X Y Z (m) ROLL PITCH YAW (deg), got {got} argument{}", if *.got == 1 { "" } else { "s" })]
    Count { got: usize },
    #[error("pose: '{token}' is not a finite number")]
    Number { token: String },
}

/// `X Y Z ROLL PITCH YAW`: metres, then degrees.
pub fn pose_in_degrees(words: &[&str]) -> Result<Pose, PoseWordsError> {
    if words.len() != 6 {
        return Err(PoseWordsError::Count { got: words.len() });
    }
    let mut v = [0.0; 6];
    for (value, word) in v.iter_mut().zip(words) {
        *value = word
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| PoseWordsError::Number { token: crate::error::shorten(word) })?;
    }
    let [roll, pitch, yaw] = [v[3], v[4], v[5]].map(f64::to_radians);
    Ok(Pose { x: v[0], y: v[1], z: v[2], roll, pitch, yaw })
}

/// A pose as [`pose_in_degrees`] reads it: metres, then degrees.
pub struct PoseText<'a>(pub &'a Pose);

impl std::fmt::Display for PoseText<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let p = self.0;
        let [roll, pitch, yaw] = [p.roll, p.pitch, p.yaw].map(f64::to_degrees);
        write!(
            f,
            "{} {} {} {} {} {}",
            short(p.x, 6),
            short(p.y, 6),
            short(p.z, 6),
            short(roll, 4),
            short(pitch, 4),
            short(yaw, 4)
        )
    }
}

/// `v` with at most `decimals` decimals, trailing zeros dropped.
fn short(v: f64, decimals: usize) -> String {
    let text = format!("{v:.decimals$}");
    let text = if text.contains('.') { text.trim_end_matches('0').trim_end_matches('.') } else { &text };
    if text == "-0" { "0".into() } else { text.into() }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pose_typed_in_degrees_reads_back_as_it_prints() {
        let pose = Pose { x: 0.5, y: 0.0, z: 0.25, roll: 0.2, pitch: 0.0, yaw: std::f64::consts::FRAC_PI_2 };
        let text = PoseText(&pose).to_string();
        assert_eq!(text, "0.5 0 0.25 11.4592 0 90");
        let words: Vec<&str> = text.split(' ').collect();
        let back = pose_in_degrees(&words).unwrap();
        assert!((back.roll - pose.roll).abs() < 1e-5 && (back.yaw - pose.yaw).abs() < 1e-9);
        assert_eq!(pose_in_degrees(&["1"; 5]), Err(PoseWordsError::Count { got: 5 }));
        let nan = pose_in_degrees(&["0", "0", "0", "0", "0", "nan"]).unwrap_err();
        assert_eq!(nan.to_string(), "pose: 'nan' is not a finite number");
    }
}
