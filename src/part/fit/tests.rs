use super::*;
use crate::part::{Dome, Mesh};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

const FOOT: [[f64; 2]; 2] = [[-0.2, 0.2], [-0.16, 0.16]];

/// The dome's sphere (R = 0.6 m, apex at the origin): height and unit normal.
fn sphere(x: f64, y: f64) -> (f64, Vector3<f64>) {
    let z = (0.36 - x * x - y * y).sqrt() - 0.6;
    (z, Vector3::new(x, y, z + 0.6) / 0.6)
}

fn dome(cells_x: usize, cells_y: usize) -> Mesh {
    Dome { cells_x, cells_y, ..Default::default() }.mesh().unwrap()
}

/// What a caller passes: 2.5 mean edge lengths.
fn spacing(mesh: &Mesh) -> f64 {
    let edges = mesh.triangles.iter().flat_map(|t| (0..3).map(move |k| (t[k], t[(k + 1) % 3])));
    let sum: f64 = edges.map(|(a, b)| (mesh.vertices[a as usize] - mesh.vertices[b as usize]).norm()).sum();
    2.5 * sum / (3 * mesh.triangles.len()) as f64
}

/// Max position (m) and normal (deg) error against the sphere at the pixel centres of a 288x228
/// raster of the footprint where `keep` holds.
fn sphere_errors(field: &HeightField, keep: impl Fn(f64, f64) -> bool) -> (f64, f64) {
    let (mut dp, mut dn) = (0.0f64, 0.0f64);
    for r in 0..228 {
        for c in 0..288 {
            let x = -0.2 + (c as f64 + 0.5) / 288.0 * 0.40;
            let y = -0.16 + (r as f64 + 0.5) / 228.0 * 0.32;
            if keep(x, y) {
                let ((p, n), (z, m)) = (field.point_normal(x, y), sphere(x, y));
                dp = dp.max((p.z - z).abs());
                dn = dn.max(n.cross(&m).norm().asin().to_degrees());
            }
        }
    }
    (dp, dn)
}

/// Continuity: the largest jump of eval2 across the interior knot lines (1e-7 m either side)
/// stays at 1e-7 times the third derivative; eval2 matches central differences of eval2.
fn check_smooth(field: &HeightField, rng: &mut StdRng) {
    let d = 1e-7;
    let largest = |a: [f64; 6], b: [f64; 6]| (0..6).map(|k| (a[k] - b[k]).abs()).fold(0.0, f64::max);
    for axis in 0..2 {
        for k in 1..field.spans[axis] {
            let knot = field.origin[axis] + k as f64 / field.inv_step[axis];
            for _ in 0..20 {
                let along = rng.random_range(FOOT[1 - axis][0]..FOOT[1 - axis][1]);
                let at = |u: f64| if axis == 0 { field.eval2(u, along) } else { field.eval2(along, u) };
                let jump = largest(at(knot - d), at(knot + d));
                assert!(jump < 1e-5, "jump {jump} across knot {k} of axis {axis}");
            }
        }
    }
    let h = 1e-5;
    for n in 0..400 {
        let (mut x, mut y) = (rng.random_range(FOOT[0][0]..FOOT[0][1]), rng.random_range(FOOT[1][0]..FOOT[1][1]));
        if n % 2 == 0 {
            // On a knot crossing, where the third derivative jumps: differences of the slope are
            // off there by h/4 times the jump.
            let on_knot = |u: f64, a: usize| {
                field.origin[a] + ((u - field.origin[a]) * field.inv_step[a]).round() / field.inv_step[a]
            };
            (x, y) = (on_knot(x, 0), on_knot(y, 1));
        }
        let f = field.eval2(x, y);
        let [xp, xm, yp, ym] = [(h, 0.0), (-h, 0.0), (0.0, h), (0.0, -h)].map(|(u, v)| field.eval2(x + u, y + v));
        // (term of f, term differenced, along x?)
        for (k, of, along_x) in [(1, 0, true), (2, 0, false), (3, 1, true), (4, 1, false), (4, 2, true), (5, 2, false)]
        {
            let diff = (if along_x { xp[of] - xm[of] } else { yp[of] - ym[of] }) / (2.0 * h);
            let tol = if n % 2 == 0 && k >= 3 { 1e-4 } else { 1e-6 };
            assert!((f[k] - diff).abs() < tol, "term {k} at ({x}, {y}): {} vs {diff}", f[k]);
        }
        let (z, zx, zy) = field.eval(x, y);
        assert!((z - f[0]).abs() < 1e-15 && (zx - f[1]).abs() < 1e-12 && (zy - f[2]).abs() < 1e-12);
    }
}

