//! Robots as users bring them (parts/robots: a UR5e, a KUKA LBR iiwa 14
//! and a Franka Panda with its hand, written from the makers' published
//! data, without acceleration or jerk limits), end to end through the
//! binary; the tool centre point, standoff and mounting as the job gives
//! them; the verdict on every program.

use std::f64::consts::FRAC_PI_2;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use engrave::part::Pose;
use engrave::robot::{Chain, Kinematics, Tool, load_chain};
use nalgebra::{SVector, Unit, Vector3};

fn engrave(args: &[&str], dir: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_engrave")).args(args).current_dir(dir).output().expect("engrave runs")
}

fn robot(file: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("parts/robots").join(file)
}

fn text(out: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr))
}

fn read_npy(path: &Path) -> (Vec<u64>, Vec<f64>) {
    let bytes = std::fs::read(path).unwrap();
    let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
    let shape = npy.shape().to_vec();
    (shape, npy.into_vec::<f64>().unwrap())
}

fn report(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap()
}

fn pose_text(p: &Pose) -> String {
    format!("{},{},{},{},{},{}", p.x, p.y, p.z, p.roll, p.pitch, p.yaw)
}

/// A 6- or 7-joint arm's job, as a user writes it: the URDF gives position and
/// velocity limits only, the job the rest, the tool and the pose.
struct ArmJob {
    urdf: &'static str,
    link: &'static str,
    /// [tool] offset, x y z roll pitch yaw.
    offset: [f64; 6],
    pose: Pose,
    acceleration: f64,
    jerk: f64,
}

impl ArmJob {
    fn toml(&self) -> String {
        let [x, y, z, roll, pitch, yaw] = self.offset;
        let p = self.pose;
        format!(
            "[robot]\nurdf = {:?}\n\n[tool]\nlink = {:?}\noffset = {{ x = {x}, y = {y}, z = {z}, roll = {roll}, pitch = {pitch}, yaw = {yaw} }}\n\n\
             [part]\npose = {{ x = {}, y = {}, z = {}, roll = {}, pitch = {}, yaw = {} }}\n\n\
             [image]\nraster = \"96x76\"\n\n[limits]\nacceleration = [{}]\njerk = [{}]\n\n[solver]\ndevice = \"cpu\"\n",
            robot(self.urdf).display().to_string(),
            self.link,
            p.x,
            p.y,
            p.z,
            p.roll,
            p.pitch,
            p.yaw,
            self.acceleration,
            self.jerk
        )
    }
}

/// Peak |k-th finite difference| / h^k of every joint of a program (t, joints..., power).
fn peak_rates(program: &[f64], columns: usize, joints: usize) -> Vec<[f64; 3]> {
    let t: Vec<f64> = program.chunks_exact(columns).map(|r| r[0]).collect();
    let h = t[1] - t[0];
    (0..joints)
        .map(|j| {
            let q: Vec<f64> = program.chunks_exact(columns).map(|r| r[1 + j]).collect();
            let d1: Vec<f64> = q.windows(2).map(|w| (w[1] - w[0]) / h).collect();
            let d2: Vec<f64> = d1.windows(2).map(|w| (w[1] - w[0]) / h).collect();
            let d3: Vec<f64> = d2.windows(2).map(|w| (w[1] - w[0]) / h).collect();
            let peak = |d: &[f64]| d.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            [peak(&d1), peak(&d2), peak(&d3)]
        })
        .collect()
}

