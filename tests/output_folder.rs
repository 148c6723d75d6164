//! An output folder holds one complete job: one writer at a time, the
//! previous job replaced as a whole (its manifest's files removed),
//! interrupts and killed runs leave no staging files, and inputs are never
//! overwritten. End to end, the real binary, temporary folders.

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::Path;
use std::process::{Command, Output};

fn engrave(args: &[&str], dir: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_engrave")).args(args).current_dir(dir).output().expect("engrave runs")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A run at `raster` (tiny, CPU) into `out`.
fn run_args<'a>(raster: &'a str, out: &'a str) -> Vec<&'a str> {
    vec!["run", "--raster", raster, "--overscan", "2", "--device", "cpu", "--iters", "4", "-q", "--out", out]
}

fn manifest(dir: &Path) -> engrave::report::Manifest {
    serde_json::from_str(&std::fs::read_to_string(dir.join(engrave::report::MANIFEST)).unwrap()).unwrap()
}

/// Every file the manifest names exists, nothing is staged, and the plan's
/// raster is the job's.
fn holds_one_job(dir: &Path) -> String {
    let m = manifest(dir);
    for file in &m.files {
        assert!(dir.join(file).is_file(), "{file} of the manifest is missing");
    }
    assert!(!dir.join(".engrave-staging").exists(), "staging files left");
    let plan: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("plan.json")).unwrap()).unwrap();
    let raster = format!("{}x{}", plan["raster"]["width"], plan["raster"]["height"]);
    if m.files.iter().any(|f| f == "job.toml") {
        let job = std::fs::read_to_string(dir.join("job.toml")).unwrap();
        assert!(job.contains(&format!("raster = \"{raster}\"")), "job.toml and plan.json disagree");
        let report: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
        assert_eq!(format!("{}x{}", report["raster"]["width"], report["raster"]["height"]), raster);
    }
    raster
}

#[test]
fn a_busy_folder_is_refused_at_once_naming_the_holder() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("D")).unwrap();
    let mut lock =
        OpenOptions::new().create(true).truncate(false).write(true).open(dir.path().join("D/.engrave.lock")).unwrap();
    lock.try_lock().unwrap();
    write!(lock, "{}", std::process::id()).unwrap();
    let out = engrave(&run_args("24x18", "D"), dir.path());
    assert_eq!(out.status.code(), Some(5), "{}", stderr(&out));
    assert!(stderr(&out).contains(&format!("process {} is writing there", std::process::id())), "{}", stderr(&out));
    assert!(!dir.path().join("D/targets.npy").exists());
    drop(lock);
    let out = engrave(&run_args("24x18", "D"), dir.path());
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(holds_one_job(&dir.path().join("D")), "24x18");
}

#[test]
fn simultaneous_runs_leave_one_complete_job_and_the_loser_exits_5() {
    let dir = tempfile::tempdir().unwrap();
    for pair in 0..4 {
        let spawn = |raster: &str| {
            Command::new(env!("CARGO_BIN_EXE_engrave"))
                .args(run_args(raster, "D"))
                .current_dir(dir.path())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .unwrap()
        };
        let (a, b) = (spawn("24x18"), spawn("32x24"));
        let (a, b) = (a.wait_with_output().unwrap(), b.wait_with_output().unwrap());
        for out in [&a, &b] {
            assert!(matches!(out.status.code(), Some(0 | 5)), "pair {pair}: {}", stderr(out));
            if out.status.code() == Some(5) {
                assert!(stderr(out).contains("is writing there"), "{}", stderr(out));
            }
        }
        assert!(a.status.success() || b.status.success(), "pair {pair}: neither run finished");
        let raster = holds_one_job(&dir.path().join("D"));
        assert!(raster == "24x18" || raster == "32x24");
    }
}

#[test]
fn a_plan_replaces_a_run_as_a_whole() {
    let dir = tempfile::tempdir().unwrap();
    assert!(engrave(&run_args("24x18", "D"), dir.path()).status.success());
    assert!(dir.path().join("D/program.npy").exists());
    let out = engrave(&["plan", "--raster", "32x24", "--overscan", "2", "-q", "--out", "D"], dir.path());
    assert!(out.status.success(), "{}", stderr(&out));
    let d = dir.path().join("D");
    for gone in ["program.npy", "program.csv", "joints.npy", "report.json", "job.toml", "excitation.png"] {
        assert!(!d.join(gone).exists(), "{gone} of the earlier run is still there");
    }
    assert_eq!(manifest(&d).command, "plan");
    assert_eq!(holds_one_job(&d), "32x24");
}

#[test]
fn an_interrupt_keeps_the_previous_job_and_leaves_no_staging() {
    let dir = tempfile::tempdir().unwrap();
    assert!(engrave(&run_args("24x18", "D"), dir.path()).status.success());
    let before = std::fs::read(dir.path().join("D/program.npy")).unwrap();
    for (signal, code) in [("-INT", 130), ("-TERM", 143)] {
        let child = Command::new(env!("CARGO_BIN_EXE_engrave"))
            .args(["run", "--raster", "288x228", "--device", "cpu", "-q", "--out", "D"])
            .current_dir(dir.path())
            .spawn()
            .unwrap();
        std::thread::sleep(std::time::Duration::from_millis(700));
        assert!(Command::new("kill").args([signal, &child.id().to_string()]).status().unwrap().success());
        let out = child.wait_with_output().unwrap();
        assert_eq!(out.status.code(), Some(code), "{signal}");
        assert_eq!(std::fs::read(dir.path().join("D/program.npy")).unwrap(), before, "{signal}");
        assert_eq!(holds_one_job(&dir.path().join("D")), "24x18");
    }
}

#[test]
fn what_a_killed_run_left_is_removed_by_the_next() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().join("D");
    std::fs::create_dir_all(d.join(".engrave-staging")).unwrap();
    File::create(d.join(".engrave-staging/program.npy")).unwrap();
    File::create(d.join(".engrave-0123.partial")).unwrap();
    assert!(engrave(&run_args("24x18", "D"), dir.path()).status.success());
    assert!(!d.join(".engrave-0123.partial").exists());
    assert_eq!(holds_one_job(&d), "24x18");
}

#[test]
fn inputs_inside_the_output_folder_are_never_overwritten() {
    let dir = tempfile::tempdir().unwrap();
    let j = dir.path().join("J");
    std::fs::create_dir(&j).unwrap();
    let text = "[image]\nraster = \"24x18\"\n[path]\noverscan = 2\n[solver]\ndevice = \"cpu\"\n[output]\ndir = \".\"\n";
    std::fs::write(j.join("job.toml"), text).unwrap();
    // A job file in its own output folder is run, and kept as it is.
    let out = engrave(&["run", "J/job.toml", "-q"], dir.path());
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(std::fs::read_to_string(j.join("job.toml")).unwrap(), text);
    assert!(j.join("program.npy").exists() && !manifest(&j).files.contains(&"job.toml".to_string()));
    // An image named like an output.
    let image = Path::new(env!("CARGO_MANIFEST_DIR")).join("parts/images/calibration.png");
    std::fs::copy(image, j.join("toolpath.png")).unwrap();
    let before = std::fs::read(j.join("toolpath.png")).unwrap();
    let out = engrave(
        &["plan", "--image", "J/toolpath.png", "--raster", "24x18", "--overscan", "2", "--out", "J"],
        dir.path(),
    );
    assert_eq!(out.status.code(), Some(5), "{}", stderr(&out));
    assert_eq!(std::fs::read(j.join("toolpath.png")).unwrap(), before);
}
