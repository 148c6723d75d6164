//! engrave: image + curved workpiece -> serpentine toolpath -> whole-trajectory IK.

pub mod robot;
pub mod part;
pub mod progress;
pub mod toolpath;
pub mod report;
