//! Re-posing the part: the re-plan fast path against a fresh plan, warm
//! against cold re-solves, `engrave repose` driven by a command script, and
//! `engrave search-pose` ranking.

use std::io::Write;
use std::path::Path;
use std::process::{Command, Output, Stdio};

use engrave::config::{JobDocument, JobFile, SAMPLE_POSE};
use engrave::part::Pose;
use engrave::pipeline::search::{self, Outcome, ScoreSettings};
use engrave::pipeline::{Axis, Change, Plan, PlanError, PlanSettings, Session, SolveSettings};
use engrave::progress::Silent;
use engrave::solve::DeviceChoice;

/// The sample job on a tiny raster, on the CPU, writing into `dir`. At
/// 20 Hz its pixels (17 mm) pass at about the sample's joint speeds.
fn tiny_job(dir: &Path) -> JobFile {
    let mut job = JobFile::default();
    job.output.dir = dir.join("out");
    job.image.raster = Some("24x18".parse().unwrap());
    job.path.overscan = 4;
    job.path.rate = 20.0;
    job.solver.device = DeviceChoice::Cpu;
    // The sample clamp stands where the sample's fine raster turns; this
    // coarse one turns wider, into it (tests/clearance.rs has clamps).
    job.fixture.clear();
    job
}

fn engrave(args: &[&str], dir: &Path, stdin: &str) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_engrave"))
        .args(args)
        .current_dir(dir)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("engrave runs");
    child.stdin.take().unwrap().write_all(stdin.as_bytes()).unwrap();
    child.wait_with_output().unwrap()
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

#[test]
fn a_reposed_plan_is_a_new_plan() {
    let settings = PlanSettings { raster: Some("24x18".parse().unwrap()), overscan: 3, ..PlanSettings::sample() };
    let nominal = Plan::new(settings.clone(), &Silent).unwrap();
    let turned = Change::Rotate(Axis::X, 3.0).apply(&Change::Move([4.0, -6.0, 2.5]).apply(&SAMPLE_POSE));
    let moved = Pose { yaw: turned.yaw + 0.05, ..turned };
    let fast = nominal.reposed(moved).unwrap();
    let fresh = Plan::new(PlanSettings { pose: moved, ..settings }, &Silent).unwrap();
    let (a, b) = (&fast.toolpath, &fresh.toolpath);
    assert_eq!(a.len(), b.len());
    let position = a.position.iter().zip(&b.position).map(|(p, q)| (p - q).norm()).fold(0.0, f64::max);
    let axis = a.axis.iter().zip(&b.axis).map(|(p, q)| (p - q).norm()).fold(0.0, f64::max);
    assert!(position < 1e-9 && axis < 1e-9, "position {position:e} m, axis {axis:e}");
    assert!(position > 0.0 || axis > 0.0 || a.position == b.position);
    assert_eq!((&a.power, a.map), (&b.power, b.map));
    assert_eq!(fast.settings.pose, moved);
    // Out of reach is checked again.
    let far = Pose { x: SAMPLE_POSE.x + 0.6, ..SAMPLE_POSE };
    assert!(matches!(nominal.reposed(far), Err(PlanError::Unreachable { .. })));
}

