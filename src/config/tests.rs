use std::path::Path;

use super::*;

fn load_text(dir: &Path, text: &str) -> Result<JobFile, JobFileError> {
    let path = dir.join("job.toml");
    std::fs::write(&path, text).unwrap();
    JobDocument::load(&path)?.job()
}

fn error_text(dir: &Path, text: &str) -> String {
    load_text(dir, text).expect_err("the job is invalid").to_string()
}

/// The sample with absolute paths (what a job file read back gives).
fn absolute_sample() -> JobFile {
    let mut job = JobFile::default();
    for path in [&mut job.robot.urdf, &mut job.part.mesh, &mut job.image.file, &mut job.output.dir] {
        *path = std::path::absolute(&*path).unwrap();
    }
    job
}

/// A job with every key away from the sample's value.
fn everything_set(dir: &Path) -> JobFile {
    JobFile {
        robot: RobotKeys {
            urdf: dir.join("arm.urdf"),
            base: Some("fr3_link0".into()),
            base_pose: Pose { x: 0.0, y: 0.2, z: 0.8, roll: 3.1, pitch: 0.0, yaw: -0.5 },
        },
        tool: ToolKeys {
            link: "flange".into(),
            offset: Pose { x: 0.01, y: 0.0, z: 0.12, roll: 0.0, pitch: 0.3, yaw: 0.0 },
            axis: [0.0, 1.0, 1.0],
            standoff: 0.05,
        },
        part: PartKeys {
            mesh: dir.join("parts/panel.stl"),
            units: crate::part::Units::Mm,
            up: crate::part::UpAxis::MinusY,
            origin: crate::part::PartOrigin::BottomCenter,
            pose: Pose { x: 0.45, y: -0.1, z: 0.27, roll: 0.1, pitch: -0.05, yaw: 1.2 },
            surface: crate::part::SurfaceModel::Mesh,
            fit_tolerance_mm: 0.2,
        },
        image: ImageKeys {
            file: "/elsewhere/photo.png".into(),
            raster: Some(Raster { width: 64, height: 48 }),
            power: [0.1, 0.9],
            invert: true,
            size: Some(ImageSize { width_mm: Some(150.0), height_mm: None }),
            center: Some([12.5, -3.0]),
            rotation: 30.0,
            off_part: crate::toolpath::OffPartPolicy::White,
        },
        path: PathKeys { overscan: 4, rate: 250.0 },
        process: ProcessKeys { feed_mm_s: Some(42.5), dynamic_power: true },
        weights: Weights { axis: 12.0, jerk: 1e-6, dof_scale: vec![1.0, 0.5, 2.0], ..Weights::default() },
        limits: LimitSettings {
            velocity: vec![2.0],
            acceleration: vec![10.0, 12.0],
            jerk: vec![5000.0],
            velocity_scale: 0.8,
            acceleration_scale: 0.5,
            jerk_scale: 0.25,
        },
        tolerance: ToleranceKeys { position_mm: 0.5, axis_deg: 2.0, strict: true },
        solver: SolverKeys {
            backend: Some(Backend::Pcg),
            device: DeviceChoice::Cpu,
            iterations: 7,
            tolerance: 1e-5,
            backtrack: false,
            damping: 1e-3,
            segment_length: 8,
            deep_segment_length: 3,
            cg_steps: 30,
            cg_tolerance: 1e-4,
            partitions: Some(6),
            precision: Precision::F32,
            threads: Some(3),
        },
        output: OutputKeys {
            dir: dir.join("results"),
            compare: true,
            csv_1khz: true,
            csv_tables: true,
            rerun: Some(dir.join("job.rrd")),
        },
        collision: super::CollisionKeys {
            mode: super::CollisionMode::On,
            padding: 0.005,
            margin_self: 0.015,
            margin_world: 0.04,
            tool_margin: 0.004,
            floor_z: Some(-0.01),
            ignore: vec![["fr3_link2".into(), "fr3_link5".into()]],
            capsule: vec![super::CapsuleKeys { link: "tool".into(), a: [0.0; 3], b: [0.0, 0.0, -0.05], radius: 0.03 }],
            srdf: Some(dir.join("arm.srdf")),
            grid_mm: 6.0,
            field_cache: false,
        },
        fixture: vec![
            super::FixtureKeys {
                name: "wall".into(),
                kind: super::FixtureKind::Plane,
                size: None,
                pose: Pose::IDENTITY,
                normal: Some([-1.0, 0.0, 0.0]),
                offset: Some(-0.9),
                file: None,
                units: crate::part::Units::M,
            },
            super::FixtureKeys {
                name: "vise".into(),
                kind: super::FixtureKind::Mesh,
                size: None,
                pose: Pose { x: 0.5, y: 0.3, z: 0.2, roll: 0.0, pitch: 0.0, yaw: 0.3 },
                normal: None,
                offset: None,
                file: Some(dir.join("vise.stl")),
                units: crate::part::Units::Mm,
            },
        ],
    }
}

