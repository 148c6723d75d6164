//! Triangle meshes from OBJ (tobj) and STL (stl_io), validated, with unit
//! vertex normals (from the file when it has them, else area-weighted).

use std::io::Write;
use std::path::{Path, PathBuf};

use nalgebra::{Point3, Vector3};

/// A validated triangle mesh in the part's own frame.
#[derive(Debug, Clone)]
pub struct Mesh {
    pub vertices: Vec<Point3<f64>>,
    pub triangles: Vec<[u32; 3]>,
    /// Unit normal per vertex, on the side the triangles' winding faces.
    pub normals: Vec<Vector3<f64>>,
}

#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    #[error("cannot read mesh file {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("mesh file {path} has extension '{extension}'; engrave reads .obj and .stl")]
    UnsupportedFormat { path: PathBuf, extension: String },
    #[error("mesh file {path} could not be parsed: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("mesh {path}: {problem}")]
    Invalid { path: PathBuf, problem: MeshProblem },
}

/// What is wrong with a parsed mesh.
#[derive(Debug, thiserror::Error)]
pub enum MeshProblem {
    #[error("it has no triangles")]
    Empty,
    #[error("face {face} has {vertices} vertices; engrave needs a triangle mesh (export it triangulated)")]
    NonTriangular { face: usize, vertices: u32 },
    #[error("vertex {vertex} has a non-finite coordinate ({value})")]
    NonFinite { vertex: usize, value: f64 },
    #[error("triangle {triangle} refers to vertex {index}, but the mesh has {vertices} vertices")]
    BadIndex { triangle: usize, index: u32, vertices: usize },
    #[error(
        "{count} degenerate triangle(s) (zero area or repeated vertex), first: triangle {triangle} with vertices {corners:?}"
    )]
    Degenerate { count: usize, triangle: usize, corners: [u32; 3] },
    #[error("vertex {vertex} has an unusable normal ({normal:?})")]
    BadNormal { vertex: usize, normal: [f64; 3] },
    #[error("the file has {normals} normals for {vertices} vertices")]
    NormalCount { normals: usize, vertices: usize },
}

impl Mesh {
    /// Loads an OBJ or STL file, chosen by extension.
    pub fn load(path: &Path) -> Result<Self, MeshError> {
        let extension = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
        let (vertices, triangles, normals) = match extension.as_str() {
            "obj" => read_obj(path)?,
            "stl" => read_stl(path)?,
            _ => {
                return Err(MeshError::UnsupportedFormat { path: path.to_path_buf(), extension });
            }
        };
        Self::new(vertices, triangles, normals)
            .map_err(|problem| MeshError::Invalid { path: path.to_path_buf(), problem })
    }

    /// Validates a mesh; computes vertex normals when `normals` is `None`.
    pub fn new(
        vertices: Vec<Point3<f64>>,
        triangles: Vec<[u32; 3]>,
        normals: Option<Vec<Vector3<f64>>>,
    ) -> Result<Self, MeshProblem> {
        if triangles.is_empty() {
            return Err(MeshProblem::Empty);
        }
        for (vertex, p) in vertices.iter().enumerate() {
            if let Some(&value) = p.coords.iter().find(|c| !c.is_finite()) {
                return Err(MeshProblem::NonFinite { vertex, value });
            }
        }
        for (triangle, corners) in triangles.iter().enumerate() {
            if let Some(&index) = corners.iter().find(|&&i| i as usize >= vertices.len()) {
                return Err(MeshProblem::BadIndex { triangle, index, vertices: vertices.len() });
            }
        }
        let scale = bounding_diagonal(&vertices);
        let min_double_area = 1e-12 * scale * scale;
        let mut degenerate = triangles.iter().enumerate().filter(|(_, t)| {
            let [a, b, c] = t.map(|i| vertices[i as usize]);
            t[0] == t[1] || t[1] == t[2] || t[0] == t[2] || (b - a).cross(&(c - a)).norm() <= min_double_area
        });
        if let Some((triangle, &corners)) = degenerate.next() {
            return Err(MeshProblem::Degenerate { count: 1 + degenerate.count(), triangle, corners });
        }
        let normals = match normals {
            Some(normals) if normals.len() != vertices.len() => {
                return Err(MeshProblem::NormalCount { normals: normals.len(), vertices: vertices.len() });
            }
            Some(normals) => normals,
            None => area_weighted_normals(&vertices, &triangles),
        };
        // Vertices no triangle uses (common in CAD exports) need no normal.
        let mut used = vec![false; vertices.len()];
        for t in &triangles {
            for &i in t {
                used[i as usize] = true;
            }
        }
        let normals = normals
            .into_iter()
            .enumerate()
            .map(|(vertex, n)| {
                let norm = n.norm();
                if !used[vertex] {
                    Ok(Vector3::z())
                } else if norm.is_finite() && norm > 1e-12 {
                    Ok(n / norm)
                } else {
                    Err(MeshProblem::BadNormal { vertex, normal: [n.x, n.y, n.z] })
                }
            })
            .collect::<Result<_, _>>()?;
        Ok(Self { vertices, triangles, normals })
    }