#[test]
fn reproduces_a_quadratic() {
    let mut rng = StdRng::seed_from_u64(11);
    let q = |x: f64, y: f64| 0.03 - 0.2 * x + 0.1 * y + 0.8 * x * x - 0.5 * x * y - 1.3 * y * y;
    let points: Vec<_> = (0..400)
        .map(|_| (rng.random_range(-0.3..0.5), rng.random_range(-0.2..0.4)))
        .map(|(x, y)| Point3::new(x, y, q(x, y)))
        .collect();
    let (field, report) = HeightField::fit(&points, [-0.3, 0.5], [-0.2, 0.4], 0.1).unwrap();
    assert!(report.spans == [8, 6] && report.max_mm < 1e-6, "{report:?}");
    let mut worst = [0.0f64; 6];
    for n in 0..2000 {
        let m = if n % 2 == 0 { 0.0 } else { 0.05 }; // half of them up to 5 cm outside
        let (x, y) = (rng.random_range(-0.3 - m..0.5 + m), rng.random_range(-0.2 - m..0.4 + m));
        let exact = [q(x, y), -0.2 + 1.6 * x - 0.5 * y, 0.1 - 0.5 * x - 2.6 * y, 1.6, -0.5, -2.6];
        let f = field.eval2(x, y);
        (0..6).for_each(|k| worst[k] = worst[k].max((f[k] - exact[k]).abs()));
    }
    println!("quadratic: largest errors of z, zx, zy, zxx, zxy, zyy {:?}", worst.map(|e| format!("{e:.1e}")));
    assert!(worst[0] < 1e-9 && worst[1] < 1e-8 && worst[2] < 1e-8 && worst[3..].iter().all(|&e| e < 1e-6));

    // The same points transposed: more control values along y, the other order of unknowns.
    let swapped: Vec<_> = points.iter().map(|p| Point3::new(p.y, p.x, p.z)).collect();
    let (transposed, _) = HeightField::fit(&swapped, [-0.2, 0.4], [-0.3, 0.5], 0.1).unwrap();
    for _ in 0..100 {
        let (x, y) = (rng.random_range(-0.3..0.5), rng.random_range(-0.2..0.4));
        let ((z, zx, zy), (tz, tzx, tzy)) = (field.eval(x, y), transposed.eval(y, x));
        assert!((z - tz).abs() < 1e-9 && (zx - tzy).abs() < 1e-8 && (zy - tzx).abs() < 1e-8);
    }

    // Four corners of a tilted plate (a two-triangle mesh): the plane, even asked for fine spans.
    let plate = |x: f64, y: f64| 0.01 + 0.1 * x - 0.05 * y;
    let corners: Vec<_> =
        [(-0.2, -0.16), (0.2, -0.16), (0.2, 0.16), (-0.2, 0.16)].map(|(x, y)| Point3::new(x, y, plate(x, y))).into();
    for spacing in [1.0, 0.01] {
        let (field, _) = HeightField::fit(&corners, FOOT[0], FOOT[1], spacing).unwrap();
        let (x, y) = (rng.random_range(-0.2..0.2), rng.random_range(-0.16..0.16));
        assert!((field.eval(x, y).0 - plate(x, y)).abs() < 1e-7);
    }
}

#[test]
fn continuous_across_knots() {
    let mut rng = StdRng::seed_from_u64(5);
    let g = |x: f64, y: f64| 0.01 * (9.0 * x).sin() * (7.0 * y).cos() + 0.02 * x * y;
    let points: Vec<_> = (0..3000)
        .map(|_| (rng.random_range(FOOT[0][0]..FOOT[0][1]), rng.random_range(FOOT[1][0]..FOOT[1][1])))
        .map(|(x, y)| Point3::new(x, y, g(x, y)))
        .collect();
    let (field, report) = HeightField::fit(&points, FOOT[0], FOOT[1], 0.03).unwrap();
    assert!(report.spans[0] >= 13 && report.spans[1] >= 10, "{report:?}");
    check_smooth(&field, &mut rng);
}