#[test]
fn the_sample_job_round_trips_through_toml() {
    let dir = tempfile::tempdir().unwrap();
    let sample = absolute_sample();
    let written = dir.path().join("job.toml");
    std::fs::write(&written, sample.to_toml(dir.path())).unwrap();
    let text = std::fs::read_to_string(&written).unwrap();
    assert!(text.contains("[solver]") && text.contains("# raster = "), "{text}");
    assert_eq!(JobDocument::load(&written).unwrap().job().unwrap(), sample);
}

#[test]
fn every_key_round_trips_and_paths_inside_the_job_directory_are_written_relative() {
    let dir = tempfile::tempdir().unwrap();
    let job = everything_set(dir.path());
    let text = job.to_toml(dir.path());
    assert!(text.contains("mesh = \"parts/panel.stl\""), "{text}");
    assert!(text.contains("file = \"/elsewhere/photo.png\""), "{text}");
    assert!(text.contains("raster = \"64x48\""), "{text}");
    assert_eq!(load_text(dir.path(), &text).unwrap(), job);
}

#[test]
fn every_key_is_documented_in_the_written_file() {
    let dir = tempfile::tempdir().unwrap();
    let table = toml::Table::try_from(everything_set(dir.path())).unwrap();
    let documented: Vec<(String, Vec<&str>)> =
        text::documented_keys().map(|(t, keys)| (t.to_string(), keys.collect())).collect();
    let serialized: Vec<(String, Vec<&str>)> = table
        .iter()
        .filter(|(t, _)| !text::ARRAYS.contains(&t.as_str()))
        .map(|(t, v)| (t.clone(), v.as_table().unwrap().keys().map(String::as_str).collect()))
        .collect();
    assert_eq!(documented, serialized);
    assert!(table.keys().any(|t| t == "fixture"), "every array of tables is written too");
}

#[test]
fn the_sample_job_is_the_sample() {
    let job = JobFile::default();
    assert_eq!((&job.robot.urdf, &job.robot.base, job.robot.base_pose), (&sample_robot(), &None, Pose::IDENTITY));
    let tool = &job.tool;
    assert_eq!(
        (tool.link.as_str(), tool.offset, tool.axis, tool.standoff),
        (SAMPLE_TIP, Pose::IDENTITY, [0.0, 0.0, 1.0], 0.0)
    );
    let tolerance = &job.tolerance;
    assert_eq!((tolerance.position_mm, tolerance.axis_deg, tolerance.strict), (0.1, 1.0, false));
    assert_eq!((&job.part.mesh, &job.image.file, job.part.pose), (&sample_part(), &sample_image(), SAMPLE_POSE));
    assert_eq!((job.image.raster, job.image.power, job.image.invert), (None, [0.0, 1.0], false));
    assert_eq!((job.path.overscan, job.path.rate), (SAMPLE_OVERSCAN, SAMPLE_RATE_HZ));
    let s = &job.solver;
    assert_eq!((s.iterations, s.tolerance, s.segment_length, s.device), (32, 1e-4, 16, DeviceChoice::Auto));
    assert_eq!((&job.weights, &job.limits), (&Weights::default(), &LimitSettings::default()));
    assert_eq!((job.process.feed_mm_s, job.process.dynamic_power, job.output.compare), (None, false, false));
    assert_eq!((job.output.dir.as_path(), &job.output.rerun), (Path::new("out"), &None));
    assert_eq!(JobDocument::sample().job().unwrap(), JobFile::default());
}

