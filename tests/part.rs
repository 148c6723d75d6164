//! Mesh loading, ray casting and interpolated normals.

use std::path::{Path, PathBuf};

use engrave::part::{Dome, Mesh, MeshError, MeshProblem, Pose, Surface};
use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng, rngs::StdRng};

fn surface(path: &str) -> Surface {
    let mesh = Mesh::load(Path::new(path)).expect("sample mesh loads");
    Surface::new(mesh, &Pose::IDENTITY, Path::new(path)).unwrap()
}

fn write(dir: &tempfile::TempDir, name: &str, text: &str) -> PathBuf {
    let path = dir.path().join(name);
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn obj_and_stl_give_the_same_surface() {
    let (obj, stl) = (surface("parts/workpieces/dome.obj"), surface("parts/workpieces/dome.stl"));
    assert_eq!(obj.mesh().triangles.len(), stl.mesh().triangles.len());
    let mut rng = StdRng::seed_from_u64(1);
    for _ in 0..2000 {
        let (x, y) = (rng.random_range(-0.199..0.199), rng.random_range(-0.159..0.159));
        let (a, b) = (obj.cast_down(x, y).unwrap(), stl.cast_down(x, y).unwrap());
        // STL stores single precision: agreement to ~1e-7 m.
        assert!((a.point - b.point).norm() < 1e-6, "at ({x}, {y})");
        // OBJ carries the sphere's exact normals, STL's are area-weighted from
        // faces: one-sided at the rim, off by up to about half a cell's turn there.
        let half_cell_turn = 0.5 * 0.005 / 0.6;
        assert!(a.normal.angle(&b.normal) < 1.5 * half_cell_turn, "at ({x}, {y}): {}", a.normal.angle(&b.normal));
    }
}

#[test]
fn hits_lie_on_the_sphere_with_its_normal() {
    let dome = Dome::default();
    let obj = surface("parts/workpieces/dome.obj");
    let mut rng = StdRng::seed_from_u64(2);
    let centre = Point3::new(0.0, 0.0, -dome.radius);
    // A flat facet with circumradius rho sits inside the sphere by at most rho^2 / 2R.
    let sagitta = obj
        .mesh()
        .triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| obj.mesh().vertices[i as usize]);
            let (ab, bc, ca) = ((b - a).norm(), (c - b).norm(), (a - c).norm());
            let rho = ab * bc * ca / (2.0 * (b - a).cross(&(c - a)).norm());
            rho * rho / (2.0 * dome.radius)
        })
        .fold(0.0, f64::max);
    for _ in 0..2000 {
        let (x, y) = (rng.random_range(-0.199..0.199), rng.random_range(-0.159..0.159));
        let hit = obj.cast_down(x, y).unwrap();
        let exact = (hit.point - centre) / dome.radius;
        let depth = dome.radius - (hit.point - centre).norm();
        assert!((0.0..=sagitta).contains(&depth), "{depth} vs {sagitta}");
        assert!(hit.normal.angle(&exact) < 1e-4, "{} at ({x}, {y})", hit.normal.angle(&exact));
        assert!(hit.normal.z > 0.0, "normals face the tool side");
    }
}

