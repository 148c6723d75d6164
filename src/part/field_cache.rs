//! Distance fields kept on disk between runs. A field depends only on its
//! mesh (in the mesh's own frame), its kind, band and grid, so the next run
//! of the same part (another image, pose, robot or setting) reads it
//! instead of building it. Files are keyed by a hash of those inputs and of
//! the builder's source (a changed builder never reads an old field); one
//! that does not read back whole is built again.

use std::path::{Path, PathBuf};

use super::field::{DistanceField, FieldError, FieldKind};
use super::mesh::Mesh;
use crate::cache::StableHash;
use nalgebra::Point3;

/// What every cache file starts with.
const MAGIC: &[u8; 16] = b"engrave field 1\n";
/// Files kept; the least recently written beyond these are removed.
const KEEP: usize = 16;
/// Header: magic, key, kind, dims, origin, cell, error, solid box.
const HEADER_BYTES: usize = 16 + 8 + 8 + 3 * 8 + 3 * 8 + 8 + 8 + 6 * 8;

/// A folder of cached fields.
#[derive(Debug, Clone)]
pub struct FieldCache {
    dir: PathBuf,
}

impl FieldCache {
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self { dir: dir.into() }
    }

    /// `$ENGRAVE_FIELD_CACHE`, else `$XDG_CACHE_HOME/engrave/fields`, else `~/.cache/engrave/fields`.
    pub fn default_dir() -> Option<PathBuf> {
        crate::cache::cache_dir("ENGRAVE_FIELD_CACHE", "fields")
    }

    /// The field of `mesh` ([`DistanceField::build`]) and whether it came
    /// from the cache; a new one is stored (best effort: a cache that cannot
    /// be written costs only the next build).
    pub fn field(
        &self,
        mesh: &Mesh,
        kind: FieldKind,
        band: f64,
        cell: f64,
    ) -> Result<(DistanceField, bool), FieldError> {
        let key = key(mesh, kind, band, cell);
        let path = self.dir.join(format!("{key:016x}.field"));
        if let Some(field) = std::fs::read(&path).ok().and_then(|bytes| decode(&bytes, key)) {
            return Ok((field, true));
        }
        let field = DistanceField::build(mesh, kind, band, cell)?;
        let _ = self.store(&path, &encode(&field, key));
        Ok((field, false))
    }

    /// Writes `bytes` to `path` whole and prunes the folder.
    fn store(&self, path: &Path, bytes: &[u8]) -> std::io::Result<()> {
        crate::cache::store(path, bytes)?;
        let mut files: Vec<(std::time::SystemTime, PathBuf)> = std::fs::read_dir(&self.dir)?
            .filter_map(Result::ok)
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "field"))
            .filter_map(|p| Some((std::fs::metadata(&p).ok()?.modified().ok()?, p)))
            .collect();
        files.sort_by(|a, b| b.0.cmp(&a.0));
        for (_, old) in files.iter().skip(KEEP) {
            let _ = std::fs::remove_file(old);
        }
        Ok(())
    }
}

fn kind_tag(kind: FieldKind) -> u64 {
    match kind {
        FieldKind::Closed => 0,
        FieldKind::Panel => 1,
        FieldKind::Sheet => 2,
    }
}

/// The builder's source, the mesh and the settings, hashed.
fn key(mesh: &Mesh, kind: FieldKind, band: f64, cell: f64) -> u64 {
    let mut hash = StableHash::default();
    hash.part(MAGIC).part(include_str!("field.rs").as_bytes());
    for v in &mesh.vertices {
        v.coords.iter().for_each(|c| _ = hash.bytes(&c.to_le_bytes()));
    }
    hash.part(&[]);
    for t in &mesh.triangles {
        t.iter().for_each(|i| _ = hash.bytes(&i.to_le_bytes()));
    }
    hash.part(&[]);
    for x in [kind_tag(kind), band.to_bits(), cell.to_bits()] {
        hash.part(&x.to_le_bytes());
    }
    hash.finish()
}

fn encode(field: &DistanceField, key: u64) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER_BYTES + 8 * field.values.len());
    out.extend_from_slice(MAGIC);
    let [lo, hi] = &field.solid_box;
    let words = [key, kind_tag(field.kind)].into_iter().chain(field.dims.map(|n| n as u64));
    words.for_each(|w| out.extend_from_slice(&w.to_le_bytes()));
    let reals =
        field.origin.coords.iter().chain([&field.cell, &field.error_m]).chain(lo.coords.iter()).chain(hi.coords.iter());
    reals.for_each(|r| out.extend_from_slice(&r.to_le_bytes()));
    field.values.iter().for_each(|v| out.extend_from_slice(&v.to_le_bytes()));
    out
}