#[test]
fn keys_left_out_keep_the_sample_values() {
    let dir = tempfile::tempdir().unwrap();
    let job = load_text(dir.path(), "[part.pose]\nz = 0.3\n[solver]\niterations = 5\n").unwrap();
    assert_eq!(job.part.pose, Pose { z: 0.3, ..SAMPLE_POSE });
    assert_eq!(job.solver.iterations, 5);
    assert_eq!(job.weights, Weights::default());
}

#[test]
fn relative_paths_resolve_against_the_job_file_directory() {
    let dir = tempfile::tempdir().unwrap();
    let jobs = dir.path().join("jobs");
    std::fs::create_dir(&jobs).unwrap();
    let path = jobs.join("panel.toml");
    std::fs::write(&path, "[image]\nfile = \"photo.png\"\n[output]\ndir = \"out\"\nrerun = \"/abs/x.rrd\"\n").unwrap();
    let mut doc = JobDocument::load(&path).unwrap();
    doc.assign("part.mesh=meshes/p.stl", Origin::Set).unwrap();
    let job = doc.job().unwrap();
    assert_eq!(job.image.file, jobs.join("photo.png"));
    assert_eq!(job.output.dir, jobs.join("out"));
    assert_eq!(job.output.rerun.as_deref(), Some(Path::new("/abs/x.rrd")), "absolute paths stay");
    assert_eq!(job.part.mesh, Path::new("meshes/p.stl"), "--set paths are relative to the working directory");
    assert_eq!(job.robot.urdf, RobotKeys::default().urdf, "the sample's paths stay as they are");
}

#[test]
fn set_overrides_the_file_and_reads_toml_values() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("job.toml");
    std::fs::write(&path, "[part.pose]\nz = 0.3\n[solver]\nbackend = \"pcg\"\n").unwrap();
    let mut doc = JobDocument::load(&path).unwrap();
    for set in ["part.pose.z=0.27", "solver.backend=spike", "image.raster=64x48", "image.power=[0.2, 0.8]"] {
        doc.assign(set, Origin::Set).unwrap();
    }
    doc.assign("weights.axis = 3", Origin::Flag("--weight".into())).unwrap();
    let job = doc.job().unwrap();
    assert_eq!(job.part.pose.z, 0.27);
    assert_eq!(job.part.pose.x, SAMPLE_POSE.x);
    assert_eq!(job.solver.backend, Some(Backend::Spike));
    assert_eq!(job.image.raster, Some(Raster { width: 64, height: 48 }));
    assert_eq!(job.image.power, [0.2, 0.8]);
    assert_eq!(job.weights.axis, 3.0);
}

#[test]
fn set_reaches_into_arrays_of_tables_and_arrays() {
    let mut doc = JobDocument::sample();
    doc.assign("fixture[0].pose.y=0.4", Origin::Set).unwrap();
    doc.assign("weights.dof_scale=[1, 1, 1, 1, 1, 1, 1]", Origin::Set).unwrap();
    doc.assign("weights.dof_scale[2]=0.5", Origin::Set).unwrap();
    let job = doc.job().unwrap();
    assert_eq!((job.fixture[0].pose.y, job.fixture[0].pose.z), (0.4, sample_fixtures()[0].pose.z));
    assert_eq!(job.weights.dof_scale[2], 0.5);
    let beyond = doc.assign("fixture[1].pose.y=0.4", Origin::Set).unwrap_err().to_string();
    assert!(beyond.contains("fixture[1]") && beyond.contains("below 1"), "{beyond}");
    let missing = doc.assign("limits.jerk[0]=1", Origin::Set).unwrap_err().to_string();
    assert!(missing.contains("limits.jerk") && missing.contains("below 0"), "{missing}");
    // A failed assignment leaves the document as it was.
    assert_eq!(doc.job().unwrap(), job);
}