#[test]
fn a_warm_re_solve_ends_where_a_cold_one_does() {
    let dir = tempfile::tempdir().unwrap();
    let mut job = tiny_job(dir.path());
    (job.image.raster, job.path.overscan, job.path.rate) = (Some("12x9".parse().unwrap()), 2, 10.0);
    // Both to convergence, where the LM tail is slow (the null-space motion is damped).
    job.solver.iterations = 400;
    job.solver.tolerance = 1e-6;
    let settings = SolveSettings::of(&job).unwrap();
    let mut session = Session::start(job, settings, &Silent).unwrap();
    let warm = session.change(&Change::Move([5.0, 0.0, 0.0]), &Silent).unwrap().clone();
    assert!(warm.warm && warm.index == 2);
    let warm_start = session.solution().lm.cost_trace[0][0];
    let cold = session.resolve(true, &Silent).unwrap().clone();
    assert!(!cold.warm);
    let cold_start = session.solution().lm.cost_trace[0][0];
    assert!(warm_start < 0.5 * cold_start, "warm start at cost {warm_start}, cold at {cold_start}");
    assert!(warm.iterations <= cold.iterations, "warm {} vs cold {} iterations", warm.iterations, cold.iterations);
    // The same problem (same plan), so the same objective: warm and cold agree.
    let relative = (warm.final_cost - cold.final_cost).abs() / cold.final_cost;
    assert!(
        relative < 1e-3,
        "warm cost {} vs cold {} ({} vs {} iterations)",
        warm.final_cost,
        cold.final_cost,
        warm.iterations,
        cold.iterations
    );
    // Within 5%, or (tracking of nanometres) within a floor far below what matters.
    let close = |what: &str, w: f64, c: f64, floor: f64| {
        assert!((w - c).abs() <= 0.05 * c.abs() + floor, "{what}: warm {w} vs cold {c}")
    };
    let (w, c) = (&warm.metrics, &cold.metrics);
    close("position error max (mm)", w.image.pos_err_mm.max, c.image.pos_err_mm.max, 1e-4);
    close("axis error max (deg)", w.image.axis_err_deg.max, c.image.axis_err_deg.max, 1e-3);
    close("jerk mean", w.all.qddd_mean, c.all.qddd_mean, 0.0);
    close("jerk peak", w.all.qddd_max, c.all.qddd_max, 0.0);
    close("acceleration peak", w.all.qdd_peak, c.all.qdd_peak, 0.0);
    // A change that fails keeps the pose and the solution.
    let pose = session.pose();
    assert!(session.change(&Change::Move([0.0, 0.0, 900.0]), &Silent).is_err());
    assert_eq!(session.pose(), pose);
    assert_eq!(session.last().index, 3);
    assert_eq!(session.job().part.pose, pose);
}

#[test]
fn search_ranks_a_bad_candidate_last() {
    let dir = tempfile::tempdir().unwrap();
    let job = tiny_job(dir.path());
    let settings = SolveSettings::of(&job).unwrap();
    let plan = Plan::new(PlanSettings::of(&job).unwrap(), &Silent).unwrap();
    let mut candidates = search::grid(&job.part.pose, &[-5.0, 0.0, 5.0], &[], &[], &[0.0, 2.0]).unwrap();
    let far = Pose { x: SAMPLE_POSE.x + 0.6, ..SAMPLE_POSE };
    candidates.insert(2, search::Candidate { pose: far, label: "out of reach".into() });
    let result = search::search(&plan, candidates, &settings, &ScoreSettings::default(), true, &Silent).unwrap();
    assert_eq!(result.ranked.len(), 7);
    assert_eq!(result.batch.batch, 6, "the six that plan are one batch");
    let last = result.ranked.last().unwrap();
    assert_eq!(last.candidate.label, "out of reach");
    assert!(matches!(&last.outcome, Outcome::Failed { reason } if reason.contains("out of the arm's reach")));
    assert!(result.best().is_some());
    let ranks: Vec<usize> = result.ranked.iter().map(|r| r.rank).collect();
    assert_eq!(ranks, (1..=7).collect::<Vec<_>>());
    let scores: Vec<f64> = result
        .ranked
        .iter()
        .filter_map(|r| match r.outcome {
            Outcome::Feasible { score, .. } => Some(score),
            _ => None,
        })
        .collect();
    assert!(scores.windows(2).all(|w| w[0] <= w[1]), "{scores:?}");
    assert!(result.single.as_ref().is_some_and(|s| s.batch == 1));
}

