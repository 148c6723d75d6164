//! Raster images -> process values (laser power, spindle feed) in [0, 1].

use std::path::{Path, PathBuf};

use image::imageops::FilterType;

/// Raster size in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Raster {
    pub width: u32,
    pub height: u32,
}

impl Raster {
    pub fn pixels(&self) -> usize {
        self.width as usize * self.height as usize
    }
}

impl std::fmt::Display for Raster {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}x{}", self.width, self.height)
    }
}

impl std::str::FromStr for Raster {
    type Err = ProcessImageError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let bad = || ProcessImageError::RasterSyntax(text.to_string());
        let (w, h) = text.split_once(['x', 'X']).ok_or_else(bad)?;
        let width: u32 = w.trim().parse().map_err(|_| bad())?;
        let height: u32 = h.trim().parse().map_err(|_| bad())?;
        if width == 0 || height == 0 {
            return Err(bad());
        }
        Ok(Self { width, height })
    }
}

/// Process value range: white pixels map to `min`, black to `max`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct PowerRange {
    pub min: f64,
    pub max: f64,
}

impl Default for PowerRange {
    fn default() -> Self {
        Self { min: 0.0, max: 1.0 }
    }
}

impl PowerRange {
    /// The rule every power range obeys.
    pub const ALLOWED: &'static str = "0 <= MIN <= MAX <= 1";

    /// `None` unless 0 <= min <= max <= 1.
    pub fn new(min: f64, max: f64) -> Option<Self> {
        ((0.0..=1.0).contains(&min) && (0.0..=1.0).contains(&max) && min <= max).then_some(Self { min, max })
    }
}

impl std::str::FromStr for PowerRange {
    type Err = ProcessImageError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let bad = || ProcessImageError::PowerSyntax(text.to_string());
        let (lo, hi) = text.split_once(',').ok_or_else(bad)?;
        let min: f64 = lo.trim().parse().map_err(|_| bad())?;
        let max: f64 = hi.trim().parse().map_err(|_| bad())?;
        Self::new(min, max).ok_or_else(bad)
    }
}

impl std::fmt::Display for PowerRange {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{},{}", self.min, self.max)
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ProcessImageError {
    #[error("cannot read image {path}: {message}")]
    Read { path: PathBuf, message: String },
    #[error("image {path} is empty ({width}x{height} pixels)")]
    Empty { path: PathBuf, width: u32, height: u32 },
    #[error("raster '{0}' is not WIDTHxHEIGHT with both at least 1 (e.g. 1152x912)")]
    RasterSyntax(String),
    #[error("power range '{0}' is not MIN,MAX with 0 <= MIN <= MAX <= 1 (e.g. 0,1)")]
    PowerSyntax(String),
}

/// Per-pixel process values in [0, 1], row-major, row 0 at the image top.
#[derive(Debug, Clone)]
pub struct ProcessImage {
    pub raster: Raster,
    pub values: Vec<f64>,
}

impl ProcessImage {
    /// The pixel size of an image file, read from its header.
    pub fn dimensions(path: &Path) -> Result<Raster, ProcessImageError> {
        let (width, height) = image::image_dimensions(path)
            .map_err(|e| ProcessImageError::Read { path: path.to_path_buf(), message: e.to_string() })?;
        if width == 0 || height == 0 {
            return Err(ProcessImageError::Empty { path: path.to_path_buf(), width, height });
        }
        Ok(Raster { width, height })
    }

    /// Loads any image the `image` crate reads, optionally resampled to
    /// `raster`, and maps luminance to power: dark pixels burn more.
    pub fn load(
        path: &Path,
        raster: Option<Raster>,
        power: PowerRange,
        invert: bool,
    ) -> Result<Self, ProcessImageError> {
        let read_error = |message: String| ProcessImageError::Read { path: path.to_path_buf(), message };
        let decoded = image::ImageReader::open(path)
            .map_err(|e| read_error(e.to_string()))?
            .with_guessed_format()
            .map_err(|e| read_error(e.to_string()))?
            .decode()
            .map_err(|e| read_error(e.to_string()))?;
        if decoded.width() == 0 || decoded.height() == 0 {
            return Err(ProcessImageError::Empty {
                path: path.to_path_buf(),
                width: decoded.width(),
                height: decoded.height(),
            });
        }
        // Transparent pixels are the white of the part: composited onto white, they get no power.
        let mut luma = if decoded.color().has_alpha() {
            let la = decoded.to_luma_alpha32f();
            image::ImageBuffer::from_fn(la.width(), la.height(), |x, y| {
                let [l, a] = la.get_pixel(x, y).0;
                image::Luma([l * a + (1.0 - a)])
            })
        } else {
            decoded.to_luma32f()
        };
        if let Some(r) = raster
            && (r.width, r.height) != luma.dimensions()
        {
            luma = image::imageops::resize(&luma, r.width, r.height, FilterType::Triangle);
        }
        Ok(Self::from_luma(&luma, power, invert))
    }

    /// Maps a luminance image (0 black .. 1 white) to process values.
    pub fn from_luma(luma: &image::ImageBuffer<image::Luma<f32>, Vec<f32>>, power: PowerRange, invert: bool) -> Self {
        let span = power.max - power.min;
        let values = luma
            .pixels()
            .map(|p| {
                let darkness = 1.0 - (p.0[0] as f64).clamp(0.0, 1.0);
                let v = if invert { 1.0 - darkness } else { darkness };
                power.min + span * v
            })
            .collect();
        Self { raster: Raster { width: luma.width(), height: luma.height() }, values }
    }

    pub fn value(&self, row: u32, col: u32) -> f64 {
        self.values[row as usize * self.raster.width as usize + col as usize]
    }
}
