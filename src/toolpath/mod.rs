//! Image + placed workpiece -> a serpentine toolpath, one frame per pixel.

mod frame_map;
mod off_part;
mod placement;
mod process;
mod serpentine;

pub use frame_map::{FrameKind, FrameMap};
pub use off_part::{OffPart, OffPartView};
pub use placement::{ImageSize, Placement, PlacementSpec};
pub use process::{PowerRange, ProcessImage, ProcessImageError, Raster};
pub use serpentine::{OffPartPolicy, Toolpath, ToolpathError, ToolpathSpec};
