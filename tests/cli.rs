//! End-to-end runs of the `engrave` binary in temporary directories.

use std::path::Path;
use std::process::{Command, Output};

use engrave::config::{JobDocument, JobFile};

fn engrave(args: &[&str], dir: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_engrave")).args(args).current_dir(dir).output().expect("engrave runs")
}

fn sample(relative: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("parts").join(relative).display().to_string()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Runs `args` with `--out never` and checks it fails with `code` and a message containing `needle`.
fn refused(args: &[&str], dir: &Path, code: i32, needle: &str) -> Output {
    let out = engrave(&[args, &["--out", "never"]].concat(), dir);
    assert_eq!(out.status.code(), Some(code), "{args:?}: {}", stderr(&out));
    assert!(stderr(&out).contains(needle), "{args:?}: {}", stderr(&out));
    out
}

fn read_npy(path: &Path) -> (Vec<u64>, Vec<f64>) {
    let bytes = std::fs::read(path).unwrap();
    let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
    let shape = npy.shape().to_vec();
    (shape, npy.into_vec::<f64>().unwrap())
}

#[test]
fn plan_writes_consistent_targets() {
    let dir = tempfile::tempdir().unwrap();
    let args = ["plan", "--raster", "16x12", "--overscan", "3", "--csv-tables", "--out", "job", "--quiet"];
    let out = engrave(&args, dir.path());
    assert!(out.status.success(), "{}", stderr(&out));
    let job = dir.path().join("job");
    let (frames, per_row) = (12 * (16 + 6), 16 + 6);

    let (shape, data) = read_npy(&job.join("targets.npy"));
    assert_eq!(shape, [frames as u64, 11]);
    let csv = std::fs::read_to_string(job.join("targets.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("px,py,pz,ax,ay,az,power,in_image,row,col,t"));
    let rows: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|v| v.parse().unwrap()).collect()).collect();
    assert_eq!(rows.len(), frames);
    for (i, row) in rows.iter().enumerate() {
        assert_eq!(row.as_slice(), &data[i * 11..(i + 1) * 11], "CSV and NPY agree exactly at frame {i}");
        let axis = (row[3] * row[3] + row[4] * row[4] + row[5] * row[5]).sqrt();
        assert!((axis - 1.0).abs() < 1e-12, "unit tool axis");
        assert!(row[5] < -0.75, "the tool points down into the dome");
        assert!((0.0..=1.0).contains(&row[6]));
        let in_image = (0.0..16.0).contains(&row[9]);
        assert_eq!(row[7], in_image as u8 as f64);
        assert_eq!(row[8], (i / per_row) as f64);
        assert!((row[10] - i as f64 / 120.0).abs() < 1e-12);
        // The sample pose puts the apex at (0.50, 0, 0.25), the panel 0.32 m deep
        // along x, 0.40 m wide along y, tilted by 0.2 rad.
        if in_image {
            assert!(
                (0.3..=0.7).contains(&row[0]) && row[1].abs() <= 0.205 && (0.15..=0.3).contains(&row[2]),
                "{row:?}"
            );
        }
    }
    assert!(
        rows.iter().any(|r| r[6] > 0.5) && rows.iter().any(|r| r[7] == 1.0 && r[6] < 0.1),
        "the image has dark and light pixels"
    );

    let plan: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(job.join("plan.json")).unwrap()).unwrap();
    assert_eq!(plan["frames"], frames);
    assert_eq!(plan["raster"]["width"], 16);
    assert_eq!(plan["overscan"], 3);
    assert_eq!(plan["tool"]["link"], "tool");
    assert_eq!(plan["tool"]["standoff"], 0.0);
    assert_eq!(plan["pose"]["x"], 0.5);
    assert!(plan["timings_s"]["ray_cast"].as_f64().unwrap() >= 0.0);

    let picture = image::open(job.join("toolpath.png")).unwrap();
    assert!(picture.width() >= 16 * 3 && picture.height() >= 12 * 3);
    let leftovers: Vec<_> = std::fs::read_dir(&job)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains("partial"))
        .collect();
    assert!(leftovers.is_empty(), "no temporary files left behind");
}

