//! The standing bad-input suite: the real binary in a temporary folder, one
//! case per mistake a user makes (robots, meshes, images, flags, job files,
//! repose scripts, search-pose grids, output folders), each asserting the
//! documented exit code and a fragment of the message, and that nothing was
//! written where it failed.

use std::path::Path;
use std::process::{Command, Output, Stdio};

fn engrave_in(dir: &Path, args: &[String], stdin: &[u8]) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_engrave"))
        .args(args)
        .current_dir(dir)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("engrave runs");
    std::io::Write::write_all(&mut child.stdin.take().unwrap(), stdin).unwrap();
    child.wait_with_output().unwrap()
}

fn sample(relative: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("parts").join(relative).display().to_string()
}

/// The FR3 URDF with `edit` applied to its text.
fn fr3(edit: impl Fn(String) -> String) -> String {
    edit(std::fs::read_to_string(sample("robots/fr3.urdf")).unwrap())
}

/// Removes every `name="..."` attribute.
fn without_attribute(text: String, name: &str) -> String {
    let key = format!(" {name}=\"");
    let mut out = String::new();
    let mut rest = text.as_str();
    while let Some(at) = rest.find(&key) {
        out.push_str(&rest[..at]);
        let after = &rest[at + key.len()..];
        rest = &after[after.find('"').map_or(after.len(), |i| i + 1)..];
    }
    out + rest
}

