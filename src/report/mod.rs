//! Outputs: atomic file sets, target tables (NPY, CSV), pictures.

mod atomic;
pub mod canvas;
mod targets;
mod toolpath_png;

pub use atomic::{OutputError, OutputSet};
pub use targets::{TARGET_COLUMNS, target_rows, write_csv, write_npy};
pub use toolpath_png::toolpath_picture;