/// The field in `bytes` where they are a whole file of `key`.
fn decode(bytes: &[u8], key: u64) -> Option<DistanceField> {
    let (head, values) = bytes.split_at_checked(HEADER_BYTES)?;
    let (magic, rest) = head.split_at(16);
    let word = |i: usize| u64::from_le_bytes(rest[8 * i..8 * i + 8].try_into().unwrap());
    let real = |i: usize| f64::from_bits(word(i));
    if magic != MAGIC || word(0) != key {
        return None;
    }
    let kind = [FieldKind::Closed, FieldKind::Panel, FieldKind::Sheet].into_iter().find(|k| kind_tag(*k) == word(1))?;
    let dims = [word(2), word(3), word(4)].map(|n| n as usize);
    let nodes = dims.iter().try_fold(1usize, |n, &d| n.checked_mul(d))?;
    if dims.iter().any(|&d| d < 2) || values.len() != nodes.checked_mul(8)? {
        return None;
    }
    let point = |i: usize| Point3::new(real(i), real(i + 1), real(i + 2));
    Some(DistanceField {
        origin: point(5),
        cell: real(8),
        dims,
        values: values.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect(),
        kind,
        error_m: real(9),
        solid_box: [point(10), point(13)],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cube() -> Mesh {
        let v = |x: f64, y: f64, z: f64| Point3::new(x, y, z) * 0.05;
        let vertices = vec![
            v(0., 0., 0.),
            v(1., 0., 0.),
            v(1., 1., 0.),
            v(0., 1., 0.),
            v(0., 0., 1.),
            v(1., 0., 1.),
            v(1., 1., 1.),
            v(0., 1., 1.),
        ];
        let triangles = vec![
            [0, 2, 1],
            [0, 3, 2],
            [4, 5, 6],
            [4, 6, 7],
            [0, 1, 5],
            [0, 5, 4],
            [1, 2, 6],
            [1, 6, 5],
            [2, 3, 7],
            [2, 7, 6],
            [3, 0, 4],
            [3, 4, 7],
        ];
        Mesh { normals: vec![nalgebra::Vector3::z(); vertices.len()], vertices, triangles }
    }

    /// The second read is the first build, bit for bit; another grid, a
    /// changed mesh or a damaged file are built again.
    #[test]
    fn a_cached_field_is_the_built_one_and_a_damaged_file_is_rebuilt() {
        let dir = tempfile::tempdir().unwrap();
        let cache = FieldCache::new(dir.path());
        let mesh = cube();
        let (built, cached) = cache.field(&mesh, FieldKind::Closed, 0.02, 0.005).unwrap();
        assert!(!cached);
        let (read, cached) = cache.field(&mesh, FieldKind::Closed, 0.02, 0.005).unwrap();
        assert!(cached, "the second call reads the file");
        assert_eq!((read.origin, read.cell, read.dims, read.kind), (built.origin, built.cell, built.dims, built.kind));
        assert_eq!((read.error_m.to_bits(), read.solid_box), (built.error_m.to_bits(), built.solid_box));
        assert!(read.values.iter().zip(&built.values).all(|(a, b)| a.to_bits() == b.to_bits()));
        assert!(!cache.field(&mesh, FieldKind::Closed, 0.02, 0.004).unwrap().1, "another grid is another field");
        let mut moved = mesh.clone();
        moved.vertices[6].x += 1e-6;
        assert!(!cache.field(&moved, FieldKind::Closed, 0.02, 0.005).unwrap().1, "another mesh is another field");
        for entry in std::fs::read_dir(dir.path()).unwrap() {
            let path = entry.unwrap().path();
            let bytes = std::fs::read(&path).unwrap();
            std::fs::write(&path, &bytes[..bytes.len() - 8]).unwrap();
        }
        let (again, cached) = cache.field(&mesh, FieldKind::Closed, 0.02, 0.005).unwrap();
        assert!(!cached, "a short file is built again");
        assert_eq!(again.values, built.values);
        assert!(cache.field(&mesh, FieldKind::Closed, 0.02, 0.005).unwrap().1, "and stored whole");
    }
}
