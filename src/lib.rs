//! engrave: image + curved workpiece -> serpentine toolpath -> whole-trajectory IK.

pub mod band;
pub mod part;
pub mod plan;
pub mod progress;
pub mod report;
pub mod robot;
pub mod sample;
pub mod solve;
pub mod toolpath;
