//! Outputs: atomic file sets, target tables (NPY, CSV), pictures.

mod atomic;
pub mod canvas;
mod clearance_map;
mod folder;
pub mod maps;
pub mod metrics;
mod npy;
pub mod plot;
pub mod program;
#[cfg(feature = "rerun")]
pub mod recording;
mod targets;
mod toolpath_png;

pub use atomic::{OutputError, OutputSet, StageWriter, Stamp};
pub use clearance_map::clearance_picture;
pub use folder::{MANIFEST, Manifest, abandon_staging};
pub use npy::write_npy;
pub use targets::{NpyError, TARGET_COLUMNS, read_npy, target_rows, write_csv, write_joints_csv};
pub use toolpath_png::{off_part_picture, toolpath_picture};

/// Encodes an image as PNG into `w`.
pub fn write_png<P, C>(picture: &image::ImageBuffer<P, C>, w: &mut dyn std::io::Write) -> std::io::Result<()>
where
    P: image::PixelWithColorType,
    [P::Subpixel]: image::EncodableLayout,
    C: std::ops::Deref<Target = [P::Subpixel]>,
{
    let mut buffer = std::io::Cursor::new(Vec::new());
    picture.write_to(&mut buffer, image::ImageFormat::Png).map_err(std::io::Error::other)?;
    w.write_all(buffer.get_ref())
}
