//! A signed distance field of a triangle mesh on a regular grid, for the
//! clearance between robot-link capsules and the workpiece or fixtures.
//! The node values are exact distances (parry's BVH); between nodes the
//! field is trilinear. `value`, `value_gradient` and `segment_min` are kept
//! plain and branch-light because a CUDA kernel mirrors them step for step.

use std::collections::HashMap;

use nalgebra::{Point3, Vector3};
use parry3d_f64::math::Vector as PVector;
use parry3d_f64::query::{PointQuery, Ray, RayCast};
use parry3d_f64::shape::{TriMesh, TriMeshFlags};
use rayon::prelude::*;

use super::Mesh;

/// Largest grid built: 64 Mi nodes (512 MiB of values).
const MAX_NODES: usize = 64 << 20;
/// About this many cell centres are checked against the exact distance.
const CHECK_CELLS: usize = 2000;
/// Sideways step (metres) of a vertical ray retried after slipping through a shared edge.
const NUDGE: f64 = 1e-9;

/// How the inside of the mesh is decided.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FieldKind {
    /// A closed (watertight, consistently oriented) mesh: the inside is the enclosed volume.
    Closed,
    /// An open sheet that is the top of a panel (a height field over its footprint along +z):
    /// the solid is everything below the sheet inside the footprint, i.e. the points whose upward
    /// vertical ray (+z) hits the sheet. Its boundary is the sheet plus the vertical walls that hang
    /// down from the sheet's boundary edges (unbounded below). Distances are to that boundary.
    Panel,
    /// An open sheet with no inside: unsigned distance.
    Sheet,
}

/// Signed distances at the nodes of a regular grid, trilinear in between.
/// a + t (b - a), the interpolation every axis uses.
#[inline]
fn lerp(a: f64, b: f64, t: f64) -> f64 {
    a + t * (b - a)
}

/// The steepest the field and its extension can be, m per m.
pub const STEEPEST: f64 = 1.0 + 1.732_050_807_568_877_2;
/// Cells between the spheres that sweep a segment in [`DistanceField::segment_min`].
pub const SAMPLE_CELLS: f64 = 2.0;

#[derive(Debug, Clone)]
pub struct DistanceField {
    /// Position of grid node (0, 0, 0).
    pub origin: Point3<f64>,
    /// Node spacing, metres.
    pub cell: f64,
    /// Nodes per axis (at least 2 each).
    pub dims: [usize; 3],
    /// Signed distance at the nodes (negative inside), x fastest: i + dims[0] * (j + dims[1] * k).
    pub values: Vec<f64>,
    pub kind: FieldKind,
    /// Largest |interpolated - exact| found at build time over check points, metres.
    pub error_m: f64,
    /// A box holding the solid (a panel's reaches down without end): what
    /// lets far segments be skipped without reading the grid.
    pub solid_box: [Point3<f64>; 2],
}

/// Where `value` is smallest along a segment.
#[derive(Debug, Clone, Copy)]
pub struct SegmentContact {
    /// Segment parameter in [0, 1] (0 at a, 1 at b).
    pub s: f64,
    pub point: Point3<f64>,
    pub value: f64,
    /// Gradient of `value` at `point` (not normalized).
    pub gradient: Vector3<f64>,
}

#[derive(Debug, thiserror::Error)]
pub enum FieldError {
    #[error("the mesh for the distance field has no triangles")]
    Empty,
    #[error(
        "a distance grid of {} x {} x {} = {nodes} nodes ({mb:.0} MB) is over the limit of {MAX_NODES} nodes; \
         raise `collision.grid_mm` (now {cell_mm} mm)",
        dims[0], dims[1], dims[2]
    )]
    TooLarge { dims: [usize; 3], nodes: usize, mb: f64, cell_mm: f64 },
    #[error("unusable {what}: {value}")]
    BadInput { what: &'static str, value: f64 },
}

