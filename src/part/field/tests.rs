use super::*;
use crate::part::Dome;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

const CENTRE: [f64; 3] = [0.3, -0.2, 0.1];
const HALF: [f64; 3] = [0.1, 0.07, 0.05];

/// An axis-aligned box, triangles wound counter-clockwise seen from outside.
fn box_mesh() -> Mesh {
    let corner = |k: usize| Point3::from(std::array::from_fn(|a| CENTRE[a] + HALF[a] * [-1.0, 1.0][(k >> a) & 1]));
    let vertices = (0..8).map(corner).collect();
    #[rustfmt::skip]
    let triangles = vec![
        [0, 2, 3], [0, 3, 1], [4, 5, 7], [4, 7, 6], // z = -h, +h
        [0, 1, 5], [0, 5, 4], [2, 6, 7], [2, 7, 3], // y = -h, +h
        [0, 4, 6], [0, 6, 2], [1, 3, 7], [1, 7, 5], // x = -h, +h
    ];
    Mesh::new(vertices, triangles, None).unwrap()
}

fn box_sdf(p: &Point3<f64>) -> f64 {
    let q = Vector3::from_fn(|a, _| (p[a] - CENTRE[a]).abs() - HALF[a]);
    q.sup(&Vector3::zeros()).norm() + q.max().min(0.0)
}

/// Where the box SDF is one affine function: (axis, side) of the face whose distance it is.
fn box_face(p: &Point3<f64>) -> Option<(usize, bool)> {
    let q = Vector3::from_fn(|a, _| (p[a] - CENTRE[a]).abs() - HALF[a]);
    let a = q.imax();
    let single = (0..3).all(|b| b == a || (q[b] < 0.0 && q[b] < q[a]));
    single.then_some((a, p[a] > CENTRE[a]))
}

/// The sample's cap: R = 0.6, 0.40 x 0.32, apex at the origin, 10 mm vertex spacing.
fn cap() -> Mesh {
    Dome { cells_x: 40, cells_y: 32, ..Default::default() }.mesh().unwrap()
}

fn sphere_z(x: f64, y: f64) -> f64 {
    (0.36 - x * x - y * y).sqrt() - 0.6
}

/// band / cell and (0.2 + band) / cell are whole numbers: the apex column x = y = 0 and the wall
/// x = 0.2 are node planes.
const CAP_BAND: f64 = 0.06;
const CAP_CELL: f64 = 0.004;

fn cap_field() -> DistanceField {
    DistanceField::build(&cap(), FieldKind::Panel, CAP_BAND, CAP_CELL).unwrap()
}

#[test]
fn box_field_matches_the_analytic_sdf() {
    // A cell that does not divide the band: faces fall between node planes.
    let (band, cell) = (0.03, 0.0047);
    let field = DistanceField::build(&box_mesh(), FieldKind::Closed, band, cell).unwrap();
    let mut rng = StdRng::seed_from_u64(7);
    let (mut exact_cells, mut other_cells) = (0, 0);
    while exact_cells + other_cells < 20_000 {
        let p = Point3::from(std::array::from_fn(|a| CENTRE[a] + rng.random_range(-1.0..1.0) * (HALF[a] + band)));
        let sdf = box_sdf(&p);
        if sdf.abs() >= band {
            continue;
        }
        let v = field.value(&p);
        let u = (p - field.origin) / cell;
        let base = u.map(f64::floor);
        let corners = (0..8).map(|k| field.origin + (base + Vector3::from_fn(|a, _| ((k >> a) & 1) as f64)) * cell);
        let face = box_face(&p);
        if face.is_some() && corners.into_iter().all(|c| box_face(&c) == face) {
            // Trilinear interpolation reproduces an affine function.
            assert!((v - sdf).abs() < 1e-12, "{p:?}: {v} vs {sdf}");
            exact_cells += 1;
        } else {
            // The box SDF is convex, so the interpolant lies above it; the largest gap is at a
            // corner in a cell's centre: (sqrt 3/2 + 3 sqrt 2/2 + 3/2 - 1/2) / 8 = 0.498 cell.
            assert!(v - sdf >= -1e-12 && v - sdf <= 0.5 * cell, "{p:?}: {v} vs {sdf}");
            other_cells += 1;
        }
        if sdf < -0.5 * cell {
            assert!(v < 0.0);
        }
    }
    assert!(exact_cells > 1000 && other_cells > 1000, "{exact_cells} {other_cells}");
    assert!(field.error_m <= 0.5 * cell, "{}", field.error_m);
}

