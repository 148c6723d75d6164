//! The workpiece: its mesh, its pose in the world frame, and ray casting
//! onto it (the only module that sees parry).

mod dome;
mod fit;
mod frame;
mod mesh;
mod pose;
mod pose_text;
mod surface;

pub use dome::{Dome, DomeError};
pub use fit::{FitError, FitReport, HeightField};
pub use frame::{PartFrame, PartFrameReport, PartOrigin, Units, UpAxis};
pub use mesh::{Mesh, MeshError, MeshProblem};
pub use pose::{Pose, PoseError};
pub use pose_text::{PoseText, PoseWordsError, pose_in_degrees};
pub use surface::{Footprint, Surface, SurfaceHit, SurfaceModel};