#[test]
fn errors_name_the_key_the_value_and_what_is_allowed() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("job.toml").display().to_string();
    let cases = [
        ("[solver]\niterations = 0", "solver.iterations = 0: must be from 1 to 10000"),
        ("[solver]\niterations = 1000000000", "solver.iterations = 1000000000: must be from 1 to 10000"),
        ("[solver]\niterations = -2", "solver.iterations = -2: expected a whole number >= 0"),
        ("[part.pose]\nz = \"abc\"", "part.pose.z = \"abc\": expected a number"),
        ("[part.pose]\nyaw = nan", "part.pose.yaw = nan: must be a finite number (rad)"),
        (
            "[image]\nrastr = \"8x6\"",
            "unknown key image.rastr (allowed: file, raster, power, invert, size, center, rotation, off_part)",
        ),
        ("[image]\nraster = \"12by9\"", "image.raster = \"12by9\": expected WIDTHxHEIGHT with both at least 1"),
        ("[image]\npower = [0.5, 0.2]", "image.power = [0.5, 0.2]: must be [MIN, MAX] with 0 <= MIN <= MAX <= 1"),
        ("[image]\npower = [0.5]", "image.power = [0.5]: expected an array of length 2"),
        ("[part.pose]\nq = 1", "unknown key part.pose.q (allowed: x, y, z, roll, pitch, yaw)"),
        (
            "[imag]\nfile = \"x.png\"",
            "unknown key imag (allowed: robot, tool, part, image, path, process, weights, limits, tolerance",
        ),
        ("[path]\noverscan = -1", "path.overscan = -1: expected a whole number from 0 to 4294967295"),
        ("[path]\nrate = 0", "path.rate = 0: must be a positive number of Hz"),
        ("[process]\nfeed_mm_s = -3", "process.feed_mm_s = -3: must be a positive number of mm/s"),
        ("[weights]\naxis = -1", "weights.axis = -1: must be a positive finite number"),
        ("[weights]\ndof_scale = [1, \"x\"]", "weights.dof_scale[1] = \"x\": expected a number"),
        ("[weights]\nstiffness = 1", "unknown key weights.stiffness (allowed: position, axis,"),
        ("[limits]\njerk_scale = 1.5", "limits.jerk_scale = 1.5: must be a fraction of the URDF limit, 0 < value <= 1"),
        ("[limits]\nacceleration = [10, -1]", "limits.acceleration[1] = -1: must be a positive number of rad/s^2"),
        ("[limits]\njerk = [\"fast\"]", "limits.jerk[0] = \"fast\": expected a number"),
        (
            "[solver]\nbackend = \"cuda\"",
            "solver.backend = \"cuda\": expected one of direct, spike, pcg, perframe, dense",
        ),
        ("[solver]\ndevice = 1", "solver.device = 1: expected one of cpu, gpu, auto"),
        ("[solver]\nsegment_length = 1", "solver.segment_length = 1: must be at least 2"),
        ("[solver]\ndeep_segment_length = 0", "solver.deep_segment_length = 0: must be at least 2"),
        ("[solver]\npartitions = 0", "solver.partitions = 0: must be at least 1"),
        ("[solver]\nthreads = 0", "solver.threads = 0: must be at least 1"),
        ("[solver]\nprecision = \"f16\"", "solver.precision = \"f16\": expected one of f64, f32"),
        (
            "[solver]\ntolerance = 2.0",
            "solver.tolerance = 2.0: must be a fraction of the cost, 0 <= value < 1 (0: every iteration)",
        ),
        ("[solver]\ncg_steps = 0", "solver.cg_steps = 0: must be at least 1"),
        ("[solver]\ncg_tolerance = 0.0", "solver.cg_tolerance = 0.0: must be a fraction of |rhs|, 0 < value < 1"),
        ("[output]\ncompare = \"yes\"", "output.compare = \"yes\": expected a boolean"),
        ("image = 3", "image = 3: expected a table"),
        ("[robot]\nurdf = 3", "robot.urdf = 3: expected a path (a string)"),
        ("[part]\nunits = \"cm\"", "part.units = \"cm\": expected one of m, mm, in"),
        ("[part]\nsurface = \"nurbs\"", "part.surface = \"nurbs\": expected one of smooth, mesh"),
        ("[part]\nfit_tolerance_mm = 0", "part.fit_tolerance_mm = 0: must be a positive number of mm"),
        ("[part]\nup = \"z\"", "part.up = \"z\": expected one of +x, -x, +y, -y, +z, -z"),
        ("[part]\norigin = \"middle\"", "part.origin = \"middle\": expected one of mesh, center, bottom-center"),
        ("[image]\nsize = [150]", "image.size = [150]: expected [WIDTH, HEIGHT] in mm, one of them may be \"auto\""),
        ("[image]\nsize = [\"auto\", \"auto\"]", "image.size = [\"auto\", \"auto\"]: expected [WIDTH, HEIGHT]"),
        ("[image]\nsize = [150, -2]", "image.size = [150, -2]: height must be a positive number of mm"),
        ("[image]\ncenter = [1, nan]", "image.center = [1, nan]: must be [x, y] in mm in the part frame, finite"),
        ("[image]\nrotation = inf", "image.rotation = inf: must be a finite number of degrees"),
        ("[robot]\ntip = \"tool\"", "unknown key robot.tip (allowed: urdf, base, base_pose)"),
        ("[robot.base_pose]\nroll = inf", "robot.base_pose.roll = inf: must be a finite number (rad)"),
        ("[tool.offset]\nz = nan", "tool.offset.z = nan: must be a finite number (m)"),
        ("[tool]\naxis = [0, 0, 0]", "tool.axis = [0, 0, 0]: must be a nonzero direction [x, y, z] in the TCP frame"),
        ("[tool]\naxis = [0, 1]", "tool.axis = [0, 1]: expected an array of length 3"),
        ("[tool]\nstandoff = -0.01", "tool.standoff = -0.01: must be a number of metres >= 0"),
        ("[tolerance]\nposition_mm = 0", "tolerance.position_mm = 0: must be a positive number of mm"),
        ("[tolerance]\naxis_deg = -1", "tolerance.axis_deg = -1: must be a positive number of degrees"),
        ("[tolerance]\nstrict = 1", "tolerance.strict = 1: expected a boolean"),
    ];
    for (text, message) in cases {
        let error = error_text(dir.path(), text);
        assert_eq!(error.strip_prefix(&format!("{file}: ")).map(|e| e.starts_with(message)), Some(true), "{error}");
    }
    assert!(error_text(dir.path(), "[solver\n").contains("not valid TOML"));
}