impl DistanceField {
    /// Grid over the mesh's bounding box grown by `band` metres on every side, node spacing `cell`.
    /// A Closed mesh wound inwards (negative enclosed volume) is taken as its outward twin.
    pub fn build(mesh: &Mesh, kind: FieldKind, band: f64, cell: f64) -> Result<Self, FieldError> {
        if mesh.triangles.is_empty() {
            return Err(FieldError::Empty);
        }
        if !(cell.is_finite() && cell > 0.0) {
            return Err(FieldError::BadInput { what: "grid cell (must be a positive length)", value: cell });
        }
        if !(band.is_finite() && band >= 0.0) {
            return Err(FieldError::BadInput { what: "grid band (must be zero or a positive length)", value: band });
        }
        if let Some(&value) = mesh.vertices.iter().flat_map(|p| p.coords.iter()).find(|c| !c.is_finite()) {
            return Err(FieldError::BadInput { what: "mesh vertex coordinate", value });
        }
        let (lo, hi) = mesh.bounds();
        let origin = lo - Vector3::repeat(band);
        let mut dims = [0; 3];
        let mut nodes = 1.0;
        for a in 0..3 {
            // In f64 so that a tiny cell cannot overflow the count.
            let n = ((hi[a] - lo[a] + 2.0 * band) / cell).ceil().max(1.0) + 1.0;
            nodes *= n;
            dims[a] = n as usize;
        }
        if nodes > MAX_NODES as f64 {
            let (nodes, mb, cell_mm) = (nodes as usize, nodes * 8e-6, cell * 1e3);
            return Err(FieldError::TooLarge { dims, nodes, mb, cell_mm });
        }
        let exact = Exact::new(mesh, kind, origin.z - band - cell, hi.z + 1.0)?;
        let [nx, ny, _] = dims;
        let node = |i: usize, j: usize, k: usize| origin + Vector3::new(i as f64, j as f64, k as f64) * cell;
        // Panel: one vertical ray per column decides the sign of all its nodes.
        let tops: Vec<Option<f64>> = match kind {
            FieldKind::Panel => (0..nx * ny)
                .into_par_iter()
                .map(|c| {
                    let p = node(c % nx, c / nx, 0);
                    exact.top(p.x, p.y)
                })
                .collect(),
            _ => Vec::new(),
        };
        let mut values = vec![0.0; dims.iter().product()];
        // Rows of nodes along x in parallel (slices alone are too few to share out evenly).
        values.par_chunks_mut(nx).enumerate().for_each(|(r, row)| {
            let (j, k) = (r % ny, r / ny);
            // A neighbour's nearest triangle bounds the BVH search, which then prunes most of it.
            let mut previous = None;
            for (i, value) in row.iter_mut().enumerate() {
                let top = tops.get(i + nx * j).copied().flatten();
                let (d, triangle) = exact.signed(&node(i, j, k), previous, top);
                *value = d;
                previous = Some(triangle);
            }
        });
        let low = if kind == FieldKind::Panel { Point3::new(lo.x, lo.y, f64::NEG_INFINITY) } else { lo };
        let mut field = Self { origin, cell, dims, values, kind, error_m: 0.0, solid_box: [low, hi] };
        field.error_m = field.check_error(&exact, band);
        Ok(field)
    }

    /// Picks Closed when every edge is shared by exactly two triangles, else Panel.
    pub fn kind_of(mesh: &Mesh) -> FieldKind {
        let (_, triangles) = weld(mesh);
        if edge_counts(&triangles).values().all(|&n| n == 2) { FieldKind::Closed } else { FieldKind::Panel }
    }

    /// Trilinear interpolation of the node values. Outside the grid box: the value at the point
    /// clamped into the box plus the distance from the point to the box (continuous, a valid upper bound).
    pub fn value(&self, p: &Point3<f64>) -> f64 {
        let (at, [tx, ty, tz], beyond) = self.locate(p);
        let c = |dx: usize, dy: usize, dz: usize| self.node(at, dx, dy, dz);
        let (c00, c10) = (lerp(c(0, 0, 0), c(1, 0, 0), tx), lerp(c(0, 1, 0), c(1, 1, 0), tx));
        let (c01, c11) = (lerp(c(0, 0, 1), c(1, 0, 1), tx), lerp(c(0, 1, 1), c(1, 1, 1), tx));
        lerp(lerp(c00, c10, ty), lerp(c01, c11, ty), tz) + beyond.norm()
    }

    /// The cell holding `p` clamped into the grid (its first node's index and the position in
    /// it per axis), and how far `p` lies outside the grid per axis.
    fn locate(&self, p: &Point3<f64>) -> (usize, [f64; 3], Vector3<f64>) {
        let mut base = [0; 3];
        let mut t = [0.0; 3];
        let mut beyond = Vector3::zeros();
        for a in 0..3 {
            let r = p[a] - self.origin[a];
            let q = r.clamp(0.0, (self.dims[a] - 1) as f64 * self.cell);
            let u = q / self.cell;
            // u >= 0: truncation is floor, without a libm call.
            base[a] = (u as usize).min(self.dims[a] - 2);
            t[a] = u - base[a] as f64;
            beyond[a] = r - q;
        }
        (base[0] + self.dims[0] * (base[1] + self.dims[1] * base[2]), t, beyond)
    }