#[test]
fn other_parts_images_and_poses() {
    let dir = tempfile::tempdir().unwrap();
    let args = [
        "plan",
        "--part",
        &sample("workpieces/dome.stl"),
        "--image",
        &sample("images/calibration.png"),
        "--raster",
        "24x19",
        "--pose",
        "0.5,-0.05,0.3,0,0,0.3",
        "--overscan",
        "2",
        "--out",
        "stl",
        "-q",
    ];
    let out = engrave(&args, dir.path());
    assert!(out.status.success(), "{}", stderr(&out));
    let (shape, data) = read_npy(&dir.path().join("stl/targets.npy"));
    assert_eq!(shape, [(24 + 2 * 2) * 19, 11]);
    assert!((data[2 * 11 + 2] - 0.3).abs() < 0.06, "first pixel near the pose height");
}

#[test]
fn bad_input_gets_a_clear_error_and_its_exit_code() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("broken.png"), b"not a png").unwrap();
    std::fs::write(dir.path().join("robot.urdf"), b"<robot name='r'><link name='a'>").unwrap();
    std::fs::write(dir.path().join("poses.txt"), b"0.5 0 0.25 0 0 90\n0.5 0 0.25 0 0\n").unwrap();
    let search = ["search-pose", "--raster", "8x6", "--overscan", "2", "--device", "cpu"];
    let cases: [(&[&str], i32, &str); 14] = [
        (&["plan", "--raster", "100000x100000"], 4, "MiB of memory"),
        (&["plan", "--image", "missing.png"], 3, "missing.png"),
        (&["plan", "--image", "broken.png"], 3, "broken.png"),
        (&["plan", "--part", "missing.obj"], 3, "missing.obj"),
        (&["plan", "--robot", "robot.urdf"], 3, "robot.urdf"),
        (&["plan", "--tip", "gripper", "--raster", "8x6"], 3, "gripper"),
        (&["plan", "--pose", "2.0,0,0.25,0,0,0", "--raster", "8x6"], 4, "out of the arm's reach"),
        (&["plan", "--raster", "12by9"], 2, "WIDTHxHEIGHT"),
        (&[&search[..], &["--candidates", "poses.txt"]].concat(), 3, "candidates line 2: pose takes 6 numbers"),
        (&[&search[..], &["--candidates", "none.txt"]].concat(), 3, "reading none.txt"),
        (&[&search[..], &["--dx=1", "--score-weights", "1,2"]].concat(), 2, "--score-weights takes 3 numbers"),
        (&[&search[..], &["--dx=1", "--max-position-error=-1"]].concat(), 2, "must be a positive number"),
        (
            &["solve", "--raster", "8x6", "--overscan", "2", "--device", "gpu", "--backend", "dense"],
            2,
            "runs on the CPU only",
        ),
        (
            &["solve", "--raster", "8x6", "--overscan", "2", "--set", "solver.deep_segment_length=1"],
            2,
            "must be at least 2",
        ),
    ];
    for (args, code, needle) in cases {
        let out = refused(args, dir.path(), code, needle);
        assert!(!stderr(&out).contains("panicked"), "{args:?}");
        assert!(!dir.path().join("never/targets.npy").exists(), "{args:?} wrote output");
    }
}

#[test]
fn help_explains_every_flag_with_units() {
    let dir = tempfile::tempdir().unwrap();
    let out = engrave(&["plan", "--help"], dir.path());
    assert!(out.status.success());
    let help = String::from_utf8_lossy(&out.stdout);
    for flag in ["--image", "--part", "--pose", "--robot", "--tip", "--raster", "--overscan", "--out", "--power"] {
        assert!(help.contains(flag), "{flag} missing from help");
    }
    assert!(help.contains("metres") && help.contains("radians"));
}

#[test]
fn make_dome_and_make_images_reproduce_the_committed_samples() {
    let dir = tempfile::tempdir().unwrap();
    assert!(engrave(&["make-dome", "--out", "parts"], dir.path()).status.success());
    assert!(engrave(&["make-images", "--out", "images"], dir.path()).status.success());
    for (made, committed) in [
        ("parts/dome.obj", "workpieces/dome.obj"),
        ("parts/dome.stl", "workpieces/dome.stl"),
        ("images/engrave-sample.png", "images/engrave-sample.png"),
        ("images/calibration.png", "images/calibration.png"),
    ] {
        let a = std::fs::read(dir.path().join(made)).unwrap();
        let b = std::fs::read(sample(committed)).unwrap();
        assert!(a == b, "{made} differs from the committed parts/{committed}");
    }
    let sample_image = image::open(dir.path().join("images/engrave-sample.png")).unwrap();
    assert_eq!((sample_image.width(), sample_image.height()), (1152, 912));
}