#[test]
fn repose_runs_a_command_script() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("job.toml"), tiny_job(dir.path()).to_toml(dir.path())).unwrap();
    let script = "move 5 0 0\n# a comment\nrotate z 2\nfrobnicate 3\nmove 1 2\nmove 0 0 900\nshow\nwrite moved\nquit\nmove 1 0 0\n";
    let out = engrave(&["repose", "job.toml", "-q"], dir.path(), script);
    let (stdout, stderr) = (text(&out.stdout), text(&out.stderr));
    assert!(out.status.success(), "{stderr}");
    let solves: Vec<&str> = stdout.lines().filter(|l| l.starts_with("solve ")).collect();
    assert_eq!(solves.len(), 3, "{stdout}");
    assert!(solves[0].starts_with("solve 1 (start): plan "), "{}", solves[0]);
    assert!(solves[1].starts_with("solve 2 (move 5 0 0 mm): plan "), "{}", solves[1]);
    assert!(solves[2].starts_with("solve 3 (rotate z 2 deg): plan "), "{}", solves[2]);
    for line in &solves[1..] {
        for part in ["iterations warm (cold took", "pos max", "peak jerk", "limit margin"] {
            assert!(line.contains(part), "{line}");
        }
    }
    let errors: Vec<&str> = stderr.lines().filter(|l| l.starts_with("error: ")).collect();
    assert_eq!(errors.len(), 3, "{stderr}");
    assert!(errors[0].contains("'frobnicate'"), "{}", errors[0]);
    assert!(errors[1].contains("move takes 3 numbers"), "{}", errors[1]);
    assert!(errors[2].contains("out of the arm's reach") && errors[2].contains("the pose stays"), "{}", errors[2]);
    assert!(stdout.contains("pose 0.505 0 0.25 11.4592 0 92 (x y z m, roll pitch yaw deg)"), "{stdout}");
    assert!(stdout.contains("wrote ") && stdout.contains("files to moved"), "{stdout}");

    let moved = dir.path().join("moved");
    for file in ["job.toml", "program.csv", "joints.npy", "report.json", "excitation.png", "targets.npy", "plan.json"] {
        assert!(moved.join(file).exists(), "{file} written");
    }
    let job = JobDocument::load(&moved.join("job.toml")).unwrap().job().unwrap();
    let pose = job.part.pose;
    assert!((pose.x - 0.505).abs() < 1e-12 && (pose.yaw - SAMPLE_POSE.yaw - 2f64.to_radians()).abs() < 1e-9);
    assert_eq!(std::fs::canonicalize(&job.output.dir).unwrap(), std::fs::canonicalize(&moved).unwrap());
    let plan: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(moved.join("plan.json")).unwrap()).unwrap();
    assert_eq!(plan["pose"]["x"], 0.505);

    // End of input ends the session too; without the rerun feature --rerun is an error that says so.
    let out = engrave(&["repose", "job.toml", "-q"], dir.path(), "solve cold\n");
    assert!(out.status.success());
    assert!(text(&out.stdout).contains("solve 2 (solve cold)"));
    if !cfg!(feature = "rerun") {
        let out = engrave(&["repose", "job.toml", "--rerun", "s.rrd"], dir.path(), "");
        assert_eq!(out.status.code(), Some(2));
        assert!(text(&out.stderr).contains("--features rerun"));
    }
}

#[test]
fn search_pose_writes_the_table_and_the_best_job() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("job.toml"), tiny_job(dir.path()).to_toml(dir.path())).unwrap();
    std::fs::write(
        dir.path().join("poses.txt"),
        "# x y z roll pitch yaw\n0.5 0 0.25 11.4592 0 90\n1.2 0 0.25 11.4592 0 90  # out of reach\n0.505, 0, 0.25, 11.4592, 0, 92\n",
    )
    .unwrap();
    let out = engrave(&["search-pose", "job.toml", "--candidates", "poses.txt", "--out", "s", "-q"], dir.path(), "");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let csv = std::fs::read_to_string(dir.path().join("s/search.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows.len(), 4, "{csv}");
    assert!(rows[0].starts_with("rank,candidate,x_m,"));
    assert!(rows[3].starts_with("3,\"line 3\",1.2,") && rows[3].contains(",failed,"), "{}", rows[3]);
    let best = JobDocument::load(&dir.path().join("s/best.toml")).unwrap().job().unwrap();
    assert!(best.part.pose.x < 0.51);
    let stdout = text(&out.stdout);
    assert!(stdout.contains("score = ") && stdout.contains("solved as one batch"), "{stdout}");

    let out =
        engrave(&["search-pose", "job.toml", "--dx=-5,5", "--dyaw", "0,2", "--compare-single", "-q"], dir.path(), "");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(stdout.contains("4 candidates planned, 4 solved as one batch"), "{stdout}");
    assert!(stdout.contains("batch / single = "), "{stdout}");
    assert!(dir.path().join("out/search.csv").exists(), "the job's output directory by default");
}
