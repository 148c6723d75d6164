//! Image + placed workpiece -> a serpentine toolpath, one frame per pixel.

mod process;
mod serpentine;

pub use process::{PowerRange, ProcessImage, ProcessImageError, Raster};
pub use serpentine::{FrameKind, Toolpath, ToolpathError, ToolpathSpec};