#[test]
fn errors_from_the_command_line_name_the_flag_or_set() {
    let mut doc = JobDocument::sample();
    doc.assign("solver.iterations=0", Origin::Set).unwrap();
    assert_eq!(doc.job().unwrap_err().to_string(), "--set: solver.iterations = 0: must be from 1 to 10000");
    let mut doc = JobDocument::sample();
    doc.set("process.feed_mm_s", (-3.0).into(), Origin::Flag("--feed".into())).unwrap();
    let error = doc.job().unwrap_err();
    assert!(error.to_string().starts_with("--feed: process.feed_mm_s = -3.0"), "{error}");
    assert!(error.origin().is_some_and(Origin::is_command_line));
    let mut doc = JobDocument::sample();
    doc.assign("image.rastr=8x6", Origin::Set).unwrap();
    assert!(doc.job().unwrap_err().to_string().starts_with("--set: unknown key image.rastr (allowed: file,"));
    let error = JobDocument::sample().assign("solver.iterations", Origin::Set).unwrap_err();
    assert!(error.to_string().contains("is not KEY=VALUE"), "{error}");
    let error = JobDocument::sample().assign("image.file.x=1", Origin::Set).unwrap_err();
    assert!(error.to_string().starts_with("--set: image.file = "), "{error}");
}