#[test]
fn standard_arms_run_end_to_end_with_limits_and_a_tool_from_the_job() {
    // The UR5e with a 50 mm head on its flange, the panel 0.6 m in front at table height; the Panda's hand
    // TCP given in the job on the bare flange (the hand turned -45 deg, the TCP 0.1034 m out) at the sample pose.
    let arms = [
        ArmJob {
            urdf: "ur5e.urdf",
            link: "flange",
            offset: [0.0, 0.0, 0.05, 0.0, 0.0, 0.0],
            pose: Pose { x: 0.6, y: 0.0, z: 0.1, roll: 0.0, pitch: 0.0, yaw: FRAC_PI_2 },
            acceleration: 8.0,
            jerk: 2000.0,
        },
        ArmJob {
            urdf: "panda_hand.urdf",
            link: "panda_link8",
            offset: [0.0, 0.0, 0.1034, 0.0, 0.0, -std::f64::consts::FRAC_PI_4],
            pose: engrave::config::SAMPLE_POSE,
            acceleration: 10.0,
            jerk: 5000.0,
        },
    ];
    for arm in arms {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("job.toml"), arm.toml()).unwrap();
        let out = engrave(&["run", "job.toml", "--out", "out"], dir.path());
        assert!(out.status.success(), "{}: {}", arm.urdf, text(&out));
        assert!(text(&out).contains("tracking: ok"), "{}: {}", arm.urdf, text(&out));
        let out_dir = dir.path().join("out");
        let verdict = &report(&out_dir)["verdict"];
        assert_eq!(verdict["ok"], true, "{}: {verdict}", arm.urdf);
        assert!(verdict["tracking"]["worst"]["position_mm"].as_f64().unwrap() < 0.1);

        // The retimed program keeps every limit, by finite differences of what is written.
        let chain = load_chain(&robot(arm.urdf), None, arm.link).unwrap();
        let (shape, program) = read_npy(&out_dir.join("program.npy"));
        let joints = chain.dofs();
        assert_eq!(shape[1] as usize, joints + 2);
        for (j, [v, a, jerk]) in peak_rates(&program, joints + 2, joints).into_iter().enumerate() {
            let limit = chain.joints[j].limits.velocity;
            assert!(v <= limit * (1.0 + 1e-6), "{} joint {j}: velocity {v} > {limit}", arm.urdf);
            assert!(a <= arm.acceleration * (1.0 + 1e-6), "{} joint {j}: acceleration {a}", arm.urdf);
            assert!(jerk <= arm.jerk * (1.0 + 1e-6), "{} joint {j}: jerk {jerk}", arm.urdf);
        }
    }
}

#[test]
fn the_iiwa_runs_end_to_end_and_its_verdict_says_how_it_tracks() {
    // The panel tilted 45 deg towards the arm; the iiwa's A4 (+-120 deg) keeps it from the near rows of the
    // table poses that the FR3 reaches.
    let arm = ArmJob {
        urdf: "iiwa14.urdf",
        link: "iiwa_link_ee",
        offset: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        pose: Pose { x: 0.55, y: 0.0, z: 0.4, roll: 0.0, pitch: -0.785, yaw: FRAC_PI_2 },
        acceleration: 10.0,
        jerk: 5000.0,
    };
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("job.toml"), arm.toml()).unwrap();
    let out = engrave(&["run", "job.toml", "--out", "out"], dir.path());
    assert!(out.status.success(), "{}", text(&out));
    let out_dir = dir.path().join("out");
    let report = report(&out_dir);
    let tracking = &report["verdict"]["tracking"];
    let (outside, pixels) = (tracking["outside"].as_u64().unwrap(), tracking["pixels"].as_u64().unwrap());
    assert_eq!(pixels, 96 * 76);
    // The verdict's worst pixel is the metrics' worst in the image, in mm or in degrees.
    let worst = &tracking["worst"];
    let image = &report["metrics"]["image"];
    let (pos_max, axis_max) =
        (image["pos_err_mm"]["max"].as_f64().unwrap(), image["axis_err_deg"]["max"].as_f64().unwrap());
    assert!(worst["position_mm"].as_f64().unwrap() <= pos_max && worst["axis_deg"].as_f64().unwrap() <= axis_max);
    assert_eq!(outside == 0, pos_max <= 0.1 && axis_max <= 1.0, "{tracking}");
    let (shape, program) = read_npy(&out_dir.join("program.npy"));
    assert_eq!(shape[1], 9);
    for [_, a, jerk] in peak_rates(&program, 9, 7) {
        assert!(a <= 10.0 * (1.0 + 1e-6) && jerk <= 5000.0 * (1.0 + 1e-6), "{a} {jerk}");
    }
}