    fn node(&self, at: usize, dx: usize, dy: usize, dz: usize) -> f64 {
        let (nx, nxy) = (self.dims[0], self.dims[0] * self.dims[1]);
        self.values[at + dx + nx * dy + nxy * dz]
    }

    /// The value and the exact gradient of that same piecewise-trilinear function (not normalized).
    /// Per axis: q = clamp(p - origin, 0, (dims - 1) cell), u = q / cell, i = min(floor u, dims - 2),
    /// t = u - i; then lerp(a, b, t) = a + t (b - a) along x, then y, then z. On a cell face the
    /// gradient is the upper cell's (the lower one's on the last face).
    pub fn value_gradient(&self, p: &Point3<f64>) -> (f64, Vector3<f64>) {
        let (at, [tx, ty, tz], beyond) = self.locate(p);
        let c = |dx: usize, dy: usize, dz: usize| self.node(at, dx, dy, dz);
        let (c00, c10) = (lerp(c(0, 0, 0), c(1, 0, 0), tx), lerp(c(0, 1, 0), c(1, 1, 0), tx));
        let (c01, c11) = (lerp(c(0, 0, 1), c(1, 0, 1), tx), lerp(c(0, 1, 1), c(1, 1, 1), tx));
        let (c0, c1) = (lerp(c00, c10, ty), lerp(c01, c11, ty));
        let value = lerp(c0, c1, tz);
        let dx0 = lerp(c(1, 0, 0) - c(0, 0, 0), c(1, 1, 0) - c(0, 1, 0), ty);
        let dx1 = lerp(c(1, 0, 1) - c(0, 0, 1), c(1, 1, 1) - c(0, 1, 1), ty);
        let mut gradient = Vector3::new(lerp(dx0, dx1, tz), lerp(c10 - c00, c11 - c01, tz), c1 - c0) / self.cell;
        for a in 0..3 {
            // Clamped axes: the interpolated part does not change along them.
            if beyond[a] != 0.0 {
                gradient[a] = 0.0;
            }
        }
        let gap = beyond.norm();
        if gap > 0.0 {
            gradient += beyond / gap;
        }
        (value + gap, gradient)
    }

    /// Minimum of `value` along the segment a-b over n = max(2, ceil(|b - a| /
    /// (2 cell)) + 1) evenly spaced samples, ends included: the first sample
    /// with the smallest value, and the gradient there. The capsule is swept
    /// by spheres two cells apart; between them the field's curvature near the
    /// part costs well under a millimetre (see BENCHMARKS). Mirrored in CUDA.
    pub fn segment_min(&self, a: &Point3<f64>, b: &Point3<f64>) -> SegmentContact {
        self.segment_min_below(a, b, f64::INFINITY).expect("every value is below infinity")
    }

    /// [`Self::segment_min`] where it is below `threshold`, else `None`.
    /// Samples that cannot be below it are skipped: the interpolated field
    /// changes by at most sqrt 3 per metre in the grid, and its extension
    /// outside by one more.
    pub fn segment_min_below(&self, a: &Point3<f64>, b: &Point3<f64>, threshold: f64) -> Option<SegmentContact> {
        self.segment_min_from(a, b, threshold, 1.0)
    }

    /// [`Self::segment_min_below`], reading the sample nearest the fraction
    /// `first` of the segment first (where the minimum was a moment ago):
    /// the scan then skips against it. The same contact whatever `first`.
    pub fn segment_min_from(
        &self,
        a: &Point3<f64>,
        b: &Point3<f64>,
        threshold: f64,
        first: f64,
    ) -> Option<SegmentContact> {
        let d = b - a;
        let length = d.norm();
        // Outside the solid's box the field is never below the distance to
        // the box by more than its proven interpolation error, sqrt 3 / 2
        // cells (inside the box it can be: a negative threshold).
        let [lo, hi] = &self.solid_box;
        let mid = nalgebra::center(a, b);
        let outside = Vector3::from_fn(|i, _| (lo[i] - mid[i]).max(mid[i] - hi[i]).max(0.0));
        let apart = outside.norm() - 0.5 * length;
        if apart > 0.0 && apart - 0.866_025_403_784_438_6 * self.cell >= threshold {
            return None;
        }
        // Every sample lies within half the length of the middle.
        if self.value(&mid) - STEEPEST * 0.5 * length >= threshold {
            return None;
        }
        let n = self.samples(length);
        let last = (n - 1) as f64;
        let step = length / last;
        let sample = |i: usize| self.value(&(a + d * (i as f64 / last)));
        // A bound to skip against from the scan's first sample (by default
        // the far end: a tool standing on the part, its tip).
        let h = (first.clamp(0.0, 1.0) * last).round() as usize;
        let lead = sample(h);
        let mut best = (lead < threshold).then_some((h, lead));
        let mut i = 0;
        while i < n {
            if i == h {
                i += 1;
                continue;
            }
            let v = sample(i);
            // The first-read sample can be ahead of the scan: one equal to it comes first.
            let ahead = best.is_some_and(|(k, _)| k > i);
            let limit = best.map_or(threshold, |(_, b)| b);
            if v < limit || (ahead && v == limit) {
                best = Some((i, v));
                i += 1;
            } else {
                // Samples skipped are surely at or above the limit (above it while the best is ahead).
                let room = if step > 0.0 { (v - limit) / (STEEPEST * step) } else { f64::INFINITY };
                let skip = if ahead { room.ceil() - 1.0 } else { room };
                // Non-negative: truncation is floor.
                i += 1 + skip.clamp(0.0, n as f64) as usize;
            }
        }
        let (best, _) = best?;
        let s = best as f64 / last;
        let point = a + d * s;
        let (value, gradient) = self.value_gradient(&point);
        Some(SegmentContact { s, point, value, gradient })
    }

