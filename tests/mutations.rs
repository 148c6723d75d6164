//! Seeded random mutations of valid inputs (URDF, OBJ, STL, job TOML, PNG):
//! bytes flipped, inserted, deleted, chunks repeated, files cut short. Every
//! loader must return (a value or an error), never panic, and quickly.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;
use std::time::{Duration, Instant};

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// One to eight random edits of `bytes`.
fn mutate(rng: &mut StdRng, bytes: &[u8]) -> Vec<u8> {
    let mut out = bytes.to_vec();
    for _ in 0..rng.random_range(1..=8) {
        let at = if out.is_empty() { 0 } else { rng.random_range(0..out.len()) };
        match rng.random_range(0..6) {
            0 if !out.is_empty() => out[at] ^= 1 << rng.random_range(0..8),
            1 => out.insert(at, rng.random()),
            2 if !out.is_empty() => {
                out.remove(at);
            }
            3 => out.truncate(at),
            4 if !out.is_empty() => {
                let end = (at + rng.random_range(1..64)).min(out.len());
                let chunk = out[at..end].to_vec();
                out.splice(at..at, chunk);
            }
            // A digit or a sign where a number may be.
            _ if !out.is_empty() => out[at] = b"0123456789-.eE+naif"[rng.random_range(0..19)],
            _ => {}
        }
    }
    out
}

/// Runs `load` on `cases` mutations of `valid` (written to `name` in a
/// temporary folder); returns how many loaded.
fn survive(name: &str, valid: &[u8], cases: usize, seed: u64, load: impl Fn(&Path) -> bool) -> usize {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(name);
    let mut rng = StdRng::seed_from_u64(seed);
    let mut loaded = 0;
    std::fs::write(&path, valid).unwrap();
    assert!(load(&path), "{name}: the unmutated file must load");
    for case in 0..cases {
        let bytes = mutate(&mut rng, valid);
        std::fs::write(&path, &bytes).unwrap();
        let start = Instant::now();
        match catch_unwind(AssertUnwindSafe(|| load(&path))) {
            Ok(ok) => loaded += ok as usize,
            Err(_) => {
                let kept = dir.path().join(format!("panic-{case}-{name}"));
                std::fs::write(&kept, &bytes).unwrap();
                panic!("{name}: mutation {case} (seed {seed}) panicked");
            }
        }
        assert!(start.elapsed() < Duration::from_secs(5), "{name}: mutation {case} took {:?}", start.elapsed());
    }
    loaded
}

fn sample(relative: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("parts").join(relative)
}

#[test]
fn mutated_urdfs_never_panic() {
    let valid = std::fs::read(sample("robots/fr3.urdf")).unwrap();
    survive("robot.urdf", &valid, 3000, 17, |p| engrave::robot::load_chain(p, None, "tool").is_ok());
}

fn small_dome() -> engrave::part::Mesh {
    engrave::part::Dome { radius: 0.6, width: 0.4, depth: 0.32, cells_x: 8, cells_y: 6 }.mesh().unwrap()
}

#[test]
fn mutated_meshes_never_panic() {
    let mesh = small_dome();
    let (mut obj, mut stl) = (Vec::new(), Vec::new());
    mesh.write_obj(&mut obj).unwrap();
    mesh.write_stl(&mut stl).unwrap();
    let load = |p: &Path| {
        engrave::part::Mesh::load(p)
            .and_then(|m| engrave::part::Surface::new(m, &engrave::part::Pose::IDENTITY, p))
            .is_ok()
    };
    survive("part.obj", &obj, 3000, 23, load);
    survive("part.stl", &stl, 3000, 29, load);
}

#[test]
fn mutated_job_files_never_panic() {
    let valid = engrave::config::JobFile::default().to_toml(Path::new("."));
    survive("job.toml", valid.as_bytes(), 3000, 31, |p| {
        engrave::config::JobDocument::load(p).and_then(|d| d.job()).is_ok()
    });
}

#[test]
fn mutated_images_never_panic() {
    let picture = image::RgbaImage::from_fn(16, 12, |x, y| image::Rgba([(x * 16) as u8, (y * 20) as u8, 90, 200]));
    let mut png = std::io::Cursor::new(Vec::new());
    picture.write_to(&mut png, image::ImageFormat::Png).unwrap();
    let raster = Some(engrave::toolpath::Raster { width: 8, height: 6 });
    survive("image.png", png.get_ref(), 3000, 37, |p| {
        engrave::toolpath::ProcessImage::load(p, raster, engrave::toolpath::PowerRange::default(), false).is_ok()
    });
}
