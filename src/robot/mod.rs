//! Robot model: a serial kinematic chain from a base link to a tip link,
//! loaded from URDF, with forward kinematics and geometric Jacobians.

mod body;
mod chain;
mod kinematics;
mod reach;
mod urdf;

pub use body::{Body, Capsule, disabled_pairs};
pub use chain::{Chain, ChainJoint, ChainLink, JointKind, JointLimits, LinkCapsule, MAX_JOINTS, Tool};
pub use kinematics::{BodyFrames, JointDescription, Kinematics, ToolState};
pub use reach::Reach;
pub use urdf::load_chain;

use std::path::PathBuf;

/// Why a robot model could not be built.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    #[error("cannot read robot file {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path} is not a valid URDF: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("link '{link}' does not exist in {path} (links: {available})")]
    MissingLink { path: PathBuf, link: String, available: String },
    #[error("joint '{joint}' names link '{link}', which does not exist")]
    DanglingJoint { joint: String, link: String },
    #[error(
        "link '{link}' has two parent joints ('{first}' and '{second}'): URDF models must be trees, loops are not supported"
    )]
    Loop { link: String, first: String, second: String },
    #[error("no chain from base link '{base}' to tip link '{tip}': '{tip}' is not below '{base}'")]
    NoPath { base: String, tip: String },
    #[error(
        "joint '{joint}' is of type {kind}, which engrave does not support (revolute, continuous, prismatic and fixed are)"
    )]
    UnsupportedJoint { joint: String, kind: String },
    #[error("joint '{joint}': {what} is {value}, {expected}")]
    BadJointValue { joint: String, what: &'static str, value: f64, expected: &'static str },
    #[error("the chain from '{base}' to '{tip}' has {found} moving joints, this build needs {expected}")]
    DofMismatch { base: String, tip: String, expected: usize, found: usize },
    #[error("the chain from '{base}' to '{tip}' has no moving joint")]
    NoMovingJoint { base: String, tip: String },
    #[error(
        "the chain has locked joints (lower and upper limits equal): '{joints}'; make them fixed joints in the URDF or end the chain before them (tool.link)"
    )]
    Locked { joints: String },
    #[error(
        "the chain from '{base}' to '{tip}' has {found} moving joints; engrave solves chains of 1 to {max} (end the chain earlier with tool.link, or fix joints in the URDF)",
        max = MAX_JOINTS
    )]
    TooManyJoints { base: String, tip: String, found: usize },
    #[error("link '{link}': bad collision capsule {message}")]
    BadCapsule { link: String, message: String },
    #[error("collision capsule on link '{link}', which does not move with the chain (links that do: {available})")]
    CapsuleLink { link: String, available: String },
    #[error("cannot read the disabled collision pairs from {path}: {message}")]
    Srdf { path: PathBuf, message: String },
    #[error("joint '{0}' has no <limit> (a {1} joint needs lower, upper and velocity limits)")]
    NoLimit(String, &'static str),
    #[error("{path}: two {what}s are named '{name}'; names must be unique")]
    Duplicate { path: PathBuf, what: &'static str, name: String },
    #[error(
        "joint '{joint}' of the chain mimics joint '{master}': coupled joints are not supported; end the chain before it (tool.link) or remove the <mimic>"
    )]
    Mimic { joint: String, master: String },
}
