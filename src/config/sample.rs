//! The built-in sample job's values: the Franka FR3, the domed panel and the
//! sample image, placed so that every pixel is reachable with the joints
//! well clear of their limits.

use std::path::{Path, PathBuf};

use crate::part::Pose;

/// Overscan frames per row end.
pub const SAMPLE_OVERSCAN: u32 = 16;
/// Frame rate, Hz.
pub const SAMPLE_RATE_HZ: f64 = 120.0;
/// Output directory.
pub const SAMPLE_OUTPUT_DIR: &str = "out";
/// The FR3 URDF's tool link.
pub const SAMPLE_TIP: &str = "tool";

/// The panel turned 90 degrees (long side across the robot) and tilted 0.2
/// rad about that side, apex 0.50 m in front of the base at z = 0.25 m
/// (with the panel flat at 0.45 m, joints 2 and 4 run into their limits in
/// the rows nearest the base).
pub const SAMPLE_POSE: Pose =
    Pose { x: 0.50, y: 0.0, z: 0.25, roll: 0.2, pitch: 0.0, yaw: std::f64::consts::FRAC_PI_2 };

/// A built-in sample file, found in `./parts` or in the source tree the
/// binary was built from.
pub fn sample_path(relative: &str) -> PathBuf {
    let local = Path::new("parts").join(relative);
    if local.exists() { local } else { Path::new(env!("CARGO_MANIFEST_DIR")).join("parts").join(relative) }
}

pub fn sample_robot() -> PathBuf {
    sample_path("robots/fr3.urdf")
}

pub fn sample_part() -> PathBuf {
    sample_path("workpieces/dome.obj")
}

pub fn sample_image() -> PathBuf {
    sample_path("images/engrave-sample.png")
}

/// The sample cell's clamp: sides [x, y, z] in metres, and its centre. It
/// stands on the dome's table (z 0.16 to 0.28) 12 cm beside its -y edge,
/// where the flange turns at the rows' left ends: without the clearance
/// terms the 1152x912 program passes link 7 1.5 mm into it.
pub const SAMPLE_CLAMP_SIZE: [f64; 3] = [0.06, 0.10, 0.12];
pub const SAMPLE_CLAMP_POSE: Pose = Pose { x: 0.44, y: -0.37, z: 0.22, roll: 0.0, pitch: 0.0, yaw: 0.0 };
