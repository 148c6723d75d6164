//! A part as CAD exports it: the sample dome in millimetres, far from the
//! origin (offset by (1300, 1500, 2500) mm), with an irregular outline (an
//! ellipse with a notch cut out), as an ASCII STL triangle soup; placed
//! with part.origin, part.units and an image of a given size, turned.

use std::fmt::Write as _;
use std::path::Path;
use std::process::{Command, Output};

use engrave::part::Dome;

fn engrave(args: &[&str], dir: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_engrave")).args(args).current_dir(dir).output().expect("engrave runs")
}

fn text(out: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr))
}

/// The CAD-style panel as ASCII STL text.
fn cad_panel() -> String {
    let mesh = Dome::default().mesh().unwrap();
    let offset = [1300.0, 1500.0, 2500.0];
    let inside = |x: f64, y: f64| {
        let ellipse = (x / 0.19).powi(2) + (y / 0.15).powi(2) < 1.0;
        let notch = x > 0.12 && y.abs() < 0.04;
        ellipse && !notch
    };
    let mut stl = String::from("solid cad_panel\n");
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|i| mesh.vertices[i as usize]);
        let centroid = (a.coords + b.coords + c.coords) / 3.0;
        if !inside(centroid.x, centroid.y) {
            continue;
        }
        let n = (b - a).cross(&(c - a)).normalize();
        writeln!(stl, "  facet normal {} {} {}\n    outer loop", n.x, n.y, n.z).unwrap();
        for p in [a, b, c] {
            let mm = [p.x * 1e3 + offset[0], p.y * 1e3 + offset[1], p.z * 1e3 + offset[2]];
            writeln!(stl, "      vertex {:.6} {:.6} {:.6}", mm[0], mm[1], mm[2]).unwrap();
        }
        stl += "    endloop\n  endfacet\n";
    }
    stl + "endsolid cad_panel\n"
}

const PLACED: [&str; 8] =
    ["--set", "part.origin=\"center\"", "--set", "part.units=\"mm\"", "--set", "image.rotation=30", "--device", "cpu"];

#[test]
fn a_cad_part_in_millimetres_far_from_the_origin_runs_with_a_sized_turned_image() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("panel.stl"), cad_panel()).unwrap();
    let args = [
        &["run", "--part", "panel.stl", "--raster", "288x228", "--set", "image.size=[150,110]", "--out", "out"][..],
        &PLACED,
    ]
    .concat();
    let out = engrave(&args, dir.path());
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("tracking: ok"), "{}", text(&out));
    let plan: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("out/plan.json")).unwrap()).unwrap();
    // The origin in the file: the bounding box's centre, in millimetres.
    let origin = &plan["part_frame"]["origin_in_file"];
    assert!(
        (origin[0].as_f64().unwrap() - 1300.0).abs() < 5.0 && (origin[1].as_f64().unwrap() - 1500.0).abs() < 5.0,
        "{origin}"
    );
    assert!((plan["placement"]["width_m"].as_f64().unwrap() - 0.15).abs() < 1e-12);
    assert!((plan["pixel_pitch_m"][0].as_f64().unwrap() - 0.15 / 288.0).abs() < 1e-12);
    // The feed is a speed over the surface: constant while the process is on.
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("out/report.json")).unwrap()).unwrap();
    let speed = &report["verdict"]["program"]["surface_speed_mm_s"];
    let (p1, p99, median) =
        (speed["p1"].as_f64().unwrap(), speed["p99"].as_f64().unwrap(), speed["median"].as_f64().unwrap());
    assert!((p99 - p1) / median <= 0.01, "{speed}");
}

#[test]
fn the_smooth_surface_makes_the_jerk_independent_of_the_mesh_file() {
    let dir = tempfile::tempdir().unwrap();
    let made = engrave(&["make-dome", "--out", ".", "--cells", "32x24"], dir.path());
    assert!(made.status.success(), "{}", text(&made));
    let jerk = |mesh: &str, surface: &str| -> f64 {
        let name = format!("{mesh}-{surface}");
        let set = format!("part.surface=\"{surface}\"");
        let args =
            ["solve", "--part", mesh, "--raster", "96x76", "--device", "cpu", "--set", &set, "--out", &name, "-q"];
        let out = engrave(&args, dir.path());
        assert!(out.status.success(), "{}", text(&out));
        let report: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join(&name).join("report.json")).unwrap())
                .unwrap();
        report["metrics"]["image"]["qddd_mean"].as_f64().unwrap()
    };
    let (obj, stl) = (jerk("dome.obj", "smooth"), jerk("dome.stl", "smooth"));
    assert!((obj - stl).abs() <= 0.1 * obj, "smooth: OBJ {obj} against STL {stl}");
    // From the triangles, the STL's face normals put a jerk at every edge.
    let stl_mesh = jerk("dome.stl", "mesh");
    assert!(stl_mesh > 1.5 * stl, "mesh STL {stl_mesh} against smooth {stl}");
}

#[test]
fn too_large_an_image_is_refused_with_where_it_misses_and_a_size_that_fits() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("panel.stl"), cad_panel()).unwrap();
    let args = [
        &["plan", "--part", "panel.stl", "--raster", "96x76", "--set", "image.size=[360,280]", "--out", "out"][..],
        &PLACED[..6],
    ]
    .concat();
    let out = engrave(&args, dir.path());
    assert_eq!(out.status.code(), Some(4), "{}", text(&out));
    let message = text(&out);
    assert!(message.contains("image pixels miss the part") && message.contains("mm of the part frame"), "{message}");
    assert!(message.contains("image.size = ["), "{message}");
    assert!(dir.path().join("out/toolpath_off_part.png").exists(), "{message}");
    assert!(!dir.path().join("out/plan.json").exists());
    // The suggested size plans.
    let suggested = message.split("image.size = [").nth(1).and_then(|r| r.split(']').next()).unwrap();
    let size = format!("image.size=[{suggested}]");
    let args =
        [&["plan", "--part", "panel.stl", "--raster", "96x76", "--set", &size, "--out", "fits"][..], &PLACED[..6]]
            .concat();
    let out = engrave(&args, dir.path());
    assert!(out.status.success(), "{size}: {}", text(&out));
}
