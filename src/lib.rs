//! engrave: image + curved workpiece -> serpentine toolpath -> whole-trajectory IK.
//!
//! Layers, top to bottom: the binary's CLI -> [`pipeline`] (plan -> problem
//! -> solve -> retime -> outputs, shared by every command) -> the core
//! ([`robot`], [`part`], [`toolpath`], [`problem`], [`band`], [`solve`],
//! [`retime`], [`report`]). [`config`] is the job schema: plain data that
//! the pipeline reads. `tests/layers.rs` checks the arrows.

pub mod band;
pub mod cache;
pub mod config;
pub mod diff;
pub mod error;
pub mod memory;
pub mod part;
pub mod pipeline;
pub mod problem;
pub mod progress;
pub mod report;
pub mod retime;
pub mod robot;
pub mod sample;
pub mod solve;
#[cfg(test)]
mod testing;
pub mod toolpath;

pub use error::ErrorKind;