#[test]
fn follows_the_sphere_cap() {
    // Also an irregular mesh: interior vertices moved in the plane by up to 30% of a cell (edge
    // vertices only along their edge), heights recomputed on the sphere.
    let jittered = |cells_x: usize, cells_y: usize, seed: u64| {
        let mut mesh = dome(cells_x, cells_y);
        let mut rng = StdRng::seed_from_u64(seed);
        for p in &mut mesh.vertices {
            if p.x.abs() < 0.2 - 1e-9 {
                p.x += rng.random_range(-0.3..0.3) * 0.40 / cells_x as f64;
            }
            if p.y.abs() < 0.16 - 1e-9 {
                p.y += rng.random_range(-0.3..0.3) * 0.32 / cells_y as f64;
            }
            p.z = sphere(p.x, p.y).0;
        }
        Mesh::new(mesh.vertices, mesh.triangles, None).unwrap()
    };
    let cases = [("8x6", dome(8, 6)), ("32x24", dome(32, 24)), ("128x96", dome(128, 96))];
    let cases = cases.into_iter().chain([("8x6 jittered", jittered(8, 6, 4)), ("32x24 jittered", jittered(32, 24, 3))]);
    let mut rng = StdRng::seed_from_u64(9);
    for (name, mesh) in cases {
        let start = std::time::Instant::now();
        let (field, report) = HeightField::fit(&mesh.vertices, FOOT[0], FOOT[1], spacing(&mesh)).unwrap();
        let ms = 1e3 * start.elapsed().as_secs_f64();
        let (dp, dn) = sphere_errors(&field, |_, _| true);
        let (mm, spans, off, um) = (1e3 * spacing(&mesh), report.spans, report.max_mm, 1e6 * dp);
        println!(
            "dome {name}: spacing {mm:.1} mm, spans {spans:?}, fit {ms:.1} ms, vertices off by {off:.1e} mm at most; \
             raster: position {um:.3} um, normal {dn:.5} deg"
        );
        assert!(dp < 5e-6 && dn < 0.01 && report.max_mm < 0.005, "{name}: {dp} m, {dn} deg, {report:?}");
        check_smooth(&field, &mut rng);
    }
    // Vertices 5 um off the sphere at random: the caller's spans are kept, not refined into the noise.
    let mut mesh = dome(128, 96);
    mesh.vertices.iter_mut().for_each(|p| p.z += rng.random_range(-5e-6..5e-6));
    let (_, report) = HeightField::fit(&mesh.vertices, FOOT[0], FOOT[1], spacing(&mesh)).unwrap();
    assert!(report.spans == [43, 34] && report.max_mm < 0.01, "{report:?}");
}

#[test]
fn timing() {
    use rayon::prelude::*;
    let mesh = dome(250, 200);
    let start = std::time::Instant::now();
    let (field, report) = HeightField::fit(&mesh.vertices, FOOT[0], FOOT[1], spacing(&mesh)).unwrap();
    let fit = start.elapsed().as_secs_f64();
    let n = 1 << 20;
    let xy = |i: usize| (-0.2 + 0.4 * (i % 1024) as f64 / 1024.0, -0.16 + 0.32 * (i / 1024) as f64 / 1024.0);
    let start = std::time::Instant::now();
    let one: f64 = (0..n).map(|i| field.point_normal(xy(i).0, xy(i).1).1.z).sum();
    let serial = start.elapsed().as_secs_f64() * 1e9 / n as f64;
    let _ = (0..n).into_par_iter().map(|i| field.eval(xy(i).0, xy(i).1).0).sum::<f64>(); // start the pool
    let start = std::time::Instant::now();
    let all: f64 = (0..n).into_par_iter().map(|i| field.point_normal(xy(i).0, xy(i).1).1.z).sum();
    let parallel = start.elapsed().as_secs_f64() * 1e9 / n as f64;
    assert!((one - all).abs() < 1e-6 * n as f64);
    let (count, spans, ms, threads) = (mesh.vertices.len(), report.spans, 1e3 * fit, rayon::current_num_threads());
    println!(
        "dome 250x200 ({count} vertices): spans {spans:?}, fit {ms:.0} ms; point_normal: {serial:.1} ms per million \
         points on one thread, {parallel:.1} ms on {threads}"
    );
}

