//! engrave: image + curved workpiece -> serpentine toolpath -> whole-trajectory IK.

pub mod band;
pub mod job;
pub mod jobfile;
pub mod part;
pub mod plan;
pub mod problem;
pub mod progress;
pub mod report;
pub mod repose;
pub mod retime;
pub mod robot;
pub mod run;
pub mod sample;
pub mod search;
pub mod solve;
pub mod toolpath;
