//! Where each frame of a serpentine program sits on the raster: pixel ->
//! frame, frame -> raster cell, and which frames are image pixels. Rows
//! alternate direction (even rows left to right); each row carries
//! `overscan` turnaround frames beyond both ends.

/// What produced a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameKind {
    /// An image pixel: tracked tightly, carries its process value.
    Pixel,
    /// A turnaround frame beyond a row end: power 0, tracked loosely.
    Overscan,
}

/// The serpentine frame order of one program over a raster.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FrameMap {
    pub width: usize,
    pub height: usize,
    /// Frames beyond each row end, on both sides.
    pub overscan: usize,
}

impl FrameMap {
    pub fn frames_per_row(&self) -> usize {
        self.width + 2 * self.overscan
    }

    pub fn frames(&self) -> usize {
        self.height * self.frames_per_row()
    }

    /// The frame of image pixel (row, col).
    pub fn frame(&self, row: usize, col: usize) -> usize {
        let along = if row.is_multiple_of(2) { col } else { self.width - 1 - col };
        row * self.frames_per_row() + self.overscan + along
    }

    /// The raster cell of `frame`: its row and column; overscan columns are
    /// negative or >= width.
    pub fn cell(&self, frame: usize) -> (u32, i64) {
        let per_row = self.frames_per_row();
        let (row, along) = (frame / per_row, (frame % per_row) as i64);
        let col = if row.is_multiple_of(2) {
            along - self.overscan as i64
        } else {
            self.width as i64 - 1 + self.overscan as i64 - along
        };
        (row as u32, col)
    }

    pub fn kind(&self, frame: usize) -> FrameKind {
        let along = frame % self.frames_per_row();
        if along >= self.overscan && along < self.overscan + self.width {
            FrameKind::Pixel
        } else {
            FrameKind::Overscan
        }
    }

    pub fn in_image(&self, frame: usize) -> bool {
        self.kind(frame) == FrameKind::Pixel
    }

    /// One flag per frame: is it an image pixel.
    pub fn image_mask(&self) -> Vec<bool> {
        (0..self.frames()).map(|f| self.in_image(f)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixels_and_frames_map_both_ways() {
        for (width, height, overscan) in [(5, 4, 2), (1, 3, 3), (4, 1, 0), (7, 2, 1)] {
            let map = FrameMap { width, height, overscan };
            let mut seen = vec![false; map.frames()];
            for row in 0..height {
                for col in 0..width {
                    let f = map.frame(row, col);
                    assert_eq!(map.cell(f), (row as u32, col as i64), "{map:?} pixel {row},{col}");
                    assert!(map.in_image(f) && !seen[f]);
                    seen[f] = true;
                }
            }
            // Every other frame is overscan, outside the image columns, on its own row.
            for (f, pixel) in seen.iter().enumerate() {
                let (row, col) = map.cell(f);
                assert_eq!(row as usize, f / map.frames_per_row());
                assert_eq!(*pixel, (0..width as i64).contains(&col), "{map:?} frame {f}");
                assert_eq!(map.in_image(f), *pixel);
            }
            assert_eq!(map.image_mask().iter().filter(|&&p| p).count(), width * height);
        }
        // Serpentine: the second row runs right to left, its overscan first beyond the right end.
        let map = FrameMap { width: 3, height: 2, overscan: 1 };
        let cols: Vec<i64> = (0..map.frames()).map(|f| map.cell(f).1).collect();
        assert_eq!(cols, [-1, 0, 1, 2, 3, 3, 2, 1, 0, -1]);
    }
}