#[test]
fn kind_of_tells_closed_from_open() {
    assert_eq!(DistanceField::kind_of(&box_mesh()), FieldKind::Closed);
    assert_eq!(DistanceField::kind_of(&cap()), FieldKind::Panel);
    // Vertices repeated per triangle (as some OBJ and STL files have them) are still one box.
    let shared = box_mesh();
    let vertices = shared.triangles.iter().flatten().map(|&i| shared.vertices[i as usize]).collect();
    let triangles = (0..12).map(|t| [3 * t, 3 * t + 1, 3 * t + 2]).collect();
    let split = Mesh::new(vertices, triangles, None).unwrap();
    assert_eq!(DistanceField::kind_of(&split), FieldKind::Closed);
    let field = DistanceField::build(&split, FieldKind::Closed, 0.02, 0.005).unwrap();
    assert!(field.value(&Point3::from(CENTRE)) < -0.04);
}

#[test]
fn inward_box_is_still_negative_inside() {
    let mut mesh = box_mesh();
    mesh.triangles.iter_mut().for_each(|t| t.swap(1, 2));
    let field = DistanceField::build(&mesh, FieldKind::Closed, 0.02, 0.005).unwrap();
    let p = Point3::new(CENTRE[0], CENTRE[1], CENTRE[2] + HALF[2] - 0.01);
    assert!((field.value(&p) + 0.01).abs() < 1e-12);
    assert!((field.value(&(p + Vector3::z() * 0.02)) - 0.01).abs() < 1e-12);
}

#[test]
fn panel_is_the_solid_under_the_sheet() {
    let field = cap_field();
    let cell = CAP_CELL;
    // Above the apex: the apex vertex is the nearest point, at exactly h, and the column is a
    // node column, so only the (linear) z interpolation is left.
    for h in [0.001, 0.0123, 0.03, 0.0577] {
        let v = field.value(&Point3::new(0.0, 0.0, h));
        assert!((v - h).abs() < 1e-3 * cell, "h {h}: {v}");
    }
    let mut rng = StdRng::seed_from_u64(11);
    for _ in 0..2000 {
        // At least 2 cells under the sheet and 2 cells inside the footprint: exact <= -1.9 cell,
        // and a 1-Lipschitz field interpolates to within sqrt(3)/2 cell.
        let x = rng.random_range(-0.2 + 2.0 * cell..0.2 - 2.0 * cell);
        let y = rng.random_range(-0.16 + 2.0 * cell..0.16 - 2.0 * cell);
        let z = sphere_z(x, y) - rng.random_range(2.0 * cell..CAP_BAND);
        assert!(field.value(&Point3::new(x, y, z)) < 0.0, "({x}, {y}, {z})");
    }
    for _ in 0..500 {
        // Beside the wall x = 0.2 and below the rim: the wall is the nearest boundary, and so it
        // is for every node of the cell, where the field is x - 0.2, interpolated exactly.
        let y = rng.random_range(-0.1..0.1);
        let z = sphere_z(0.2, y) - rng.random_range(0.01 + cell..CAP_BAND);
        let w = rng.random_range(cell..CAP_BAND);
        let v = field.value(&Point3::new(0.2 + w, y, z));
        assert!((v - w).abs() < 1e-9, "{v} vs {w}");
    }
}

#[test]
fn panel_field_is_continuous_across_the_wall() {
    let field = cap_field();
    let cell = CAP_CELL;
    let e = 1e-5;
    let mut rng = StdRng::seed_from_u64(13);
    for _ in 0..500 {
        let y = rng.random_range(-0.1..0.1);
        let rim = sphere_z(0.2, y);
        // Well below the rim the field is x - 0.2 on both sides.
        let z = rim - rng.random_range(2.0 * cell..CAP_BAND);
        let (inside, outside) = (field.value(&Point3::new(0.2 - e, y, z)), field.value(&Point3::new(0.2 + e, y, z)));
        assert!((inside + e).abs() < 1e-9 && (outside - e).abs() < 1e-9, "{inside} {outside}");
        // Anywhere on the wall: no step. Each gradient component of the interpolant is a node
        // difference over a cell, at most 1, so |grad| <= sqrt 3.
        let z = rim + rng.random_range(-CAP_BAND..CAP_BAND);
        let (inside, outside) = (field.value(&Point3::new(0.2 - e, y, z)), field.value(&Point3::new(0.2 + e, y, z)));
        assert!((inside - outside).abs() <= 2.0 * e * 3f64.sqrt() + 1e-12, "z {z}: {inside} {outside}");
    }
}

