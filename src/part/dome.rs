//! The sample workpiece: a spherical-cap panel over a rectangular footprint.

use nalgebra::{Point3, Vector3};

use super::{Mesh, MeshProblem};

/// A spherical cap of radius `radius` cut to `width` x `depth` (metres),
/// apex at the local origin, up axis +z, meshed with `cells_x` x `cells_y` quads.
#[derive(Debug, Clone, Copy)]
pub struct Dome {
    pub radius: f64,
    pub width: f64,
    pub depth: f64,
    pub cells_x: usize,
    pub cells_y: usize,
}

#[derive(Debug, thiserror::Error)]
pub enum DomeError {
    #[error("dome {what} is {value}, expected {expected}")]
    Parameter { what: &'static str, value: f64, expected: &'static str },
    #[error("dome mesh is invalid: {0}")]
    Mesh(#[from] MeshProblem),
}

impl Default for Dome {
    fn default() -> Self {
        Self { radius: 0.6, width: 0.40, depth: 0.32, cells_x: 80, cells_y: 64 }
    }
}

impl Dome {
    fn check(&self) -> Result<(), DomeError> {
        let half_diagonal = 0.5 * self.width.hypot(self.depth);
        let checks = [
            ("width", self.width, self.width > 0.0 && self.width.is_finite(), "a positive length"),
            ("depth", self.depth, self.depth > 0.0 && self.depth.is_finite(), "a positive length"),
            (
                "radius",
                self.radius,
                self.radius > half_diagonal && self.radius.is_finite(),
                "larger than half the footprint diagonal",
            ),
            ("cells_x", self.cells_x as f64, self.cells_x >= 1 && self.cells_x <= 4096, "1..=4096"),
            ("cells_y", self.cells_y as f64, self.cells_y >= 1 && self.cells_y <= 4096, "1..=4096"),
        ];
        for (what, value, ok, expected) in checks {
            if !ok {
                return Err(DomeError::Parameter { what, value, expected });
            }
        }
        Ok(())
    }

    /// The mesh, with the sphere's exact normals at the vertices.
    pub fn mesh(&self) -> Result<Mesh, DomeError> {
        self.check()?;
        let (nx, ny) = (self.cells_x, self.cells_y);
        let r = self.radius;
        let mut vertices = Vec::with_capacity((nx + 1) * (ny + 1));
        let mut normals = Vec::with_capacity(vertices.capacity());
        for j in 0..=ny {
            let y = self.depth * (j as f64 / ny as f64 - 0.5);
            for i in 0..=nx {
                let x = self.width * (i as f64 / nx as f64 - 0.5);
                let z = (r * r - x * x - y * y).sqrt() - r;
                vertices.push(Point3::new(x, y, z));
                normals.push(Vector3::new(x, y, z + r) / r);
            }
        }
        let index = |i: usize, j: usize| (j * (nx + 1) + i) as u32;
        let mut triangles = Vec::with_capacity(2 * nx * ny);
        for j in 0..ny {
            for i in 0..nx {
                // Counter-clockwise seen from above: normals face +z.
                triangles.push([index(i, j), index(i + 1, j), index(i + 1, j + 1)]);
                triangles.push([index(i, j), index(i + 1, j + 1), index(i, j + 1)]);
            }
        }
        Ok(Mesh::new(vertices, triangles, Some(normals))?)
    }
}