#[test]
fn the_tables_are_text_only_on_request() {
    let dir = tempfile::tempdir().unwrap();
    let out = engrave(&["plan", "--raster", "8x6", "--overscan", "2", "--out", "plain", "-q"], dir.path());
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(dir.path().join("plain/targets.npy").exists());
    assert!(!dir.path().join("plain/targets.csv").exists(), "targets.csv without output.csv_tables");
    let out = engrave(
        &["plan", "--raster", "8x6", "--overscan", "2", "--set", "output.csv_tables=true", "--out", "text", "-q"],
        dir.path(),
    );
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(dir.path().join("text/targets.csv").exists(), "no targets.csv with output.csv_tables = true");
}

#[test]
fn solve_writes_joints_and_a_report() {
    let dir = tempfile::tempdir().unwrap();
    let args = ["solve", "--raster", "12x8", "--overscan", "2", "--iters", "6", "--csv-tables", "--out", "job", "-q"];
    let out = engrave(&args, dir.path());
    assert!(out.status.success(), "{}", stderr(&out));
    let job = dir.path().join("job");
    let frames = 8 * (12 + 4);
    let (shape, q) = read_npy(&job.join("joints.npy"));
    assert_eq!(shape, [frames as u64, 7]);
    assert!(q.iter().all(|v| v.is_finite()));
    let csv = std::fs::read_to_string(job.join("joints.csv")).unwrap();
    assert!(csv.starts_with("frame,t,fr3_joint1,"));
    assert_eq!(csv.lines().count(), frames + 1);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(job.join("report.json")).unwrap()).unwrap();
    for key in
        ["frames", "dofs", "backend", "device", "iterations", "cost_trace", "time_s", "peak_rss_bytes", "metrics"]
    {
        assert!(!report[key].is_null(), "report.json lacks {key}");
    }
    assert_eq!(report["frames"], frames);
    assert_eq!(report["cost_trace"].as_array().unwrap().len(), 7);
    for set in ["image", "all"] {
        for key in
            ["pos_err_mm", "axis_err_deg", "qdd_peak", "qddd_mean", "qddd_max", "limit_margin_rad", "vel_limit_use"]
        {
            assert!(!report["metrics"][set][key].is_null(), "metrics.{set}.{key}");
        }
    }
    for key in ["plan", "solve", "total"] {
        assert!(report["time_s"][key].as_f64().unwrap() >= 0.0);
    }
    assert!(job.join("targets.npy").exists() && job.join("toolpath.png").exists(), "plan outputs too");

    let bad = engrave(&["solve", "--raster", "8x6", "--weight", "axis=-1", "--out", "bad"], dir.path());
    assert_eq!(bad.status.code(), Some(2), "{}", stderr(&bad));
    assert!(stderr(&bad).contains("axis"));
    let unknown = engrave(&["solve", "--raster", "8x6", "--weight", "stiffness=1", "--out", "bad"], dir.path());
    assert_eq!(unknown.status.code(), Some(2));
    assert!(stderr(&unknown).contains("stiffness"));
    // Without a device, --device gpu is an error that says so; with one, the report names it.
    let gpu = engrave(&["solve", "--raster", "8x6", "--overscan", "1", "--device", "gpu", "--out", "gpu"], dir.path());
    if gpu.status.success() {
        let report: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join("gpu/report.json")).unwrap()).unwrap();
        assert_eq!(report["device"], "gpu");
    } else {
        assert!(stderr(&gpu).contains("no CUDA device"), "{}", stderr(&gpu));
    }
}