#[test]
fn refuses_what_is_not_a_height_field() {
    // A step: two flat sheets joined by a vertical wall at x = 0.
    let step = [(-0.02, 0.0), (-0.01, 0.0), (0.0, 0.0), (0.0, 0.005), (0.01, 0.005), (0.02, 0.005)];
    let wall: Vec<_> = (0..5).flat_map(|j| step.map(|(x, z)| Point3::new(x, 0.01 * j as f64, z))).collect();
    let error = HeightField::fit(&wall, [-0.02, 0.02], [0.0, 0.04], 0.01).unwrap_err();
    let text = error.to_string();
    assert!(matches!(error, FitError::Overhang { first: 2, second: 3, .. }), "{text}");
    assert!(text.contains("vertices 2 and 3") && text.contains("not a height field"), "{text}");

    // A sheet curled over itself, x = sin u, z = -cos u for u up to 2.5 rad: its vertices do not
    // meet over one (x, y), its triangles past u = pi/2 face down.
    let curl: Vec<_> = (0..33).map(|k| (2.5 * (k % 11) as f64 / 10.0, 0.05 * (k / 11) as f64)).collect();
    let curl: Vec<_> = curl.iter().map(|&(u, y)| Point3::new(0.1 * u.sin(), y, -0.1 * u.cos())).collect();
    let quads = (0..2u32).flat_map(|j| (0..10u32).map(move |i| 11 * j + i));
    let triangles: Vec<_> = quads.flat_map(|k| [[k, k + 1, k + 12], [k, k + 12, k + 11]]).collect();
    let error = HeightField::check_triangles(&curl, &triangles).unwrap_err();
    let text = error.to_string();
    assert!(matches!(error, FitError::FacingDown { triangle: 12, .. }), "{text}");
    assert!(text.contains("triangle 12") && text.contains("not a height field"), "{text}");

    // The dome passes with either winding.
    let mesh = dome(8, 6);
    HeightField::check_triangles(&mesh.vertices, &mesh.triangles).unwrap();
    let flipped: Vec<_> = mesh.triangles.iter().map(|&[a, b, c]| [a, c, b]).collect();
    HeightField::check_triangles(&mesh.vertices, &flipped).unwrap();

    // Vertices on one line, too few vertices, a NaN.
    let line: Vec<_> = (0..10).map(|i| Point3::new(0.01 * i as f64, 0.0, 0.0)).collect();
    let error = HeightField::fit(&line, [0.0, 0.1], [-0.05, 0.05], 0.02).unwrap_err();
    assert!(matches!(error, FitError::Singular { .. }), "{error}");
    let error = HeightField::fit(&line[..2], [0.0, 0.1], [-0.05, 0.05], 0.02).unwrap_err();
    assert!(matches!(error, FitError::TooFewVertices { count: 2, .. }), "{error}");
    let mut bad = mesh.vertices.clone();
    bad[7].z = f64::NAN;
    assert!(matches!(HeightField::fit(&bad, FOOT[0], FOOT[1], 0.1), Err(FitError::NonFinite { vertex: 7, .. })));
}

#[test]
fn fills_holes_and_irregular_outlines() {
    let disc = |x: f64, y: f64, margin: f64| (x - 0.03).hypot(y + 0.02) < 0.06 + margin;
    let corner = |x: f64, y: f64, margin: f64| x > 0.12 - margin && y > 0.09 - margin;
    for (cells_x, cells_y) in [(32, 24), (128, 96)] {
        let mesh = dome(cells_x, cells_y);
        let kept: Vec<_> =
            mesh.vertices.iter().copied().filter(|p| !disc(p.x, p.y, 0.0) && !corner(p.x, p.y, 0.0)).collect();
        let (field, report) = HeightField::fit(&kept, FOOT[0], FOOT[1], spacing(&mesh)).unwrap();
        let cell = 0.40 / cells_x as f64;
        let (dp, dn) = sphere_errors(&field, |x, y| !disc(x, y, cell) && !corner(x, y, cell));
        let (gp, gn) = sphere_errors(&field, |x, y| disc(x, y, 0.0) || corner(x, y, 0.0));
        let (spans, um, gap_um) = (report.spans, 1e6 * dp, 1e6 * gp);
        println!(
            "dome {cells_x}x{cells_y} less a disc and a corner: spans {spans:?}; a cell or more from the gaps: \
             {um:.3} um, {dn:.5} deg; in the gaps: {gap_um:.1} um, {gn:.3} deg"
        );
        assert!(dp < 5e-6 && dn < 0.01 && gp < 2e-4 && gn < 0.5, "{dp} m, {dn} deg; gaps {gp} m, {gn} deg");
        check_smooth(&field, &mut StdRng::seed_from_u64(2));
    }
}
