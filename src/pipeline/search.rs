//! `engrave search-pose`: candidate poses of the part around the nominal
//! one, planned by [`Plan::reposed`] and solved as one batch (B trajectories
//! in one problem), then ranked by a stated score.
//!
//! All candidates share the nominal plan's rest pose (a problem has one),
//! so they are compared under one redundancy resolution.

use super::plan::{Plan, PlanError};
use super::solve::{self, JobError, SolveSettings};
use crate::error::{ErrorKind, Kinded};
use crate::part::{Pose, PoseText, PoseWordsError, pose_in_degrees};
use crate::progress::Progress;
use crate::report::metrics::TrajectoryMetrics;
use crate::solve::{Backend, Replays, Start};
use crate::toolpath::Toolpath;

/// A pose to try.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    pub pose: Pose,
    /// Where it came from: its grid offsets, or its line in a file.
    pub label: String,
}

/// The cartesian product of offsets from `nominal`: translations in mm in
/// the world frame, and turns in degrees about the world z axis through
/// the part origin (which add to the yaw). An empty list is `[0]`; every
/// offset must be a finite number.
pub fn grid(nominal: &Pose, dx: &[f64], dy: &[f64], dz: &[f64], dyaw: &[f64]) -> Result<Vec<Candidate>, SearchError> {
    for (what, values) in [("dx (mm)", dx), ("dy (mm)", dy), ("dz (mm)", dz), ("dyaw (deg)", dyaw)] {
        if let Some(v) = values.iter().find(|v| !v.is_finite()) {
            return Err(SearchError::Setting { what, value: v.to_string(), expected: "must be a finite number" });
        }
    }
    let or_zero = |v: &[f64]| if v.is_empty() { vec![0.0] } else { v.to_vec() };
    let (dx, dy, dz, dyaw) = (or_zero(dx), or_zero(dy), or_zero(dz), or_zero(dyaw));
    let mut out = Vec::new();
    for &x in &dx {
        for &y in &dy {
            for &z in &dz {
                for &w in &dyaw {
                    out.push(Candidate {
                        pose: Pose {
                            x: nominal.x + x * 1e-3,
                            y: nominal.y + y * 1e-3,
                            z: nominal.z + z * 1e-3,
                            yaw: nominal.yaw + w.to_radians(),
                            ..*nominal
                        },
                        label: format!("d {x} {y} {z} mm, dyaw {w} deg"),
                    });
                }
            }
        }
    }
    Ok(out)
}

/// Candidates from text, one pose per line as the `repose` command `pose`
/// takes it (`X Y Z ROLL PITCH YAW`, metres and degrees, spaces or commas);
/// blank lines and `#` comments are skipped.
pub fn parse_candidates(text: &str) -> Result<Vec<Candidate>, SearchError> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or_default();
        let words: Vec<&str> = line.split([' ', '\t', ',']).filter(|w| !w.is_empty()).collect();
        if words.is_empty() {
            continue;
        }
        let pose = pose_in_degrees(&words).map_err(|error| SearchError::Candidate { line: i + 1, error })?;
        out.push(Candidate { pose, label: format!("line {}", i + 1) });
    }
    Ok(out)
}

/// Feasibility thresholds and the weights of the score's terms.
#[derive(Debug, Clone, Copy)]
pub struct ScoreSettings {
    /// Largest position error in the image, mm.
    pub max_position_error_mm: f64,
    /// Largest tool-axis error in the image, degrees.
    pub max_axis_error_deg: f64,
    /// Weights of the jerk, tracking and margin terms.
    pub weights: [f64; 3],
}

impl Default for ScoreSettings {
    fn default() -> Self {
        Self { max_position_error_mm: 0.1, max_axis_error_deg: 1.0, weights: [1.0; 3] }
    }
}

impl ScoreSettings {
    /// Thresholds must be positive, weights finite and not negative.
    pub fn validate(&self) -> Result<(), SearchError> {
        let positive = |what, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(SearchError::Setting { what, value: v.to_string(), expected: "must be a positive number" })
            }
        };
        positive("max position error (mm)", self.max_position_error_mm)?;
        positive("max axis error (deg)", self.max_axis_error_deg)?;
        if let Some(w) = self.weights.iter().find(|w| !(w.is_finite() && **w >= 0.0)) {
            let expected = "must be finite and not negative";
            return Err(SearchError::Setting { what: "score weight", value: w.to_string(), expected });
        }
        Ok(())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SearchError {
    #[error("no candidate poses (give offsets or a candidates file)")]
    NoCandidates,
    #[error("candidates line {line}: {error}")]
    Candidate { line: usize, error: PoseWordsError },
    #[error("{what} = {value}: {expected}")]
    Setting { what: &'static str, value: String, expected: &'static str },
    #[error(
        "{candidates} candidates of {frames} frames each need about {need_mib} MiB to plan and solve, but only {available_mib} MiB of memory is available; try fewer candidates or a smaller raster (image.raster)"
    )]
    TooMany { candidates: usize, frames: usize, need_mib: u64, available_mib: u64 },
    #[error(transparent)]
    Job(#[from] JobError),
}