    /// How many samples [`Self::segment_min`] reads along a segment of `length` metres.
    pub fn samples(&self, length: f64) -> usize {
        ((length / (SAMPLE_CELLS * self.cell)).ceil() as usize).saturating_add(1).max(2)
    }

    /// Memory held by the field, bytes.
    pub fn bytes(&self) -> usize {
        size_of::<Self>() + self.values.len() * size_of::<f64>()
    }

    /// Max |value - exact| over the centres of every (cells / CHECK_CELLS)-th cell, of those the
    /// ones with |value| < band (where clearance is decided).
    fn check_error(&self, exact: &Exact, band: f64) -> f64 {
        let [cx, cy, cz] = self.dims.map(|n| n - 1);
        let count = cx * cy * cz;
        let picked: Vec<usize> = (0..count).step_by((count / CHECK_CELLS).max(1)).collect();
        picked
            .par_iter()
            .filter_map(|&c| {
                let cell = Vector3::new((c % cx) as f64, (c / cx % cy) as f64, (c / (cx * cy)) as f64);
                let p = self.origin + (cell + Vector3::repeat(0.5)) * self.cell;
                let v = self.value(&p);
                (v.abs() < band).then(|| (v - exact.signed(&p, None, exact.top(p.x, p.y)).0).abs())
            })
            .reduce(|| 0.0, f64::max)
    }
}

/// The exact signed distance to the boundary of the solid that `kind` describes.
struct Exact {
    kind: FieldKind,
    /// Closed: the mesh with pseudo-normals; Panel: the sheet and its walls; Sheet: the mesh.
    boundary: TriMesh,
    /// Panel: the sheet alone, for the vertical rays.
    sheet: Option<TriMesh>,
    /// Closed: the triangles face inwards (negative enclosed volume), so the inside test flips.
    inward: bool,
    /// Start height of the downward rays, above the whole mesh.
    z_above: f64,
}

impl Exact {
    /// `z_floor`: Panel walls reach down to it (below every point that will be queried).
    fn new(mesh: &Mesh, kind: FieldKind, z_floor: f64, z_above: f64) -> Result<Self, FieldError> {
        let (points, triangles) = weld(mesh);
        let vertices: Vec<PVector> = points.iter().map(|p| PVector::new(p.x, p.y, p.z)).collect();
        let trimesh =
            |v: Vec<PVector>, t: Vec<[u32; 3]>, flags| TriMesh::with_flags(v, t, flags).map_err(|_| FieldError::Empty);
        let (boundary, sheet, inward) = match kind {
            FieldKind::Closed => {
                let volume: f64 = triangles
                    .iter()
                    .map(|t| {
                        let [a, b, c] = t.map(|i| points[i as usize].coords);
                        a.dot(&b.cross(&c))
                    })
                    .sum();
                (trimesh(vertices, triangles, TriMeshFlags::ORIENTED)?, None, volume < 0.0)
            }
            FieldKind::Panel => {
                let (walled, faces) = with_walls(&vertices, &triangles, z_floor);
                let sheet = trimesh(vertices, triangles, TriMeshFlags::empty())?;
                (trimesh(walled, faces, TriMeshFlags::empty())?, Some(sheet), false)
            }
            FieldKind::Sheet => (trimesh(vertices, triangles, TriMeshFlags::empty())?, None, false),
        };
        Ok(Self { kind, boundary, sheet, inward, z_above })
    }