#[test]
fn sheet_is_unsigned() {
    let field = DistanceField::build(&cap(), FieldKind::Sheet, CAP_BAND, CAP_CELL).unwrap();
    assert!(field.values.iter().all(|&v| v >= 0.0));
    // Under the apex the sphere is h away; the facets lie inside it by at most their sag, 2e-5 m.
    for h in [0.01, 0.03] {
        assert!((field.value(&Point3::new(0.0, 0.0, h)) - h).abs() < 1e-3 * CAP_CELL);
        assert!((field.value(&Point3::new(0.0, 0.0, -h)) - h).abs() < 3e-5);
    }
    // Beside the footprint, below the rim: no wall, so the rim edge is the nearest, r = 28 mm
    // away; interpolating that cone errs by about cell^2 / (4 r) = 1.4e-4 m.
    let rim = sphere_z(0.2, 0.0);
    let v = field.value(&Point3::new(0.22, 0.0, rim - 0.02));
    assert!((v - 0.02f64.hypot(0.02)).abs() < 3e-4, "{v}");
}

#[test]
fn gradient_matches_finite_differences() {
    let field = cap_field();
    let (lo, hi) = (field.origin, field.origin + Vector3::from_fn(|a, _| (field.dims[a] - 1) as f64) * CAP_CELL);
    let mut rng = StdRng::seed_from_u64(17);
    let mut checked = 0;
    while checked < 2000 {
        // Inside the grid and up to 5 cm beyond it.
        let p = Point3::from(std::array::from_fn(|a| rng.random_range(lo[a] - 0.05..hi[a] + 0.05)));
        let away = (0..3).all(|a| {
            let u = (p[a] - field.origin[a]) / CAP_CELL;
            let beyond = p[a] < lo[a] || p[a] > hi[a];
            let face = (u - u.round()).abs() < 0.01;
            (beyond && (p[a] - lo[a]).abs().min((p[a] - hi[a]).abs()) > 1e-4) || (!beyond && !face)
        });
        if !away {
            continue;
        }
        let (v, g) = field.value_gradient(&p);
        assert_eq!(v, field.value(&p));
        let h = 1e-7;
        let fd = Vector3::from_fn(|a, _| {
            let step = Vector3::ith(a, h);
            (field.value(&(p + step)) - field.value(&(p - step))) / (2.0 * h)
        });
        assert!((g - fd).norm() < 1e-6, "{p:?}: {g:?} vs {fd:?}");
        checked += 1;
    }
}

/// Smallest value over 10,000 evenly spaced samples of the segment, then over 10,000 more
/// between the best sample's neighbours (a V-shaped minimum at a cell face falls between the
/// first samples by up to sqrt(3) / 2 x their spacing, 1e-5 m on a 0.2 m segment).
fn brute_min(field: &DistanceField, a: &Point3<f64>, b: &Point3<f64>) -> f64 {
    let f = |s: f64| field.value(&(a + (b - a) * s));
    let samples = |lo: f64, hi: f64| {
        (0..10_000)
            .map(|i| lo + (hi - lo) * (i as f64 / 9999.0))
            .map(|s| (f(s), s))
            .fold((f64::INFINITY, 0.0), |m, x| if x.0 < m.0 { x } else { m })
    };
    let (_, s) = samples(0.0, 1.0);
    samples((s - 1.0 / 9999.0).max(0.0), (s + 1.0 / 9999.0).min(1.0)).0
}

#[test]
fn segment_min_is_the_smallest_sample() {
    let field = cap_field();
    let mut rng = StdRng::seed_from_u64(19);
    let near = |rng: &mut StdRng| {
        let (x, y): (f64, f64) = (rng.random_range(-0.25..0.25), rng.random_range(-0.2..0.2));
        Point3::new(x, y, sphere_z(x.clamp(-0.2, 0.2), y.clamp(-0.16, 0.16)) + rng.random_range(-0.03..0.03))
    };
    let mut segments: Vec<_> = (0..1000).map(|_| (near(&mut rng), near(&mut rng))).collect();
    // From near the sheet to up to 0.4 m away, far beyond the grid.
    segments.extend((0..200).map(|_| {
        let a = near(&mut rng);
        let out = Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0)).normalize();
        (a, a + out * rng.random_range(0.1..0.4))
    }));
    let a = near(&mut rng);
    segments.push((a, a));
    let (mut worst, mut sum) = (0.0f64, 0.0);
    for (a, b) in &segments {
        let contact = field.segment_min(a, b);
        // The procedure the CUDA kernel mirrors: the first smallest of n evenly spaced samples.
        let n = (((b - a).norm() / (SAMPLE_CELLS * CAP_CELL)).ceil() as usize + 1).max(2);
        let at = |i: usize| a + (b - a) * (i as f64 / (n - 1) as f64);
        let samples: Vec<f64> = (0..n).map(|i| field.value(&at(i))).collect();
        let smallest = samples.iter().copied().fold(f64::INFINITY, f64::min);
        let first = samples.iter().position(|&v| v == smallest).unwrap();
        assert_eq!(contact.s, first as f64 / (n - 1) as f64);
        assert_eq!(contact.point, at(first));
        assert_eq!((contact.value, contact.gradient), field.value_gradient(&contact.point));
        // Below a threshold: the same contact where the smallest sample is below it, else none
        // (whatever the samples the bounds skip).
        for threshold in [smallest - 0.01, smallest, smallest + 1e-9, smallest + 2e-3, smallest + 0.05, 1.0] {
            let expected = (smallest < threshold).then(|| (contact.s, contact.point));
            let below = field.segment_min_below(a, b, threshold);
            assert_eq!(below.map(|c| (c.s, c.point)), expected, "{a:?}-{b:?} below {threshold}");
            // Whichever sample is read first.
            for start in [0.0, 0.37, contact.s] {
                let from = field.segment_min_from(a, b, threshold, start);
                assert_eq!(from.map(|c| (c.s, c.point)), expected, "{a:?}-{b:?} below {threshold} from {start}");
            }
        }
        // The minimum between the samples is at most half a spacing (SAMPLE_CELLS / 2 cells) from
        // a sample, and the interpolant's slope is at most sqrt 3.
        let miss = contact.value - brute_min(&field, a, b);
        assert!(miss > -1e-8 && miss <= 3f64.sqrt() * SAMPLE_CELLS / 2.0 * CAP_CELL, "{a:?}-{b:?}: {miss}");
        (worst, sum) = (worst.max(miss), sum + miss);
    }
    println!(
        "segment_min: above the minimum along the segment by {:.4} mm at most, {:.4} mm on average ({} segments)",
        worst * 1e3,
        sum / segments.len() as f64 * 1e3,
        segments.len()
    );
}