impl Kinded for SearchError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::NoCandidates | Self::Setting { .. } => ErrorKind::Usage,
            Self::TooMany { .. } => ErrorKind::Infeasible,
            Self::Candidate { .. } => ErrorKind::Input,
            Self::Job(e) => e.kind(),
        }
    }
}

/// How a candidate came out.
#[derive(Debug, Clone)]
pub enum Outcome {
    /// Solved and within every limit; lower scores are better.
    Feasible { score: f64, metrics: TrajectoryMetrics },
    /// Solved, but outside a limit (the reason says which).
    Infeasible { reason: String, metrics: TrajectoryMetrics },
    /// Not solved: its plan failed (e.g. out of reach).
    Failed { reason: String },
}

#[derive(Debug, Clone)]
pub struct Ranked {
    /// 1 for the best.
    pub rank: usize,
    /// Its place in the input, from 0.
    pub index: usize,
    pub candidate: Candidate,
    pub outcome: Outcome,
}

/// Timings of one batch solve.
#[derive(Debug, Clone)]
pub struct BatchTiming {
    /// Trajectories in the batch.
    pub batch: usize,
    /// The LM solve, s: wall time on the CPU, device time of a graph replay on the GPU.
    pub solve_s: f64,
    pub init_s: f64,
    pub iterations: usize,
}

#[derive(Debug, Clone)]
pub struct SearchResult {
    /// Best first: feasible by score, then infeasible by limit margin, then failed plans.
    pub ranked: Vec<Ranked>,
    pub batch: BatchTiming,
    /// The best candidate solved alone (with `compare_single`).
    pub single: Option<BatchTiming>,
    /// "cpu" or the GPU's name.
    pub device: String,
}

impl SearchResult {
    /// The best feasible candidate.
    pub fn best(&self) -> Option<&Ranked> {
        self.ranked.first().filter(|r| matches!(r.outcome, Outcome::Feasible { .. }))
    }
}

/// Plans every candidate from `nominal`, solves those that plan as one batch
/// and ranks them; with `compare_single` also times the best one alone.
pub fn search(
    nominal: &Plan,
    candidates: Vec<Candidate>,
    settings: &SolveSettings,
    score: &ScoreSettings,
    compare_single: bool,
    progress: &dyn Progress,
) -> Result<SearchResult, SearchError> {
    if candidates.is_empty() {
        return Err(SearchError::NoCandidates);
    }
    score.validate()?;
    check_memory(candidates.len(), nominal.frames())?;
    // Batch and single times compare as device times of warm replays.
    let timed = SolveSettings { replays: Some(Replays { warmups: 1, repeats: 1 }), ..settings.clone() };
    let settings = if compare_single && settings.replays.is_none() { &timed } else { settings };
    let plans: Vec<Result<Plan, PlanError>> = candidates.iter().map(|c| nominal.reposed(c.pose)).collect();
    let paths: Vec<&Toolpath> = plans.iter().filter_map(|p| p.as_ref().ok()).map(|p| &p.toolpath).collect();
    let (metrics, batch, device) = if paths.is_empty() {
        (Vec::new(), BatchTiming { batch: 0, solve_s: 0.0, init_s: 0.0, iterations: 0 }, "-".to_string())
    } else {
        solve_batch(nominal, &paths, settings, progress)?
    };
    let mut solved = metrics.into_iter();
    let joints = nominal.chain.joint_names();
    let outcomes: Vec<Outcome> = plans
        .iter()
        .map(|plan| match plan {
            Ok(_) => {
                let metrics = solved.next().expect("one metrics per solved candidate");
                match infeasible(&metrics, score, &joints) {
                    Some(reason) => Outcome::Infeasible { reason, metrics },
                    None => Outcome::Feasible { score: 0.0, metrics },
                }
            }
            Err(e) => Outcome::Failed { reason: e.to_string() },
        })
        .collect();
    let mut ranked = rank(candidates, outcomes, score);
    let best = ranked.first().and_then(|r| plans[r.index].as_ref().ok());
    let single = match best {
        Some(plan) if compare_single => Some(solve_batch(nominal, &[&plan.toolpath], settings, progress)?.1),
        _ => None,
    };
    for (i, r) in ranked.iter_mut().enumerate() {
        r.rank = i + 1;
    }
    Ok(SearchResult { ranked, batch, single, device })
}

/// Bytes per frame of one candidate: its re-posed plan, its targets, and
/// its share of the batch's band and work vectors (7 joints, acceleration
/// smoothing: the sample's problem).
const BYTES_PER_CANDIDATE_FRAME: u64 = 260 + 64 + 2 * 2 * 49 * 8 + 6 * 7 * 8 + 128;