    /// Signed distance at `p` and the nearest triangle; `near`: a triangle of a point close by;
    /// `top`: Panel: `Exact::top` of p's column.
    fn signed(&self, p: &Point3<f64>, near: Option<u32>, top: Option<f64>) -> (f64, u32) {
        let q = PVector::new(p.x, p.y, p.z);
        // Slightly above that triangle's distance, so that it is found again when nearest.
        let bound = near.map_or(f64::INFINITY, |t| {
            self.boundary.triangle(t).distance_to_local_point(q, true) * (1.0 + 1e-9) + 1e-12
        });
        let projection = self
            .boundary
            .project_local_point_with_max_dist(q, false, bound)
            .unwrap_or_else(|| self.boundary.project_local_point(q, false));
        let distance = (projection.point - q).length();
        let inside = match self.kind {
            FieldKind::Closed => projection.is_inside != self.inward,
            FieldKind::Panel => top.is_some_and(|z| p.z < z),
            FieldKind::Sheet => false,
        };
        (if inside { -distance } else { distance }, projection.subshape)
    }

    /// Panel: the height of the sheet's highest point above (x, y), None outside the footprint
    /// (and for the other kinds). An upward ray from (x, y, z) hits the sheet iff z < top.
    fn top(&self, x: f64, y: f64) -> Option<f64> {
        let sheet = self.sheet.as_ref()?;
        let cast = |dx: f64, dy: f64| {
            let ray = Ray::new(PVector::new(x + dx, y + dy, self.z_above), PVector::new(0.0, 0.0, -1.0));
            sheet.cast_local_ray(&ray, f64::MAX, true)
        };
        // A ray through a shared edge can miss both triangles by rounding; a nudge lands inside one.
        let nudges = [(1.0, 0.5), (-0.5, 1.0), (-1.0, -0.5), (0.5, -1.0)];
        let hit = cast(0.0, 0.0).or_else(|| nudges.iter().find_map(|&(dx, dy)| cast(dx * NUDGE, dy * NUDGE)))?;
        Some(self.z_above - hit)
    }
}

/// The mesh with vertices of identical coordinates merged (OBJ files can repeat them per face),
/// so that shared edges are found by index.
fn weld(mesh: &Mesh) -> (Vec<Point3<f64>>, Vec<[u32; 3]>) {
    let mut index = HashMap::new();
    let mut points = Vec::new();
    let mut merged = vec![0u32; mesh.vertices.len()];
    for (m, p) in merged.iter_mut().zip(&mesh.vertices) {
        // + 0.0 turns -0.0 into 0.0.
        let key = p.coords.map(|c| (c + 0.0).to_bits());
        *m = *index.entry((key.x, key.y, key.z)).or_insert_with(|| {
            points.push(*p);
            points.len() as u32 - 1
        });
    }
    (points, mesh.triangles.iter().map(|t| t.map(|i| merged[i as usize])).collect())
}

/// How many triangles use each (undirected) edge.
fn edge_counts(triangles: &[[u32; 3]]) -> HashMap<(u32, u32), u32> {
    let mut counts = HashMap::new();
    for t in triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            *counts.entry((a.min(b), a.max(b))).or_insert(0) += 1;
        }
    }
    counts
}

/// The sheet plus a vertical quad (two triangles) hanging from each boundary edge to `z_floor`.
fn with_walls(vertices: &[PVector], triangles: &[[u32; 3]], z_floor: f64) -> (Vec<PVector>, Vec<[u32; 3]>) {
    let counts = edge_counts(triangles);
    let mut all = vertices.to_vec();
    let mut faces = triangles.to_vec();
    let mut below = HashMap::new();
    let mut foot = |i: u32, all: &mut Vec<PVector>| {
        *below.entry(i).or_insert_with(|| {
            let v = all[i as usize];
            all.push(PVector::new(v.x, v.y, z_floor));
            all.len() as u32 - 1
        })
    };
    for t in triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            let (va, vb) = (vertices[a as usize], vertices[b as usize]);
            // An edge standing vertically spans no wall (its quad has no area).
            let flat = (va.x - vb.x).hypot(va.y - vb.y);
            if counts[&(a.min(b), a.max(b))] == 1 && flat > 1e-12 {
                let (fa, fb) = (foot(a, &mut all), foot(b, &mut all));
                faces.push([a, b, fb]);
                faces.push([a, fb, fa]);
            }
        }
    }
    (all, faces)
}

#[cfg(test)]
mod tests;