    /// Writes `mesh` as Wavefront OBJ with vertex normals.
    pub fn write_obj(&self, out: &mut dyn Write) -> std::io::Result<()> {
        writeln!(out, "# engrave mesh: {} vertices, {} triangles, metres", self.vertices.len(), self.triangles.len())?;
        let mut buf = ryu::Buffer::new();
        let mut triple = |out: &mut dyn Write, tag: &str, v: [f64; 3]| -> std::io::Result<()> {
            write!(out, "{tag}")?;
            for c in v {
                write!(out, " {}", buf.format(c))?;
            }
            writeln!(out)
        };
        for p in &self.vertices {
            triple(out, "v", [p.x, p.y, p.z])?;
        }
        for n in &self.normals {
            triple(out, "vn", [n.x, n.y, n.z])?;
        }
        for t in &self.triangles {
            let [a, b, c] = t.map(|i| i + 1);
            writeln!(out, "f {a}//{a} {b}//{b} {c}//{c}")?;
        }
        Ok(())
    }

    /// Writes `mesh` as binary STL (single precision, face normals).
    pub fn write_stl(&self, out: &mut dyn Write) -> std::io::Result<()> {
        let vertex = |i: u32| {
            let p = self.vertices[i as usize];
            stl_io::Vertex::new([p.x as f32, p.y as f32, p.z as f32])
        };
        let triangles = self.triangles.iter().map(|t| {
            let [a, b, c] = t.map(|i| self.vertices[i as usize]);
            let n = (b - a).cross(&(c - a)).normalize();
            stl_io::Triangle {
                normal: stl_io::Normal::new([n.x as f32, n.y as f32, n.z as f32]),
                vertices: t.map(vertex),
            }
        });
        stl_io::write_stl(&mut &mut *out, triangles)
    }

    /// Axis-aligned bounds of the vertices: (min, max).
    pub fn bounds(&self) -> (Point3<f64>, Point3<f64>) {
        bounds(&self.vertices)
    }
}