/// Refuses a batch that would not fit in memory before anything is planned.
fn check_memory(candidates: usize, frames: usize) -> Result<(), SearchError> {
    match crate::memory::shortfall(candidates as u64 * frames as u64 * BYTES_PER_CANDIDATE_FRAME) {
        Some((need_mib, available_mib)) => Err(SearchError::TooMany { candidates, frames, need_mib, available_mib }),
        None => Ok(()),
    }
}

/// Why a solved candidate is infeasible, if it is.
fn infeasible(m: &TrajectoryMetrics, score: &ScoreSettings, joints: &[&str]) -> Option<String> {
    if m.all.limit_margin_rad <= 0.0 {
        let joint = joints.get(m.all.limit_margin_joint).copied().unwrap_or("?");
        Some(format!("{joint} at its limit ({:.3} rad)", m.all.limit_margin_rad))
    } else if m.image.pos_err_mm.max > score.max_position_error_mm {
        Some(format!("position error {:.3} mm > {} mm", m.image.pos_err_mm.max, score.max_position_error_mm))
    } else if m.image.axis_err_deg.max > score.max_axis_error_deg {
        Some(format!("axis error {:.3} deg > {} deg", m.image.axis_err_deg.max, score.max_axis_error_deg))
    } else {
        None
    }
}

/// The score's three terms of `m`: jerk (peak joint jerk), tracking (max
/// position error in the image), margin (closest joint-limit approach).
pub fn terms(m: &TrajectoryMetrics) -> [f64; 3] {
    [m.all.qddd_max, m.image.pos_err_mm.max, m.all.limit_margin_rad]
}

fn rank(candidates: Vec<Candidate>, mut outcomes: Vec<Outcome>, score: &ScoreSettings) -> Vec<Ranked> {
    let median = |i: usize| {
        let mut v: Vec<f64> = outcomes
            .iter()
            .filter_map(|o| match o {
                Outcome::Feasible { metrics, .. } => Some(terms(metrics)[i]),
                _ => None,
            })
            .collect();
        v.sort_by(f64::total_cmp);
        // Guards a zero median (e.g. exact tracking) against division by zero.
        v.get(v.len() / 2).copied().unwrap_or(1.0).max(1e-12)
    };
    let medians = [median(0), median(1), median(2)];
    let w = score.weights;
    for o in &mut outcomes {
        if let Outcome::Feasible { score, metrics } = o {
            let [jerk, track, margin] = terms(metrics);
            *score = w[0] * jerk / medians[0] + w[1] * track / medians[1] + w[2] * medians[2] / margin;
        }
    }
    // Feasible by score, infeasible by margin (largest first), failed last; ties keep the input order.
    let key = |o: &Outcome| match o {
        Outcome::Feasible { score, .. } => (0, *score),
        Outcome::Infeasible { metrics, .. } => (1, -metrics.all.limit_margin_rad),
        Outcome::Failed { .. } => (2, 0.0),
    };
    let mut ranked: Vec<Ranked> = candidates
        .into_iter()
        .zip(outcomes)
        .enumerate()
        .map(|(index, (candidate, outcome))| Ranked { rank: 0, index, candidate, outcome })
        .collect();
    ranked.sort_by(|a, b| {
        let (ka, kb) = (key(&a.outcome), key(&b.outcome));
        ka.0.cmp(&kb.0).then(ka.1.total_cmp(&kb.1))
    });
    ranked
}

type Batch = (Vec<TrajectoryMetrics>, BatchTiming, String);

/// Solves `paths` (toolpaths of `nominal`'s raster) as one batch from the
/// initialization, with the nominal plan's rest pose.
fn solve_batch(
    nominal: &Plan,
    paths: &[&Toolpath],
    settings: &SolveSettings,
    progress: &dyn Progress,
) -> Result<Batch, JobError> {
    crate::with_dofs!(nominal.chain.dofs(), solve_batch_fixed(nominal, paths, settings, progress))
}

fn solve_batch_fixed<const N: usize>(
    nominal: &Plan,
    paths: &[&Toolpath],
    settings: &SolveSettings,
    progress: &dyn Progress,
) -> Result<Batch, JobError> {
    if settings.backend == Backend::Perframe {
        return Err(JobError::NotLm);
    }
    let mut solver = solve::solver::<N>(settings, nominal.frames() * paths.len())?;
    let weights = solve::paced(&settings.weights, nominal, settings);
    let (problem, _) = solve::problem_with_rest::<N>(nominal, Some(paths), &weights, None)?;
    let map = nominal.toolpath.map;
    let out = crate::solve::solve(&problem, Start::Initialize(map), &mut solver, &settings.lm, progress)?;
    let (solve_s, device) = match &out.gpu {
        // The device time of a replay of the whole batch solve, when one was timed.
        Some(run) => (run.steady_s.unwrap_or(run.cold_s), run.device_name.clone()),
        None => (out.time_s - out.time_init_s, "cpu".to_string()),
    };
    let metrics = (0..paths.len())
        .map(|b| {
            solve::evaluate_trajectory(&problem, &nominal.chain, &out.q, b, &paths[b].map, settings.tolerance).metrics
        })
        .collect();
    let timing = BatchTiming { batch: paths.len(), solve_s, init_s: out.time_init_s, iterations: out.lm.iterations };
    Ok((metrics, timing, device))
}