#[test]
fn run_writes_programs_pictures_and_a_report() {
    let dir = tempfile::tempdir().unwrap();
    let args = [
        "run",
        "--raster",
        "24x16",
        "--overscan",
        "4",
        "--iters",
        "8",
        "--compare",
        "--csv-1khz",
        "--out",
        "job",
        "-q",
    ];
    let out = engrave(&args, dir.path());
    assert!(out.status.success(), "{}", stderr(&out));
    let job = dir.path().join("job");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(job.join("report.json")).unwrap()).unwrap();
    let samples = report["retime"]["samples"].as_u64().unwrap() as usize;
    assert!(report["retime"]["duration_s"].as_f64().unwrap() > 0.0);
    assert!(report["feed_mm_s"].as_f64().unwrap() > 0.0);

    // program.csv and program.npy hold the same samples: t, 7 joints, power.
    let (shape, rows) = read_npy(&job.join("program.npy"));
    assert_eq!(shape, [samples as u64, 9]);
    let csv = std::fs::read_to_string(job.join("program.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next().unwrap().split(',').collect::<Vec<_>>()[..3], ["t_s", "fr3_joint1_rad", "fr3_joint2_rad"]);
    let parsed: Vec<f64> = lines.flat_map(|l| l.split(',').map(|v| v.parse::<f64>().unwrap())).collect();
    assert_eq!(parsed.len(), rows.len());
    assert!(parsed.iter().zip(&rows).all(|(a, b)| a == b), "program.csv and program.npy differ");
    // Uniform at --rate (120 Hz), and the 1 kHz file spans the same time.
    assert!(rows.chunks(9).enumerate().all(|(k, r)| (r[0] - k as f64 / 120.0).abs() < 1e-9));
    // The 1 kHz stream: the .npy always, the CSV on request, the same samples.
    let (fast_shape, fast) = read_npy(&job.join("program_1khz.npy"));
    assert_eq!(fast_shape[1], 9);
    let fast_csv = std::fs::read_to_string(job.join("program_1khz.csv")).unwrap();
    let parsed: Vec<f64> =
        fast_csv.lines().skip(1).flat_map(|l| l.split(',').map(|v| v.parse::<f64>().unwrap())).collect();
    assert!(
        parsed.len() == fast.len() && parsed.iter().zip(&fast).all(|(a, b)| a == b),
        "the 1 kHz CSV and .npy differ"
    );
    assert!(fast.chunks(9).enumerate().all(|(k, r)| (r[0] - k as f64 / 1000.0).abs() < 1e-9));
    assert!((fast[fast.len() - 9] - rows[(samples - 1) * 9]).abs() < 0.01);
    let plain =
        engrave(&["run", "--raster", "8x6", "--overscan", "1", "--iters", "2", "--out", "plain", "-q"], dir.path());
    assert!(plain.status.success(), "{}", stderr(&plain));
    assert!(dir.path().join("plain/program_1khz.npy").exists() && !dir.path().join("plain/program_1khz.csv").exists());

    // Pictures: the comparison has the single map's height (same raster, same magnification).
    let single = image::open(job.join("excitation.png")).unwrap();
    let compare = image::open(job.join("compare_excitation.png")).unwrap();
    assert_eq!(single.height(), compare.height());
    for name in ["acceleration.png", "reversal.png", "joints.npy", "targets.npy", "toolpath.png"] {
        assert!(job.join(name).exists(), "{name}");
    }

    // Without the rerun feature, --rerun is a usage error that says how to get it.
    if !cfg!(feature = "rerun") {
        let rr = engrave(&["run", "--raster", "8x6", "--overscan", "1", "--rerun", "x.rrd", "--out", "rr"], dir.path());
        assert_eq!(rr.status.code(), Some(2), "{}", stderr(&rr));
        assert!(stderr(&rr).contains("--features rerun"));
    }

    // A feed that is not a speed is a usage error that names the flag, and writes nothing.
    let bad = engrave(&["run", "--raster", "8x6", "--overscan", "1", "--feed=-3", "--out", "bad"], dir.path());
    assert_eq!(bad.status.code(), Some(2), "{}", stderr(&bad));
    assert!(stderr(&bad).contains("--feed"));
    assert!(!dir.path().join("bad/program.csv").exists());
}

#[test]
fn run_writes_a_job_file_and_runs_it() {
    let dir = tempfile::tempdir().unwrap();
    let report = |path: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(dir.path().join(path)).unwrap()).unwrap()
    };

    // --write-job writes the effective job (the sample with the flags) and solves nothing.
    let out = engrave(&["run", "--write-job", "j.toml", "--raster", "64x48", "-q"], dir.path());
    assert!(out.status.success(), "{}", stderr(&out));
    let text = std::fs::read_to_string(dir.path().join("j.toml")).unwrap();
    assert!(text.contains("\nraster = \"64x48\"\n") && text.contains("\noverscan = 16\n"), "{text}");
    assert!(!dir.path().join("out").exists(), "--write-job solves nothing");
    let written = JobDocument::load(&dir.path().join("j.toml")).unwrap().job().unwrap();
    let mut sample = JobFile::default();
    for path in [&mut sample.robot.urdf, &mut sample.part.mesh, &mut sample.image.file] {
        *path = std::path::absolute(&*path).unwrap();
    }
    sample.image.raster = Some("64x48".parse().unwrap());
    sample.output.dir = dir.path().join("out");
    assert_eq!(written, sample, "the built-in sample, with --raster");

    // A tiny job in its own directory runs from anywhere: its relative paths are its directory's.
    std::fs::create_dir_all(dir.path().join("jobs")).unwrap();
    std::fs::create_dir_all(dir.path().join("elsewhere")).unwrap();
    let args =
        ["run", "--write-job", "jobs/tiny.toml", "--raster", "16x12", "--overscan", "4", "--out", "jobs/results"];
    assert!(engrave(&args, dir.path()).status.success());
    let args = ["run", "../jobs/tiny.toml", "--set", "solver.iterations=4", "--device", "cpu", "-q"];
    let out = engrave(&args, &dir.path().join("elsewhere"));
    assert!(out.status.success(), "{}", stderr(&out));
    let tiny = report("jobs/results/report.json");
    assert_eq!((tiny["iterations"].as_u64(), tiny["device"].as_str()), (Some(4), Some("cpu")));
    assert_eq!(tiny["frames"], 12 * (16 + 2 * 4));
    for name in ["program.csv", "program.npy", "excitation.png", "joints.npy", "plan.json"] {
        assert!(dir.path().join("jobs/results").join(name).exists(), "{name}");
    }

    // Flags given on the command line win over the file (its 32 iterations); the file's other keys
    // stay. A quarter of the acceleration limits (the tiny job is acceleration-bound) slows the same
    // solve's program down.
    let args = ["run", "jobs/tiny.toml", "--iters", "4", "--device", "cpu", "--out", "flagged", "-q"];
    let out = engrave(&[&args[..], &["--set", "limits.acceleration_scale=0.25"]].concat(), dir.path());
    assert!(out.status.success(), "{}", stderr(&out));
    let flagged = report("flagged/report.json");
    assert_eq!((flagged["iterations"].as_u64(), &flagged["frames"]), (Some(4), &tiny["frames"]));
    assert_eq!(flagged["limits"]["acceleration_scale"], 0.25);
    let duration = |r: &serde_json::Value| r["retime"]["duration_s"].as_f64().unwrap();
    assert!(duration(&flagged) > 1.5 * duration(&tiny), "{} s vs {} s", duration(&flagged), duration(&tiny));
    let use_of = |r: &serde_json::Value| {
        r["retime"]["utilisation"]
            .as_array()
            .unwrap()
            .iter()
            .map(|u| u["acceleration"].as_f64().unwrap())
            .fold(0.0, f64::max)
    };
    assert!(use_of(&flagged) <= 1.0 + 1e-6, "within the derated limits: {}", use_of(&flagged));

    // Every run leaves its effective job beside its outputs, and that job makes them again.
    let kept = JobDocument::load(&dir.path().join("flagged/job.toml")).unwrap().job().unwrap();
    assert_eq!((kept.solver.iterations, kept.limits.acceleration_scale), (4, 0.25));
    assert_eq!(kept.output.dir, dir.path().join("flagged"));
    let out = engrave(&["run", "flagged/job.toml", "--out", "again", "-q"], dir.path());
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(duration(&report("again/report.json")), duration(&flagged));

    // Bad keys and values name the key, the value and what is allowed, and write nothing.
    std::fs::write(dir.path().join("bad.toml"), "[image]\nrastr = \"8x6\"\n").unwrap();
    let cases: [(&[&str], i32, &str); 3] = [
        (&["run", "bad.toml"], 3, "bad.toml: unknown key image.rastr (allowed: file, raster, power, invert, size,"),
        (
            &["run", "jobs/tiny.toml", "--set", "solver.iterations=0"],
            2,
            "solver.iterations = 0: must be from 1 to 10000",
        ),
        (&["run", "jobs/tiny.toml", "--set", "part.pose.z=abc"], 2, "part.pose.z = \"abc\": expected a number"),
    ];
    for (args, code, needle) in cases {
        refused(args, dir.path(), code, needle);
        assert!(!dir.path().join("never").exists(), "{args:?} wrote output");
    }
}