pub(super) fn bounds(vertices: &[Point3<f64>]) -> (Point3<f64>, Point3<f64>) {
    let mut lo = Point3::from([f64::INFINITY; 3]);
    let mut hi = Point3::from([f64::NEG_INFINITY; 3]);
    for p in vertices {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    (lo, hi)
}

fn bounding_diagonal(vertices: &[Point3<f64>]) -> f64 {
    let (lo, hi) = bounds(vertices);
    (hi - lo).norm()
}

fn area_weighted_normals(vertices: &[Point3<f64>], triangles: &[[u32; 3]]) -> Vec<Vector3<f64>> {
    let mut normals = vec![Vector3::zeros(); vertices.len()];
    for t in triangles {
        let [a, b, c] = t.map(|i| vertices[i as usize]);
        let twice_area_normal = (b - a).cross(&(c - a));
        for &i in t {
            normals[i as usize] += twice_area_normal;
        }
    }
    normals
}

type RawMesh = (Vec<Point3<f64>>, Vec<[u32; 3]>, Option<Vec<Vector3<f64>>>);

/// The first vertex or face line of OBJ `text` that does not parse, as
/// "line N: ..." (tobj's own errors name no line).
fn obj_line_error(text: &str) -> Option<String> {
    for (i, line) in text.lines().enumerate() {
        let mut words = line.split_whitespace();
        let (kind, values): (_, Vec<&str>) = (words.next(), words.collect());
        let bad = match kind {
            Some("v") => values.len() < 3 || values[..3].iter().any(|w| w.parse::<f64>().is_err()),
            Some("f") => {
                values.len() < 3
                    || values
                        .iter()
                        .any(|w| w.split('/').next().and_then(|v| v.parse::<i64>().ok()).is_none_or(|v| v == 0))
            }
            _ => false,
        };
        if bad {
            let what =
                if kind == Some("v") { "a vertex needs 3 numbers" } else { "a face needs 3 vertex numbers (from 1)" };
            return Some(format!("line {}: '{}': {what}", i + 1, crate::error::shorten(line.trim())));
        }
    }
    None
}

fn read_obj(path: &Path) -> Result<RawMesh, MeshError> {
    let options = tobj::LoadOptions { single_index: true, triangulate: false, ignore_points: true, ignore_lines: true };
    let bytes = std::fs::read(path).map_err(|source| MeshError::Io { path: path.to_path_buf(), source })?;
    if let Some(message) = obj_line_error(&String::from_utf8_lossy(&bytes)) {
        return Err(MeshError::Parse { path: path.to_path_buf(), message });
    }
    // Materials do not matter for machining; a missing .mtl is no error.
    let (models, _materials) =
        tobj::load_obj_buf(&mut std::io::Cursor::new(bytes), &options, |_| Err(tobj::LoadError::OpenFileFailed))
            .map_err(|e| MeshError::Parse { path: path.to_path_buf(), message: e.to_string() })?;
    let mut vertices = Vec::new();
    let mut triangles = Vec::new();
    let mut normals = Vec::new();
    let mut all_have_normals = true;
    let mut face_offset = 0;
    for model in &models {
        let m = &model.mesh;
        if let Some((face, &vertices)) = m.face_arities.iter().enumerate().find(|(_, a)| **a != 3) {
            return Err(MeshError::Invalid {
                path: path.to_path_buf(),
                problem: MeshProblem::NonTriangular { face: face_offset + face, vertices },
            });
        }
        let base = vertices.len() as u32;
        vertices.extend(m.positions.chunks_exact(3).map(|p| Point3::new(p[0], p[1], p[2])));
        triangles.extend(m.indices.chunks_exact(3).map(|t| [base + t[0], base + t[1], base + t[2]]));
        all_have_normals &= m.normals.len() == m.positions.len();
        normals.extend(m.normals.chunks_exact(3).map(|n| Vector3::new(n[0], n[1], n[2])));
        face_offset += m.indices.len() / 3;
    }
    Ok((vertices, triangles, all_have_normals.then_some(normals)))
}

fn read_stl(path: &Path) -> Result<RawMesh, MeshError> {
    let io = |source| MeshError::Io { path: path.to_path_buf(), source };
    let bytes = std::fs::read(path).map_err(io)?;
    // Binary STL: 80-byte header, triangle count, 50 bytes per triangle. A file that does not
    // start like ASCII STL and whose size disagrees with its count is cut short or padded.
    if bytes.len() >= 84 && !bytes.starts_with(b"solid") {
        let count = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as u64;
        let expected = 84 + 50 * count;
        if bytes.len() as u64 != expected {
            let message = format!(
                "binary STL header says {count} triangles ({expected} bytes), but the file has {} bytes ({} whole triangles)",
                bytes.len(),
                (bytes.len() as u64 - 84) / 50
            );
            return Err(MeshError::Parse { path: path.to_path_buf(), message });
        }
    }
    let mut file = std::io::Cursor::new(bytes);
    let mesh = stl_io::read_stl(&mut file)
        .map_err(|e| MeshError::Parse { path: path.to_path_buf(), message: e.to_string() })?;
    let vertices = mesh.vertices.iter().map(|v| Point3::new(v[0] as f64, v[1] as f64, v[2] as f64)).collect();
    let triangles = mesh.faces.iter().map(|f| f.vertices.map(|i| i as u32)).collect();
    Ok((vertices, triangles, None))
}