/// The ranking as CSV, best first.
pub fn write_csv(w: &mut dyn std::io::Write, result: &SearchResult) -> std::io::Result<()> {
    writeln!(
        w,
        "rank,candidate,x_m,y_m,z_m,roll_deg,pitch_deg,yaw_deg,status,score,peak_jerk_rad_s3,pos_max_mm,limit_margin_rad,axis_max_deg,reason"
    )?;
    for r in &result.ranked {
        let p = &r.candidate.pose;
        let [roll, pitch, yaw] = [p.roll, p.pitch, p.yaw].map(f64::to_degrees);
        write!(w, "{},\"{}\",{},{},{},{},{},{},", r.rank, r.candidate.label, p.x, p.y, p.z, roll, pitch, yaw)?;
        match &r.outcome {
            Outcome::Feasible { score, metrics } => {
                let [jerk, track, margin] = terms(metrics);
                writeln!(w, "feasible,{score},{jerk},{track},{margin},{},", metrics.image.axis_err_deg.max)?
            }
            Outcome::Infeasible { reason, metrics } => {
                let [jerk, track, margin] = terms(metrics);
                writeln!(w, "infeasible,,{jerk},{track},{margin},{},\"{reason}\"", metrics.image.axis_err_deg.max)?
            }
            Outcome::Failed { reason } => writeln!(w, "failed,,,,,,\"{}\"", reason.replace('"', "'"))?,
        }
    }
    Ok(())
}

/// The ranking as a table for the terminal.
pub fn table(result: &SearchResult) -> String {
    let mut out = format!(
        "{:>4}  {:<34} {:<40} {:>7} {:>12} {:>10} {:>10}  {}\n",
        "rank", "candidate", "pose (m, deg)", "score", "jerk rad/s^3", "pos mm", "margin rad", "status"
    );
    for r in &result.ranked {
        let pose = PoseText(&r.candidate.pose).to_string();
        let (score, metrics, status) = match &r.outcome {
            Outcome::Feasible { score, metrics } => (format!("{score:.3}"), Some(metrics), "feasible".to_string()),
            Outcome::Infeasible { reason, metrics } => ("-".into(), Some(metrics), format!("infeasible: {reason}")),
            Outcome::Failed { reason } => ("-".into(), None, format!("failed: {reason}")),
        };
        let [jerk, track, margin] = metrics.map_or(["-".into(), "-".into(), "-".into()], |m| {
            let [j, t, g] = terms(m);
            [format!("{j:.1}"), format!("{t:.2e}"), format!("{g:.3}")]
        });
        out += &format!(
            "{:>4}  {:<34} {:<40} {:>7} {:>12} {:>10} {:>10}  {status}\n",
            r.rank, r.candidate.label, pose, score, jerk, track, margin
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grids_and_files_make_candidates() {
        let nominal = crate::config::SAMPLE_POSE;
        let g = grid(&nominal, &[-10.0, 10.0], &[], &[5.0], &[0.0, 3.0]).unwrap();
        assert!(grid(&nominal, &[0.0, f64::NAN], &[], &[], &[]).is_err(), "a NaN offset is refused");
        assert_eq!(g.len(), 4);
        assert!((g[3].pose.x - (nominal.x + 0.01)).abs() < 1e-15 && (g[3].pose.z - (nominal.z + 0.005)).abs() < 1e-15);
        assert!((g[3].pose.yaw - nominal.yaw - 3f64.to_radians()).abs() < 1e-15);
        assert_eq!(g[3].label, "d 10 0 5 mm, dyaw 3 deg");
        let c = parse_candidates("# x y z roll pitch yaw\n0.5 0 0.25 0 0 90\n\n0.45, 0.01, 0.3, 1, 2, 3\n").unwrap();
        assert_eq!(c.len(), 2);
        assert_eq!(c[1].label, "line 4");
        assert!((c[0].pose.yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
        let e = parse_candidates("0.5 0 0.25 0 0 90\n0.5 0 0.25 0 0\n").unwrap_err();
        assert!(e.to_string().starts_with("candidates line 2: pose takes 6 numbers"), "{e}");
    }
}
