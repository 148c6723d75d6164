//! The placed workpiece: ray casting with parry's BVH says where the part
//! is; its points and normals come from a smooth surface fitted to the
//! mesh (continuous curvature: the joint path sees the part, not its
//! triangles), or, for comparison, from the triangles themselves with
//! normals interpolated from the vertex normals.

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d_f64::math::Vector as PVector;
use parry3d_f64::query::Ray;
use parry3d_f64::shape::{CompositeShapeRef, TriMesh};

use super::{FitError, FitReport, HeightField, Mesh, MeshError, MeshProblem, Pose};

/// The part's extent seen along its up axis (local +z), in metres.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Footprint {
    pub x_min: f64,
    pub x_max: f64,
    pub y_min: f64,
    pub y_max: f64,
    pub z_top: f64,
}

impl Footprint {
    pub fn width(&self) -> f64 {
        self.x_max - self.x_min
    }
    pub fn depth(&self) -> f64 {
        self.y_max - self.y_min
    }
}

/// Where a ray met the surface, in the world frame.
#[derive(Debug, Clone, Copy)]
pub struct SurfaceHit {
    pub point: Point3<f64>,
    /// Unit outward normal, facing the side the ray came from.
    pub normal: Vector3<f64>,
    pub triangle: u32,
}

/// Where target points and normals come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SurfaceModel {
    /// A C2 height field fitted to the mesh's upward-facing vertices.
    #[default]
    Smooth,
    /// The triangles, with barycentric vertex normals (C0 across edges).
    Mesh,
}

/// Knot spacing of the smooth surface, in mean edge lengths of the mesh.
const KNOT_EDGES: f64 = 2.5;
/// Triangles steeper than this (normal z below it) are walls, not the surface to engrave.
const UPWARD: f64 = 0.2;

/// A workpiece mesh placed in the world frame, ready for ray casts.
pub struct Surface {
    mesh: Mesh,
    shape: TriMesh,
    placement: Isometry3<f64>,
    footprint: Footprint,
    fit: Option<HeightField>,
}

impl Surface {
    pub fn new(mesh: Mesh, pose: &Pose, source: &std::path::Path) -> Result<Self, MeshError> {
        let vertices = mesh.vertices.iter().map(|p| PVector::new(p.x, p.y, p.z)).collect();
        let shape = TriMesh::new(vertices, mesh.triangles.clone())
            .map_err(|_| MeshError::Invalid { path: source.to_path_buf(), problem: MeshProblem::Empty })?;
        let (lo, hi) = mesh.bounds();
        let footprint = Footprint { x_min: lo.x, x_max: hi.x, y_min: lo.y, y_max: hi.y, z_top: hi.z };
        Ok(Self { mesh, shape, placement: pose.isometry(), footprint, fit: None })
    }

    /// This surface with its points and normals from a smooth height field
    /// fitted to the vertices of the triangles seen from above (a solid's
    /// walls and underside are left out).
    pub fn with_fit(mut self) -> Result<(Self, FitReport), FitError> {
        let mut used = vec![false; self.mesh.vertices.len()];
        let (mut edges, mut edge_count) = (0.0, 0usize);
        for (index, corners) in self.mesh.triangles.iter().enumerate() {
            let [a, b, c] = corners.map(|i| self.mesh.vertices[i as usize]);
            let normal = (b - a).cross(&(c - a));
            if normal.z.abs() <= UPWARD * normal.norm() {
                continue;
            }
            let centroid = (a.coords + b.coords + c.coords) / 3.0;
            if self.cast_triangle(centroid.x, centroid.y).is_some_and(|(t, _)| t != index as u32) {
                continue;
            }
            for i in corners {
                used[*i as usize] = true;
            }
            edges += (b - a).norm() + (c - b).norm() + (a - c).norm();
            edge_count += 3;
        }
        let points: Vec<Point3<f64>> =
            self.mesh.vertices.iter().zip(&used).filter(|(_, u)| **u).map(|(p, _)| *p).collect();
        let f = self.footprint;
        let spacing = KNOT_EDGES * edges / edge_count.max(1) as f64;
        let spacing = if spacing > 0.0 { spacing } else { f.width().max(f.depth()) };
        let (fit, report) = HeightField::fit(&points, [f.x_min, f.x_max], [f.y_min, f.y_max], spacing)?;
        self.fit = Some(fit);
        Ok((self, report))
    }

    /// The triangle a ray down the up axis through local (x, y) meets first, and where.
    fn cast_triangle(&self, x: f64, y: f64) -> Option<(u32, Point3<f64>)> {
        let f = &self.footprint;
        let clearance = 1.0 + f.width() + f.depth();
        let origin = PVector::new(x, y, f.z_top + clearance);
        let ray = Ray::new(origin, PVector::new(0.0, 0.0, -1.0));
        let (triangle, hit) = CompositeShapeRef(&self.shape).cast_local_ray_and_get_normal(&ray, f64::MAX, false)?;
        Some((triangle, Point3::new(x, y, origin.z - hit.time_of_impact)))
    }

    pub fn footprint(&self) -> Footprint {
        self.footprint
    }

    pub fn mesh(&self) -> &Mesh {
        &self.mesh
    }

    pub fn placement(&self) -> &Isometry3<f64> {
        &self.placement
    }

    /// The surface point over local (x, y) along the part's up axis, if the
    /// part is there: from the smooth surface when fitted, else the mesh.
    pub fn cast_down(&self, x: f64, y: f64) -> Option<SurfaceHit> {
        let (triangle, point) = self.cast_triangle(x, y)?;
        let (point, normal) = match &self.fit {
            Some(fit) => fit.point_normal(x, y),
            None => {
                let normal = self.interpolated_normal(triangle, &point);
                (point, if normal.z < 0.0 { -normal } else { normal })
            }
        };
        Some(SurfaceHit { point: self.placement * point, normal: self.placement.rotation * normal, triangle })
    }

    /// The smooth surface over local (x, y) whether or not the part is
    /// there (its continuation past holes and edges); `None` without a fit.
    pub fn extension(&self, x: f64, y: f64) -> Option<(Point3<f64>, Vector3<f64>)> {
        let (point, normal) = self.fit.as_ref()?.point_normal(x, y);
        Some((self.placement * point, self.placement.rotation * normal))
    }

    /// Vertex normals of `triangle` blended by the barycentric coordinates of
    /// the local point `p` (which should lie on the triangle), normalized.
    pub fn interpolated_normal(&self, triangle: u32, p: &Point3<f64>) -> Vector3<f64> {
        let corners = self.mesh.triangles[triangle as usize];
        let [a, b, c] = corners.map(|i| self.mesh.vertices[i as usize]);
        let [na, nb, nc] = corners.map(|i| self.mesh.normals[i as usize]);
        let (v0, v1, v2) = (b - a, c - a, p - a);
        let (d00, d01, d11) = (v0.dot(&v0), v0.dot(&v1), v1.dot(&v1));
        let (d20, d21) = (v2.dot(&v0), v2.dot(&v1));
        let denom = d00 * d11 - d01 * d01;
        let wb = (d11 * d20 - d01 * d21) / denom;
        let wc = (d00 * d21 - d01 * d20) / denom;
        let wa = 1.0 - wb - wc;
        (na * wa + nb * wb + nc * wc).normalize()
    }
}