#[test]
fn interpolated_normals_are_continuous_across_triangle_edges() {
    // A coarse mesh, so that face normals jump visibly at every edge.
    let mesh = Dome { cells_x: 6, cells_y: 5, ..Dome::default() }.mesh().unwrap();
    let faces: Vec<Vector3<f64>> = mesh
        .triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| mesh.vertices[i as usize]);
            (b - a).cross(&(c - a)).normalize()
        })
        .collect();
    let s = Surface::new(mesh, &Pose::IDENTITY, Path::new("coarse")).unwrap();
    let mut rng = StdRng::seed_from_u64(3);
    let mut crossings = 0;
    for _ in 0..400 {
        let (x, y) = (rng.random_range(-0.19..0.19), rng.random_range(-0.15..0.15));
        let dir = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), 0.0).normalize();
        let eps = 1e-7;
        let (a, b) = (s.cast_down(x, y).unwrap(), s.cast_down(x + eps * dir.x, y + eps * dir.y).unwrap());
        if a.triangle == b.triangle {
            continue;
        }
        crossings += 1;
        let jump = faces[a.triangle as usize].angle(&faces[b.triangle as usize]);
        let smooth = a.normal.angle(&b.normal);
        assert!(jump > 1e-3, "face normals do jump across this edge");
        assert!(smooth < 1e-5, "interpolated normals are continuous: {smooth} rad over {eps} m");
    }
    // Random short steps rarely cross an edge; search near grid lines instead.
    let cell = 0.40 / 6.0;
    for k in 1..6 {
        let x = -0.2 + k as f64 * cell;
        let (a, b) = (s.cast_down(x - 1e-7, 0.01).unwrap(), s.cast_down(x + 1e-7, 0.01).unwrap());
        assert_ne!(a.triangle, b.triangle);
        crossings += 1;
        assert!(faces[a.triangle as usize].angle(&faces[b.triangle as usize]) > 1e-3);
        assert!(a.normal.angle(&b.normal) < 1e-5);
    }
    assert!(crossings >= 5);
}

#[test]
fn pose_moves_hits_into_the_base_frame() {
    let mesh = Mesh::load(Path::new("parts/workpieces/dome.obj")).unwrap();
    let pose: Pose = "0.45,0.1,0.25,0,0,1.5707963267948966".parse().unwrap();
    let placed = Surface::new(mesh, &pose, Path::new("dome")).unwrap();
    let hit = placed.cast_down(0.1, 0.0).unwrap();
    // Yaw by 90 degrees maps local +x to base +y.
    assert!((hit.point.x - 0.45).abs() < 1e-9 && (hit.point.y - 0.2).abs() < 1e-9);
    assert!(hit.normal.y > 0.0 && hit.normal.x.abs() < 1e-9);
}

#[test]
fn pose_parsing_names_the_bad_field() {
    assert!("1,2,3".parse::<Pose>().unwrap_err().to_string().contains("6 comma-separated"));
    let err = "0,0,nan,0,0,0".parse::<Pose>().unwrap_err().to_string();
    assert!(err.contains("pose z"), "{err}");
}

fn problem(path: &Path) -> MeshProblem {
    match Mesh::load(path) {
        Err(MeshError::Invalid { problem, .. }) => problem,
        other => panic!("expected an invalid-mesh error, got {other:?}"),
    }
}

#[test]
fn bad_meshes_are_named_errors() {
    let dir = tempfile::tempdir().unwrap();
    let tri = "v 0 0 0\nv 1 0 0\nv 0 1 0\n";

    assert!(matches!(problem(&write(&dir, "empty.obj", "# nothing\n")), MeshProblem::Empty));
    let quad = write(&dir, "quad.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n");
    assert!(matches!(problem(&quad), MeshProblem::NonTriangular { face: 0, vertices: 4 }));
    let nan = write(&dir, "nan.obj", &format!("{tri}v nan 0 0\nf 1 2 3\nf 1 2 4\n"));
    assert!(matches!(problem(&nan), MeshProblem::NonFinite { vertex: 3, .. }));
    let degenerate = write(&dir, "flat.obj", &format!("{tri}v 2 0 0\nf 1 2 3\nf 1 2 4\n"));
    let p = problem(&degenerate);
    assert!(matches!(p, MeshProblem::Degenerate { count: 1, triangle: 1, .. }), "{p}");

    let missing = Mesh::load(Path::new("no/such/part.stl")).unwrap_err();
    assert!(matches!(missing, MeshError::Io { .. }) && missing.to_string().contains("no/such/part.stl"));
    let step = Mesh::load(&write(&dir, "part.step", "ISO-10303-21;")).unwrap_err();
    assert!(matches!(step, MeshError::UnsupportedFormat { .. }), "{step}");
    let garbage = Mesh::load(&write(&dir, "garbage.stl", "solid x\n facet normal oops\n")).unwrap_err();
    assert!(matches!(garbage, MeshError::Parse { .. } | MeshError::Invalid { .. }), "{garbage}");
    let empty_stl = Mesh::load(&write(&dir, "empty.stl", "")).unwrap_err();
    assert!(!empty_stl.to_string().is_empty());
}
