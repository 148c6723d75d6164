//! The workpiece: its mesh, its pose in the world frame, and ray casting
//! onto it (the only module that sees parry).

mod dome;
mod field;
mod field_cache;
mod fit;
mod frame;
mod mesh;
mod obstacle;
mod pose;
mod pose_text;
mod surface;

pub use dome::{Dome, DomeError};
pub use field::{DistanceField, FieldError, FieldKind, STEEPEST, SegmentContact};
pub use field_cache::FieldCache;
pub use fit::{FitError, FitReport, HeightField};
pub use frame::{PartFrame, PartFrameReport, PartOrigin, Units, UpAxis};
pub use mesh::{Mesh, MeshError, MeshProblem};
pub use obstacle::{Approach, GOLDEN_ITERATIONS, Obstacle, Role, Shape, box_distance, golden_min, segment_segment};
pub use pose::{Pose, PoseError};
pub use pose_text::{PoseText, PoseWordsError, pose_in_degrees};
pub use surface::{Footprint, Surface, SurfaceHit, SurfaceModel};