/// The input files the cases name, written once.
fn fixtures(dir: &Path) {
    let write = |name: &str, bytes: &[u8]| std::fs::write(dir.join(name), bytes).unwrap();
    write("broken.urdf", b"<robot name='r'><link name='a'>");
    write("empty.urdf", b"");
    write("nojerk.urdf", without_attribute(fr3(|t| t), "jerk").as_bytes());
    write("dup_joint.urdf", fr3(|t| t.replace("name=\"fr3_joint2\"", "name=\"fr3_joint1\"")).as_bytes());
    write(
        "dup_link.urdf",
        fr3(|t| t.replacen("<link name=\"fr3_link1\"", "<link name=\"fr3_link1\"/><link name=\"fr3_link1\"", 1))
            .as_bytes(),
    );
    let mimic = fr3(|t| {
        let at = t.find("name=\"fr3_joint2\"").unwrap();
        let end = at + t[at..].find("</joint>").unwrap();
        format!("{}<mimic joint=\"fr3_joint1\"/>{}", &t[..end], &t[end..])
    });
    write("mimic.urdf", mimic.as_bytes());
    let nolimit = fr3(|t| {
        let at = t.find("name=\"fr3_joint3\"").unwrap();
        let start = at + t[at..].find("<limit").unwrap();
        let end = start + t[start..].find("/>").unwrap() + 2;
        format!("{}{}", &t[..start], &t[end..])
    });
    write("nolimit.urdf", nolimit.as_bytes());
    let stl = std::fs::read(sample("workpieces/dome.stl")).unwrap();
    write("cut.stl", &stl[..stl.len() - 25]);
    let mut fewer = stl.clone();
    let count = u32::from_le_bytes([stl[80], stl[81], stl[82], stl[83]]);
    fewer[80..84].copy_from_slice(&(count - 10).to_le_bytes());
    write("fewer.stl", &fewer);
    write("empty.obj", b"");
    write("garbage.obj", b"v 1 2\nf 1 2 3 4 5\n\x00\x01");
    write("badface.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n");
    // 30 short revolute joints in a line: reaches the sample, but more joints than the solver takes.
    let mut long = String::from("<robot name='long'><link name='l0'/>");
    for i in 1..=30 {
        long += &format!(
            "<link name='l{i}'/><joint name='j{i}' type='revolute'><parent link='l{}'/><child link='l{i}'/><origin xyz='0 0 0.05'/><axis xyz='0 1 0'/><limit lower='-3' upper='3' velocity='2' effort='1'/></joint>",
            i - 1
        );
    }
    write("long.urdf", (long + "</robot>").as_bytes());
    write("nan.obj", b"v 0 0 nan\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
    write("broken.png", b"not a png");
    write("empty.png", b"");
    write("array.json", b"[1, 2]");
    write("weights_bad.json", b"{\"axis\": -3}");
    write("weights_unknown.json", b"{\"stiffness\": 1}");
    write("syntax.toml", b"[solver\n");
    write("unknown.toml", b"[imag]\nfile = \"x.png\"\n");
    write("badvalue.toml", b"[path]\nrate = -1\n");
    write("badtype.toml", b"[part.pose]\nz = \"high\"\n");
    write("poses_short.txt", b"0.5 0 0.25 0 0\n");
    write("poses_nan.txt", b"0.5 0 0.25 0 0 nan\n");
    write("poses_empty.txt", b"# nothing\n");
    write("a_file", b"");
}

/// Arguments, the exit code, a fragment of the message.
type Case = (Vec<String>, i32, &'static str);

fn args(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

/// `plan` of a tiny sample raster with `extra`.
fn plan(extra: &[&str]) -> Vec<String> {
    args(&[&["plan", "--raster", "8x6", "--overscan", "2", "-q"], extra].concat())
}

fn solve(extra: &[&str]) -> Vec<String> {
    args(&[&["solve", "--raster", "8x6", "--overscan", "2", "--device", "cpu", "-q"], extra].concat())
}

fn run(extra: &[&str]) -> Vec<String> {
    args(&[&["run", "--raster", "24x18", "--overscan", "2", "--device", "cpu", "-q"], extra].concat())
}

fn search(extra: &[&str]) -> Vec<String> {
    args(&[&["search-pose", "--raster", "8x6", "--overscan", "2", "--device", "cpu", "-q"], extra].concat())
}

fn cases() -> Vec<Case> {
    let long = format!("image.raster={}", "9".repeat(100_000));
    vec![
        // Robots.
        (plan(&["--robot", "missing.urdf"]), 3, "missing.urdf"),
        (plan(&["--robot", "broken.urdf"]), 3, "not a valid URDF"),
        (plan(&["--robot", "empty.urdf"]), 3, "not a valid URDF"),
        (plan(&["--robot", "dup_joint.urdf"]), 3, "two joints are named 'fr3_joint1'"),
        (plan(&["--robot", "dup_link.urdf"]), 3, "two links are named 'fr3_link1'"),
        (plan(&["--robot", "mimic.urdf"]), 3, "joint 'fr3_joint2' of the chain mimics joint 'fr3_joint1'"),
        (plan(&["--robot", "nolimit.urdf"]), 3, "joint 'fr3_joint3' has no <limit>"),
        (plan(&["--tip", "gripper"]), 3, "link 'gripper' does not exist"),
        (plan(&["--base", "nowhere"]), 3, "link 'nowhere' does not exist"),
        (run(&["--robot", "nojerk.urdf"]), 3, "has none for fr3_joint1 jerk (inf)"),
        // Before planning: the pose is out of reach too, but the missing limits come first.
        (run(&["--robot", "nojerk.urdf", "--pose", "2,0,0.25,0,0,0"]), 3, "give them with --set limits.jerk=[...]"),
        (
            run(&["--robot", "nojerk.urdf", "--jerk-limits", "1,2"]),
            3,
            "limits.jerk has 2 values; the robot has 7 joints",
        ),
        (run(&["--jerk-limits=-5"]), 2, "limits.jerk[0] = -5"),
        // Meshes.
        (plan(&["--part", "missing.obj"]), 3, "missing.obj"),
        (plan(&["--part", "cut.stl"]), 3, "binary STL header says"),
        (plan(&["--part", "fewer.stl"]), 3, "binary STL header says"),
        (plan(&["--part", "empty.obj"]), 3, "empty.obj"),
        (plan(&["--part", "garbage.obj"]), 3, "line 1: 'v 1 2': a vertex needs 3 numbers"),
        (plan(&["--part", "badface.obj"]), 3, "line 4: 'f 1 2 x': a face needs 3 vertex numbers"),
        (plan(&["--robot", "long.urdf", "--tip", "l30"]), 3, "has 30 moving joints; engrave solves chains of 1 to 8"),
        (plan(&["--part", "nan.obj"]), 3, "nan.obj"),
        (plan(&["--part", "a_file"]), 3, "a_file"),
        // Images.
        (plan(&["--image", "missing.png"]), 3, "missing.png"),
        (plan(&["--image", "broken.png"]), 3, "broken.png"),
        (plan(&["--image", "empty.png"]), 3, "empty.png"),
        // Placement and raster.
        (plan(&["--pose", "2.0,0,0.25,0,0,0"]), 4, "out of the arm's reach"),
        (args(&["plan", "--raster", "1x1", "-q"]), 4, "turnaround frame 16 pixels beyond the row end"),
        (args(&["plan", "--raster", "100000x100000", "-q"]), 4, "MiB of memory"),
        (args(&["plan", "--raster", "12by9", "-q"]), 2, "WIDTHxHEIGHT"),
        (args(&["plan", "--raster", "0x6", "-q"]), 2, "WIDTHxHEIGHT"),
        (plan(&["--pose", "1,2"]), 2, "6 comma-separated numbers"),
        (plan(&["--pose", "0.5,0,nan,0,0,0"]), 2, "expected a finite number"),
        (plan(&["--power", "0.5,0.2"]), 2, "power"),
        (plan(&["--rate", "0"]), 2, "path.rate = 0"),
        (plan(&["--rate=-5"]), 2, "path.rate"),
        (plan(&["--overscan=-1"]), 2, "overscan"),
        // Solver flags.
        (solve(&["--iters", "0"]), 2, "solver.iterations = 0: must be from 1 to 10000"),
        (solve(&["--iters", "1000000000"]), 2, "must be from 1 to 10000"),
        (solve(&["--tol", "2"]), 2, "solver.tolerance = 2"),
        (solve(&["--threads", "0"]), 2, "solver.threads = 0"),
        (solve(&["--threads", "100000"]), 2, "per core"),
        (solve(&["--cg-tol", "0"]), 2, "solver.cg_tolerance"),
        (solve(&["--cg-steps", "0"]), 2, "solver.cg_steps"),
        (solve(&["--segment-length", "1"]), 2, "solver.segment_length = 1"),
        (solve(&["--deep-segment-length", "1"]), 2, "solver.deep_segment_length = 1"),
        (solve(&["--partitions", "0"]), 2, "solver.partitions = 0"),
        (solve(&["--backend", "cuda"]), 2, "cuda"),
        (args(&["solve", "--raster", "8x6", "--overscan", "2", "--device", "tpu", "-q"]), 2, "tpu"),
        (solve(&["--gpu-precision", "f16"]), 2, "f16"),
        (
            args(&["solve", "--raster", "8x6", "--overscan", "2", "--device", "gpu", "--backend", "dense"]),
            2,
            "runs on the CPU only",
        ),
        (args(&["solve", "--raster", "48x36", "--device", "cpu", "--backend", "dense", "-q"]), 2, "dense oracle"),
        (solve(&["--weight", "axis=-1"]), 2, "weights.axis = -1"),
        (solve(&["--weight", "stiffness=1"]), 2, "stiffness"),
        (solve(&["--weight", "axis"]), 2, "is not KEY=VALUE"),
        (solve(&["--weights", "missing.json"]), 3, "missing.json"),
        (solve(&["--weights", "array.json"]), 3, "expected an object of named weights"),
        (solve(&["--weights", "weights_bad.json"]), 3, "axis"),
        (solve(&["--weights", "weights_unknown.json"]), 3, "stiffness"),
        (solve(&["--set", "weights.dof_scale=[1, 2]"]), 2, "weights.dof_scale has 2 values; the robot has 7 joints"),
        (solve(&["--set", "solver.iterations=many"]), 2, "solver.iterations"),
        (solve(&["--set", "limits.unknown=1"]), 2, "unknown key limits.unknown"),
        (solve(&["--set", "nothing"]), 2, "is not KEY=VALUE"),
        (solve(&["--set", &long]), 2, "characters): expected WIDTHxHEIGHT"),
        // Run settings.
        (run(&["--feed=0"]), 2, "process.feed_mm_s"),
        (run(&["--set", "limits.jerk_scale=2"]), 2, "limits.jerk_scale = 2"),
        (run(&["--set", "limits.velocity_scale=0"]), 2, "limits.velocity_scale"),
        // Job files.
        (args(&["run", "missing.toml"]), 3, "cannot read job file missing.toml"),
        (args(&["run", "syntax.toml"]), 3, "is not valid TOML"),
        (args(&["run", "unknown.toml"]), 3, "unknown key imag"),
        (args(&["run", "badvalue.toml"]), 3, "path.rate = -1"),
        (args(&["run", "badtype.toml"]), 3, "part.pose.z = \"high\": expected a number"),
        // search-pose.
        (search(&["--dx", "0,NaN,5"]), 2, "dx (mm) = NaN: must be a finite number"),
        (search(&["--dyaw", "inf"]), 2, "dyaw (deg) = inf"),
        (search(&["--candidates", "poses_short.txt"]), 3, "candidates line 1: pose takes 6 numbers"),
        (search(&["--candidates", "poses_nan.txt"]), 3, "pose: 'nan' is not a finite number"),
        (search(&["--candidates", "poses_empty.txt"]), 2, "no candidate poses"),
        (search(&["--candidates", "none.txt"]), 3, "reading none.txt"),
        (search(&["--dx=1", "--score-weights", "1,2"]), 2, "--score-weights takes 3 numbers"),
        (search(&["--dx=1", "--score-weights", "1,-1,1"]), 2, "score weight = -1"),
        (search(&["--dx=1", "--max-position-error=-1"]), 2, "max position error (mm) = -1"),
        (search(&["--dx=1", "--max-axis-error", "0"]), 2, "max axis error (deg) = 0"),
        (
            args(&[
                "search-pose",
                "--raster",
                "288x228",
                "--device",
                "cpu",
                "-q",
                "--dx",
                &(0..100).map(|i| i.to_string()).collect::<Vec<_>>().join(","),
                "--dy",
                &(0..100).map(|i| i.to_string()).collect::<Vec<_>>().join(","),
            ]),
            4,
            "10000 candidates",
        ),
        // bench.
        (args(&["bench", "--sizes", "8x6", "--horizons", "0", "--device", "cpu"]), 2, "--horizons 0"),
        (args(&["bench", "--sizes", "8x6", "--horizons", "10", "--batches", "0", "--device", "cpu"]), 2, "--batches 0"),
        (
            args(&["bench", "--sizes", "8x6", "--overscan", "2", "--horizons", "100000000", "--device", "cpu"]),
            2,
            "does not fit",
        ),
        // make-dome.
        (args(&["make-dome", "--size", "wide", "--out", "domes"]), 2, "--size 'wide'"),
        (args(&["make-dome", "--radius", "0", "--out", "domes"]), 2, "radius"),
        // Output folders.
        (plan(&["--out", "a_file"]), 5, "a_file"),
        (args(&["run", "--write-job", "/"]), 5, "not a file name"),
    ]
}

#[test]
fn every_bad_input_gets_its_exit_code_and_a_clear_message() {
    let dir = tempfile::tempdir().unwrap();
    fixtures(dir.path());
    let cases = cases();
    assert!(cases.len() >= 80, "{} cases", cases.len());
    let mut failures = Vec::new();
    for (args, code, needle) in &cases {
        let args: Vec<String> = if args.iter().any(|a| a == "--out" || a == "--write-job") || args[0] == "bench" {
            args.clone()
        } else {
            [args.clone(), vec!["--out".into(), "never".into()]].concat()
        };
        let out = engrave_in(dir.path(), &args, b"");
        let stderr = String::from_utf8_lossy(&out.stderr);
        let shown: Vec<String> = args.iter().map(|a| engrave::error::shorten(a)).collect();
        if out.status.code() != Some(*code) || !stderr.contains(needle) || stderr.contains("panicked") {
            failures.push(format!("{shown:?}: exit {:?}, wanted {code} and '{needle}': {stderr}", out.status.code()));
        }
        assert!(stderr.len() < 2000, "{shown:?}: a message of {} bytes", stderr.len());
        // Each message once: no line repeats its cause.
        let line = stderr.lines().find(|l| l.starts_with("error: ")).unwrap_or_default();
        if let Some((_, tail)) = line.rsplit_once(": ")
            && tail.len() > 12
            && line.matches(tail).count() > 1
        {
            failures.push(format!("{shown:?}: a cause printed twice: {line}"));
        }
    }
    assert!(!dir.path().join("never").join("targets.npy").exists(), "a failed command wrote outputs");
    assert!(failures.is_empty(), "{} of {} cases failed:\n{}", failures.len(), cases.len(), failures.join("\n"));
}

#[test]
fn transparent_pixels_get_no_power() {
    let dir = tempfile::tempdir().unwrap();
    let clear = image::RgbaImage::from_pixel(8, 6, image::Rgba([0, 0, 0, 0]));
    clear.save(dir.path().join("clear.png")).unwrap();
    let out = engrave_in(dir.path(), &plan(&["--image", "clear.png", "--csv-tables", "--out", "p"]), b"");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let csv = std::fs::read_to_string(dir.path().join("p/targets.csv")).unwrap();
    let power: Vec<f64> = csv.lines().skip(1).map(|l| l.split(',').nth(6).unwrap().parse().unwrap()).collect();
    assert!(!power.is_empty() && power.iter().all(|&p| p == 0.0), "black but transparent pixels must not burn");
}

#[test]
fn repose_reports_a_line_that_is_not_text_and_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let script = b"move 1 0 0 0\n\xff\xfe not text\nshow\nquit\n";
    let out = engrave_in(
        dir.path(),
        &args(&["repose", "--raster", "24x18", "--overscan", "2", "--device", "cpu", "-q", "--out", "r"]),
        script,
    );
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("move takes 3 numbers"), "{stderr}");
    assert!(stderr.contains("line 2: not UTF-8 text"), "{stderr}");
    assert!(stdout.contains("pose "), "the session went on to `show`: {stdout}");
}

#[test]
fn limits_from_the_job_let_a_robot_without_them_run() {
    let dir = tempfile::tempdir().unwrap();
    fixtures(dir.path());
    let out = engrave_in(dir.path(), &run(&["--robot", "nojerk.urdf", "--jerk-limits", "4000", "--out", "j"]), b"");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let job = std::fs::read_to_string(dir.path().join("j/job.toml")).unwrap();
    assert!(job.contains("jerk = [4000.0]"), "{job}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("j/report.json")).unwrap()).unwrap();
    let jerk_use = report["retime"]["utilisation"].as_array().unwrap().iter().map(|u| u["jerk"].as_f64().unwrap());
    assert!(jerk_use.fold(0.0, f64::max) <= 1.0 + 1e-6, "the program keeps to the job's jerk limit");
}