#[test]
fn refuses_bad_input() {
    let mesh = box_mesh();
    assert!(matches!(DistanceField::build(&mesh, FieldKind::Closed, 0.01, 0.0), Err(FieldError::BadInput { .. })));
    assert!(matches!(DistanceField::build(&mesh, FieldKind::Closed, f64::NAN, 0.01), Err(FieldError::BadInput { .. })));
    let error = DistanceField::build(&mesh, FieldKind::Closed, 0.01, 1e-4).unwrap_err();
    assert!(matches!(error, FieldError::TooLarge { .. }));
    assert!(error.to_string().contains("collision.grid_mm"), "{error}");
    let empty = Mesh { vertices: Vec::new(), triangles: Vec::new(), normals: Vec::new() };
    assert!(matches!(DistanceField::build(&empty, FieldKind::Sheet, 0.01, 0.01), Err(FieldError::Empty)));
}

#[test]
fn dome_field_error() {
    let path = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/parts/workpieces/dome.obj"));
    let mesh = Mesh::load(path).unwrap();
    let kind = DistanceField::kind_of(&mesh);
    assert_eq!(kind, FieldKind::Panel);
    let cell = 0.004;
    let field = DistanceField::build(&mesh, kind, 0.12, cell).unwrap();
    println!(
        "dome field, {} mm cells: {:?} nodes, {:.1} MB, error_m {:.3} mm",
        cell * 1e3,
        field.dims,
        field.bytes() as f64 * 1e-6,
        field.error_m * 1e3
    );
    // Any 1-Lipschitz field interpolates to within sqrt(3)/2 cell (the mean corner distance).
    assert!(field.error_m > 0.0 && field.error_m <= 0.75f64.sqrt() * cell, "{}", field.error_m);
}

#[test]
fn vertical_rays_through_shared_edges_find_the_sheet() {
    // A jittered cap: on generic triangles about 1% of rays exactly through an edge miss both
    // triangles by rounding, and need the nudge.
    let mut rng = StdRng::seed_from_u64(5);
    let mut mesh = Dome { cells_x: 20, cells_y: 16, ..Default::default() }.mesh().unwrap();
    for v in &mut mesh.vertices {
        *v += Vector3::new(
            rng.random_range(-0.004..0.004),
            rng.random_range(-0.004..0.004),
            rng.random_range(-0.01..0.01),
        );
    }
    let (lo, hi) = mesh.bounds();
    let exact = Exact::new(&mesh, FieldKind::Panel, lo.z - 1.0, hi.z + 1.0).unwrap();
    let mut checked = 0;
    while checked < 20_000 {
        let t = mesh.triangles[rng.random_range(0..mesh.triangles.len())];
        let k = rng.random_range(0..3);
        let (a, b) = (mesh.vertices[t[k] as usize], mesh.vertices[t[(k + 1) % 3] as usize]);
        let p = a + (b - a) * rng.random::<f64>();
        if p.x > lo.x + 0.02 && p.x < hi.x - 0.02 && p.y > lo.y + 0.02 && p.y < hi.y - 0.02 {
            let top = exact.top(p.x, p.y);
            assert!(top.is_some_and(|z| (z - p.z).abs() < 1e-6), "{p:?}: {top:?}");
            checked += 1;
        }
    }
}