/// Joints of the sample job (the FR3 unless the flags say otherwise) at 48x38 on one thread, with these
/// flags, without clearance: these tests compare kinematics, and the sample's clamp stays in the world
/// while they move the arm.
fn fr3_joints(dir: &Path, name: &str, flags: &[&str]) -> Vec<f64> {
    let base = [
        "solve",
        "--raster",
        "48x38",
        "--device",
        "cpu",
        "--threads",
        "1",
        "--out",
        name,
        "-q",
        "--set",
        "collision.mode=\"off\"",
    ];
    let out = engrave(&[&base[..], flags].concat(), dir);
    assert!(out.status.success(), "{flags:?}: {}", text(&out));
    read_npy(&dir.join(name).join("joints.npy")).1
}

fn max_difference(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

#[test]
fn a_tcp_offset_on_the_flange_solves_like_the_tool_as_a_urdf_link() {
    let dir = tempfile::tempdir().unwrap();
    // The FR3's `tool` link is 0.1 m beyond the flange link fr3_link8.
    let link = fr3_joints(dir.path(), "link", &["--tip", "tool"]);
    let offset = fr3_joints(dir.path(), "offset", &["--tip", "fr3_link8", "--tool-offset", "0,0,0.1,0,0,0"]);
    assert!(max_difference(&link, &offset) < 1e-9, "{}", max_difference(&link, &offset));
    // The same tool with its TCP frame turned so that its x axis is the tool axis.
    let turned = fr3_joints(
        dir.path(),
        "turned",
        &["--tip", "fr3_link8", "--tool-offset", &format!("0,0,0.1,0,{},0", -FRAC_PI_2), "--set", "tool.axis=[1,0,0]"],
    );
    assert!(max_difference(&link, &turned) < 1e-9, "{}", max_difference(&link, &turned));
    // A different tool is a different program.
    let longer = fr3_joints(dir.path(), "longer", &["--tip", "fr3_link8", "--tool-offset", "0,0,0.12,0,0,0"]);
    assert!(max_difference(&link, &longer) > 1e-3);
}

#[test]
fn a_standoff_holds_the_tcp_above_each_surface_point_along_the_normal() {
    let dir = tempfile::tempdir().unwrap();
    let standoff = 0.015;
    // Without smoothness, speed and (almost) rest terms the solve is exact IK: the geometry can be checked to 0.001 mm.
    let flags = [
        "--standoff",
        "0.015",
        "--weight",
        "velocity=0",
        "--weight",
        "acceleration=0",
        "--weight",
        "jerk=0",
        "--weight",
        "velocity_limit=0",
        "--weight",
        "rest=1e-4",
        "--overscan",
        "0",
    ];
    let q = fr3_joints(dir.path(), "standoff", &flags);
    let (shape, targets) = read_npy(&dir.path().join("standoff/targets.npy"));
    let columns = shape[1] as usize;
    // FK of the TCP itself: the same chain and tool with no standoff.
    let chain = load_chain(&engrave::config::sample_robot(), None, "tool").unwrap();
    let kin = Kinematics::<7>::new(&chain).unwrap();
    let (mut worst_mm, mut worst_deg) = (0.0f64, 0.0f64);
    for (f, row) in targets.chunks_exact(columns).enumerate() {
        let point = Vector3::new(row[0], row[1], row[2]);
        let inward = Vector3::new(row[3], row[4], row[5]);
        let (tcp, axis) = kin.tool_point_axis(&SVector::from_column_slice(&q[f * 7..(f + 1) * 7]));
        worst_mm = worst_mm.max(1e3 * (tcp.coords - (point - inward * standoff)).norm());
        worst_deg = worst_deg.max(axis.angle(&inward).to_degrees());
    }
    assert!(worst_mm < 0.001 && worst_deg < 0.01, "{worst_mm} mm, {worst_deg} deg");
}

#[test]
fn moving_the_robot_and_the_part_together_leaves_the_joints_unchanged() {
    let dir = tempfile::tempdir().unwrap();
    // Hung from a ceiling 1.2 m up, turned and shifted; the part moves with it.
    let mount = Pose { x: 0.3, y: -0.2, z: 1.2, roll: std::f64::consts::PI, pitch: 0.0, yaw: 0.4 };
    let carried = |pose: Pose| {
        let moved = mount.isometry() * pose.isometry();
        let (roll, pitch, yaw) = moved.rotation.euler_angles();
        let t = moved.translation.vector;
        Pose { x: t.x, y: t.y, z: t.z, roll, pitch, yaw }
    };
    // The tool's spin about its axis (and the FR3's elbow swivel) is held only by the weak rest term: the
    // targets' rounding (1e-16 m) reaches those joints amplified by (position / rest weight)^2 = 1e10, to
    // 3e-9 (FR3) and 2e-8 rad (UR5e) when measured; the tool paths in the base frame agree to 3 nm.
    let ur = robot("ur5e.urdf").display().to_string();
    let ur_pose = Pose { x: 0.6, y: 0.0, z: 0.1, roll: 0.0, pitch: 0.0, yaw: FRAC_PI_2 };
    let ur_arm = ["--robot", &ur, "--tip", "flange", "--tool-offset", "0,0,0.05,0,0,0"];
    for (name, arm, pose) in [("ur", &ur_arm[..], ur_pose), ("fr3", &[][..], engrave::config::SAMPLE_POSE)] {
        let fixed = fr3_joints(dir.path(), &format!("{name}-fixed"), &[arm, &["--pose", &pose_text(&pose)]].concat());
        let flags = ["--base-pose", &pose_text(&mount), "--pose", &pose_text(&carried(pose))];
        let mounted = fr3_joints(dir.path(), &format!("{name}-mounted"), &[arm, &flags].concat());
        assert!(max_difference(&fixed, &mounted) < 1e-7, "{name}: {}", max_difference(&fixed, &mounted));
        let (urdf, link, offset) = if name == "ur" {
            (robot("ur5e.urdf"), "flange", 0.05)
        } else {
            (engrave::config::sample_robot(), "tool", 0.0)
        };
        let mut chain = load_chain(&urdf, None, link).unwrap();
        chain.tool.offset = Pose { z: offset, ..Pose::IDENTITY }.isometry();
        let tool_path = |q: &[f64]| -> Vec<Vector3<f64>> {
            let n = chain.dofs();
            q.chunks_exact(n)
                .map(|qf| match n {
                    6 => {
                        Kinematics::<6>::new(&chain).unwrap().tool_point_axis(&SVector::from_column_slice(qf)).0.coords
                    }
                    _ => {
                        Kinematics::<7>::new(&chain).unwrap().tool_point_axis(&SVector::from_column_slice(qf)).0.coords
                    }
                })
                .collect()
        };
        let worst = tool_path(&fixed).iter().zip(tool_path(&mounted)).map(|(a, b)| (a - b).norm()).fold(0.0, f64::max);
        assert!(worst < 1e-8, "{name}: the tool paths differ by {worst} m");
    }
    // The targets are written in the world frame.
    let (_, a) = read_npy(&dir.path().join("fr3-fixed/targets.npy"));
    let (_, b) = read_npy(&dir.path().join("fr3-mounted/targets.npy"));
    assert!((a[0] - b[0]).abs() > 0.1 || (a[2] - b[2]).abs() > 0.1);
}

#[test]
fn a_robot_without_rate_limits_is_refused_before_planning_naming_every_joint() {
    let dir = tempfile::tempdir().unwrap();
    let urdf = robot("panda_hand.urdf").display().to_string();
    let out = engrave(&["run", "--robot", &urdf, "--tip", "panda_hand_tcp", "--out", "out"], dir.path());
    assert_eq!(out.status.code(), Some(3), "{}", text(&out));
    let message = text(&out);
    for joint in 1..=7 {
        assert!(message.contains(&format!("panda_joint{joint}")), "{message}");
    }
    assert!(message.contains("--set limits.acceleration=[") || message.contains("--set limits.jerk=["), "{message}");
    assert!(!dir.path().join("out/plan.json").exists() && !dir.path().join("out/report.json").exists());
}

#[test]
fn a_program_outside_tolerance_is_written_and_marked_and_strict_fails_it() {
    let dir = tempfile::tempdir().unwrap();
    let urdf = robot("ur5e.urdf").display().to_string();
    // The UR5e at the FR3's sample pose: the panel's far side is beyond what it tracks.
    let args = [
        "run",
        "--robot",
        &urdf,
        "--tip",
        "tool0",
        "--raster",
        "48x38",
        "--device",
        "cpu",
        "--acceleration-limits",
        "10",
        "--jerk-limits",
        "5000",
        "--out",
    ];
    let out = engrave(&[&args[..], &["marked"]].concat(), dir.path());
    assert!(out.status.success(), "{}", text(&out));
    let summary = text(&out);
    assert!(summary.contains("image pixels outside tolerance 0.1 mm / 1 deg (worst: row "), "{summary}");
    assert!(summary.contains("search-pose"), "{summary}");
    let verdict = &report(&dir.path().join("marked"))["verdict"];
    assert_eq!(verdict["ok"], false);
    assert!(verdict["tracking"]["outside"].as_u64().unwrap() > 0, "{verdict}");
    assert!(dir.path().join("marked/program.npy").exists());

    let out = engrave(&[&args[..], &["strict", "--strict", "-q"]].concat(), dir.path());
    assert_eq!(out.status.code(), Some(4), "{}", text(&out));
    assert!(text(&out).contains("outside tolerance"), "{}", text(&out));
    assert!(dir.path().join("strict/program.npy").exists() && dir.path().join("strict/report.json").exists());
    // A looser tolerance passes the same program.
    let loose = engrave(
        &[
            &args[..],
            &["loose", "--strict", "-q", "--set", "tolerance.position_mm=100", "--set", "tolerance.axis_deg=90"],
        ]
        .concat(),
        dir.path(),
    );
    assert!(loose.status.success(), "{}", text(&loose));
}

#[test]
fn continuous_joints_have_no_position_limit_and_locked_joints_are_named() {
    let ur = std::fs::read_to_string(robot("ur5e.urdf")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    // Wrist 3 as a continuous joint (no position limit), as many URDFs write it.
    let continuous =
        ur.replacen("name=\"wrist_3_joint\" type=\"revolute\"", "name=\"wrist_3_joint\" type=\"continuous\"", 1);
    std::fs::write(dir.path().join("continuous.urdf"), &continuous).unwrap();
    let chain = load_chain(&dir.path().join("continuous.urdf"), None, "tool0").unwrap();
    let wrist = chain.joints[5].limits;
    assert!(wrist.lower == f64::NEG_INFINITY && wrist.upper == f64::INFINITY);
    let out = engrave(
        &[
            "solve",
            "--robot",
            "continuous.urdf",
            "--tip",
            "tool0",
            "--raster",
            "24x19",
            "--device",
            "cpu",
            "--out",
            "c",
        ],
        dir.path(),
    );
    assert!(out.status.success(), "{}", text(&out));
    let closest = &report(&dir.path().join("c"))["verdict"]["joint_limits"]["closest"];
    assert_ne!(closest["joint"], "wrist_3_joint", "{closest}");

    // Two joints locked at one value each.
    let mut locked = ur.clone();
    for joint in ["elbow_joint", "wrist_2_joint"] {
        let at = locked.find(&format!("name=\"{joint}\"")).unwrap();
        let limit = at + locked[at..].find("<limit lower=").unwrap();
        let end = limit + locked[limit..].find("/>").unwrap() + 2;
        locked.replace_range(limit..end, "<limit lower=\"0.5\" upper=\"0.5\" velocity=\"1\" effort=\"1\"/>");
    }
    std::fs::write(dir.path().join("locked.urdf"), &locked).unwrap();
    let out = engrave(&["plan", "--robot", "locked.urdf", "--tip", "tool0", "--out", "l"], dir.path());
    assert_eq!(out.status.code(), Some(3), "{}", text(&out));
    assert!(
        text(&out).contains("locked joints (lower and upper limits equal): 'elbow_joint', 'wrist_2_joint'"),
        "{}",
        text(&out)
    );
}

#[test]
fn the_tool_folds_into_the_kinematics_tcp_then_standoff_along_the_axis() {
    let mut chain: Chain = load_chain(&engrave::config::sample_robot(), None, "fr3_link8").unwrap();
    let q = SVector::<f64, 7>::from_column_slice(&[0.1, -0.3, 0.2, -2.0, 0.1, 1.9, 0.4]);
    let flange = Kinematics::<7>::new(&chain).unwrap().tip_pose(&q);
    let offset = Pose { x: 0.01, y: -0.02, z: 0.1, roll: 0.3, pitch: -0.2, yaw: 0.5 }.isometry();
    let axis = Unit::new_normalize(Vector3::new(0.0, 1.0, 1.0));
    chain.tool = Tool { offset, axis, standoff: 0.05 };
    let (point, tool_axis) = Kinematics::<7>::new(&chain).unwrap().tool_point_axis(&q);
    let tcp = flange * offset;
    let expected_axis = tcp.rotation * axis.into_inner();
    let expected_point = tcp.translation.vector + expected_axis * 0.05;
    assert!((point.coords - expected_point).norm() < 1e-12 && (tool_axis - expected_axis).norm() < 1e-12);
}

#[test]
fn the_readme_cell_job_runs_and_passes_its_verdict() {
    let dir = tempfile::tempdir().unwrap();
    let job = Path::new(env!("CARGO_MANIFEST_DIR")).join("parts/jobs/ur5e-pedestal.toml").display().to_string();
    let out = engrave(&["run", &job, "--raster", "96x76", "--device", "cpu", "--out", "cell", "--strict"], dir.path());
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("tracking: ok") && text(&out).contains("joint limits: ok"), "{}", text(&out));
    let plan: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("cell/plan.json")).unwrap()).unwrap();
    assert_eq!((plan["tool"]["link"].as_str(), plan["tool"]["standoff"].as_f64()), (Some("flange"), Some(0.008)));
    assert_eq!(plan["base_pose"]["z"], 0.4);
}

#[test]
fn a_slower_feed_lets_the_solve_use_joint_speeds_the_nominal_pace_would_not() {
    // The iiwa's wrist turns fast near its singularity: at the 96x76 raster's nominal 500 mm/s that is beyond
    // its velocity limits, at 50 mm/s it is not, and the solve can track there.
    let dir = tempfile::tempdir().unwrap();
    let urdf = robot("iiwa14.urdf").display().to_string();
    let outside = |feed: &[&str], name: &str| -> u64 {
        let base = ["solve", "--robot", &urdf, "--tip", "iiwa_link_ee", "--raster", "96x76", "--overscan", "8"];
        let more = ["--pose=0.6,0,0,0,-0.785,0", "--device", "cpu", "--out", name, "-q"];
        let out = engrave(&[&base[..], &more, feed].concat(), dir.path());
        assert!(out.status.success(), "{}", text(&out));
        report(&dir.path().join(name))["verdict"]["tracking"]["outside"].as_u64().unwrap()
    };
    let (nominal, slow) = (outside(&[], "nominal"), outside(&["--set", "process.feed_mm_s=50"], "slow"));
    assert!(slow * 4 < nominal, "outside tolerance: {slow} at 50 mm/s, {nominal} at the nominal pace");
}
