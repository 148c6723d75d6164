//! Ray casting onto the placed workpiece with parry's BVH, and smooth
//! normals by barycentric interpolation of the vertex normals (face normals
//! jump at every triangle edge and would put a jerk spike there).

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d_f64::math::Vector as PVector;
use parry3d_f64::query::Ray;
use parry3d_f64::shape::{CompositeShapeRef, TriMesh};

use super::MeshProblem;
use super::{Mesh, MeshError, Pose};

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

/// A workpiece mesh placed in the world frame, ready for ray casts.
pub struct Surface {
    mesh: Mesh,
    shape: TriMesh,
    placement: Isometry3<f64>,
    footprint: Footprint,
}

impl Surface {
    pub fn new(mesh: Mesh, pose: &Pose, source: &std::path::Path) -> Result<Self, MeshError> {
        let vertices = mesh.vertices.iter().map(|p| PVector::new(p.x, p.y, p.z)).collect();
        let shape = TriMesh::new(vertices, mesh.triangles.clone())
            .map_err(|_| MeshError::Invalid { path: source.to_path_buf(), problem: MeshProblem::Empty })?;
        let (lo, hi) = mesh.bounds();
        let footprint = Footprint { x_min: lo.x, x_max: hi.x, y_min: lo.y, y_max: hi.y, z_top: hi.z };
        Ok(Self { mesh, shape, placement: pose.isometry(), footprint })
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

    /// Casts a ray down the part's up axis through local (x, y).
    pub fn cast_down(&self, x: f64, y: f64) -> Option<SurfaceHit> {
        let f = &self.footprint;
        let clearance = 1.0 + f.width() + f.depth();
        let origin = PVector::new(x, y, f.z_top + clearance);
        let ray = Ray::new(origin, PVector::new(0.0, 0.0, -1.0));
        let (triangle, hit) = CompositeShapeRef(&self.shape).cast_local_ray_and_get_normal(&ray, f64::MAX, false)?;
        let point = Point3::new(x, y, origin.z - hit.time_of_impact);
        let mut normal = self.interpolated_normal(triangle, &point);
        if normal.z < 0.0 {
            normal = -normal;
        }
        Some(SurfaceHit { point: self.placement * point, normal: self.placement.rotation * normal, triangle })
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
