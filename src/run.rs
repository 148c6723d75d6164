//! `engrave run`, the main job: plan, solve (GPU when present), retime to
//! the arm's rate limits, and everything the CAM engineer takes away: the
//! timed joint programs, the report and the excitation pictures.

use std::time::Instant;

use image::RgbImage;

use crate::job::{self, Backend, JobError, Solution, SolveSettings};
use crate::plan::{Plan, PlanError};
use crate::progress::Progress;
use crate::report::maps::{self, LogScale, Panel, RasterCells};
use crate::report::metrics::Derivatives;
use crate::report::plot::{self, Axes, Series};
use crate::report::program::{frame_excitation, program_rows, write_program_csv};
use crate::report::{OutputError, OutputSet, write_npy, write_png};
use crate::retime::{self, JointRateLimits, Program, RetimeError, RetimeInput, RetimeReport, TimeScaling};
use crate::toolpath::FrameKind;

#[derive(Debug, Clone)]
pub struct RunSettings {
    pub solve: SolveSettings,
    /// Feed inside the image, mm/s; `None`: the nominal pace (pixel pitch x frame rate).
    pub feed_mm_s: Option<f64>,
    pub dynamic_power: bool,
    /// Also solve the per-frame baseline, for the comparison pictures.
    pub compare: bool,
    /// Program sample rate, Hz.
    pub rate: f64,
    /// Write a rerun recording here (builds with the `rerun` feature).
    pub rerun: Option<std::path::PathBuf>,
    /// Derating of the URDF's rate limits for the retiming.
    pub limits: LimitScale,
}

/// Fractions of each joint's URDF velocity, acceleration and jerk limits
/// that the retimed program may use (1: the full limits).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LimitScale {
    pub velocity_scale: f64,
    pub acceleration_scale: f64,
    pub jerk_scale: f64,
}

impl Default for LimitScale {
    fn default() -> Self {
        Self { velocity_scale: 1.0, acceleration_scale: 1.0, jerk_scale: 1.0 }
    }
}

impl LimitScale {
    pub fn apply(&self, mut limits: JointRateLimits) -> JointRateLimits {
        for (values, scale) in [
            (&mut limits.velocity, self.velocity_scale),
            (&mut limits.acceleration, self.acceleration_scale),
            (&mut limits.jerk, self.jerk_scale),
        ] {
            values.iter_mut().for_each(|v| *v *= scale);
        }
        limits
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Job(#[from] JobError),
    #[error("retiming: {0}")]
    Retime(#[from] RetimeError),
    #[error("--feed {0} mm/s: the feed must be a positive number of mm/s")]
    Feed(f64),
    #[error(
        "--rerun: this engrave was built without rerun support; build it with `cargo build --release --features rerun`"
    )]
    NoRerun,
    #[cfg(feature = "rerun")]
    #[error(transparent)]
    Recording(#[from] crate::report::recording::RecordingError),
    #[error("writing the rerun recording {path}: {error}")]
    RecordingFile { path: std::path::PathBuf, error: std::io::Error },
    #[error(transparent)]
    Output(#[from] OutputError),
    #[error(transparent)]
    Plan(#[from] PlanError),
}

/// Everything a run produced.
pub struct RunOutput {
    pub solution: Solution,
    pub baseline: Option<Solution>,
    pub scaling: TimeScaling,
    pub program: Program,
    pub retime: RetimeReport,
    /// Nominal feed (one pixel per frame period), mm/s.
    pub nominal_feed_mm_s: f64,
    pub time_retime_s: f64,
}

/// Image pixel pitch along the rows, mm.
fn pitch_mm(plan: &Plan) -> f64 {
    1e3 * plan.footprint.width() / plan.raster.width as f64
}

/// Solves and retimes a plan.
pub fn run(plan: &Plan, settings: &RunSettings, progress: &dyn Progress) -> Result<RunOutput, RunError> {
    check(plan, settings)?;
    let solution = job::solve_plan(plan, &settings.solve, progress)?;
    finish(plan, settings, solution, progress)
}

/// Refuses settings that would fail only after the solve.
fn check(plan: &Plan, settings: &RunSettings) -> Result<f64, RunError> {
    let nominal = pitch_mm(plan) / plan.settings.dt;
    let feed_mm_s = settings.feed_mm_s.unwrap_or(nominal);
    if !(feed_mm_s.is_finite() && feed_mm_s > 0.0) {
        return Err(RunError::Feed(feed_mm_s));
    }
    if settings.rerun.is_some() && !cfg!(feature = "rerun") {
        return Err(RunError::NoRerun);
    }
    Ok(feed_mm_s)
}

/// The rest of a run for a solution of `plan` (e.g. a warm re-solve): the
/// per-frame baseline when `settings.compare` asks for it, and the retiming.
pub fn finish(
    plan: &Plan,
    settings: &RunSettings,
    solution: Solution,
    progress: &dyn Progress,
) -> Result<RunOutput, RunError> {
    let feed_mm_s = check(plan, settings)?;
    let nominal = pitch_mm(plan) / plan.settings.dt;
    let baseline = if settings.compare {
        let s = SolveSettings { backend: Backend::Perframe, ..settings.solve.clone() };
        Some(job::solve_plan(plan, &s, progress)?)
    } else {
        None
    };
    progress.start("retiming", 0);
    let start = Instant::now();
    let limits = settings.limits.apply(limits(plan));
    let in_image: Vec<bool> = plan.toolpath.kind.iter().map(|k| *k == FrameKind::Pixel).collect();
    let input = RetimeInput {
        q: &solution.q,
        dofs: solution.dofs,
        dt: plan.settings.dt,
        in_image: &in_image,
        power: &plan.toolpath.power,
        limits: &limits,
        feed: feed_mm_s / nominal,
        dynamic_power: settings.dynamic_power,
    };
    let (scaling, program, retime) = retime::retime(&input, settings.rate)?;
    progress.finish();
    Ok(RunOutput {
        solution,
        baseline,
        scaling,
        program,
        retime,
        nominal_feed_mm_s: nominal,
        time_retime_s: start.elapsed().as_secs_f64(),
    })
}

/// The chain's velocity, acceleration and jerk limits.
pub fn limits(plan: &Plan) -> JointRateLimits {
    let j = &plan.chain.joints;
    JointRateLimits {
        velocity: j.iter().map(|j| j.limits.velocity).collect(),
        acceleration: j.iter().map(|j| j.limits.acceleration).collect(),
        jerk: j.iter().map(|j| j.limits.jerk).collect(),
    }
}

fn cells(plan: &Plan) -> RasterCells<'_> {
    RasterCells {
        width: plan.raster.width,
        height: plan.raster.height,
        overscan: plan.settings.overscan,
        row: &plan.toolpath.row,
        col: &plan.toolpath.col,
    }
}

/// Stages the programs and pictures of a run (the caller adds the report
/// and the plan's files, and commits).
pub fn stage_outputs(out: &mut OutputSet, plan: &Plan, run: &RunOutput) -> Result<(), RunError> {
    let names = plan.chain.joint_names();
    let program = &run.program;
    out.stage("program.csv", |w| write_program_csv(w, &names, program))?;
    out.stage("program.npy", |w| write_npy(w, &program_rows(program), program.dofs + 2))?;
    let fast = run.scaling.sample(1000.0)?;
    out.stage("program_1khz.csv", |w| write_program_csv(w, &names, &fast))?;
    drop(fast);

    let frames = plan.toolpath.len();
    let (acc, jerk) = frame_excitation(program, frames);
    let c = cells(plan);
    let feed = format!("{:.1} mm/s", run.nominal_feed_mm_s * run.retime.feed);
    for (name, values, what, units) in [
        ("excitation.png", &jerk, "peak joint jerk", "rad/s^3"),
        ("acceleration.png", &acc, "peak joint acceleration", "rad/s^2"),
    ] {
        let panel = [Panel { name: "joint solve, retimed program", values }];
        let title = format!("{what} at each pixel's frame ({units}), feed {feed}");
        let picture = maps::excitation_map(&c, &panel, LogScale::spanning(&panel), &title, units);
        out.stage(name, |w| write_png(&picture, w))?;
    }
    if let Some(baseline) = &run.baseline {
        let picture = compare_picture(plan, &run.solution, baseline);
        out.stage("compare_excitation.png", |w| write_png(&picture, w))?;
        let picture = reversal_picture(plan, &run.solution, baseline);
        out.stage("reversal.png", |w| write_png(&picture, w))?;
    }
    Ok(())
}

/// Joint solve and baseline, both at the nominal pace (finite differences
/// at the frame period, no retiming), on one colour scale.
pub fn compare_picture(plan: &Plan, solution: &Solution, baseline: &Solution) -> RgbImage {
    let dt = plan.settings.dt;
    let ours = Derivatives::of(&solution.q, solution.dofs, dt).qddd;
    let theirs = Derivatives::of(&baseline.q, baseline.dofs, dt).qddd;
    let panels = [
        Panel { name: "whole-trajectory joint solve", values: &ours },
        Panel { name: "per-frame IK baseline (16 iterations per frame)", values: &theirs },
    ];
    let title = "peak joint jerk at each pixel's frame, nominal pace (rad/s^3)";
    maps::excitation_map(&cells(plan), &panels, LogScale::spanning(&panels), title, "rad/s^3")
}

/// Joint accelerations through the serpentine reversal after the middle row.
pub fn reversal_picture(plan: &Plan, solution: &Solution, baseline: &Solution) -> RgbImage {
    let dt = plan.settings.dt;
    let n = solution.dofs;
    let per_row = plan.toolpath.frames_per_row;
    let row = (plan.raster.height as usize / 2).min(plan.raster.height.saturating_sub(2) as usize);
    let overscan = plan.settings.overscan as usize;
    // From 40 pixels before the row's end to 40 after the next row's start.
    let end = (row + 1) * per_row;
    let first = end.saturating_sub(overscan + 40).max(1);
    let last = (end + overscan + 40).min(plan.toolpath.len() - 1);
    let t: Vec<f64> = (first..last).map(|f| (f - first) as f64 * dt).collect();
    let acc = |q: &[f64], j: usize| -> Vec<f64> {
        (first..last).map(|f| (q[(f + 1) * n + j] - 2.0 * q[f * n + j] + q[(f - 1) * n + j]) / (dt * dt)).collect()
    };
    let ours: Vec<Vec<f64>> = (0..n).map(|j| acc(&solution.q, j)).collect();
    let theirs: Vec<Vec<f64>> = (0..n).map(|j| acc(&baseline.q, j)).collect();
    let names = plan.chain.joint_names();
    let range = plot::data_range(ours.iter().chain(&theirs).flatten());
    let mut picture = RgbImage::from_pixel(1400, 1200, image::Rgb([255, 255, 255]));
    for (panel, (name, curves)) in
        [("whole-trajectory joint solve", &ours), ("per-frame IK baseline", &theirs)].into_iter().enumerate()
    {
        let series: Vec<Series> = curves
            .iter()
            .enumerate()
            .map(|(j, y)| Series { name: names[j].to_string(), x: &t, y, color: plot::palette(j), dashed: false })
            .collect();
        let heading = format!("{name}: reversal after row {row}");
        let axes = Axes {
            title: &heading,
            x_label: "time from 40 pixels before the row end (s)",
            y_label: "joint acceleration (rad/s^2) at the nominal pace, same scale in both plots",
            y_range: Some(range),
        };
        image::imageops::replace(&mut picture, &plot::line_plot(&axes, &series, 1400, 600), 0, 600 * panel as i64);
    }
    picture
}

/// The chain's joint origins and tool point at `q` (base frame, m): the
/// robot drawn as one line strip.
pub fn link_points(chain: &crate::robot::Chain, q: &[f64]) -> Vec<[f32; 3]> {
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};
    let point = |t: &Isometry3<f64>| t.translation.vector.map(|v| v as f32).into();
    let mut t = Isometry3::identity();
    let mut points = vec![point(&t)];
    for (joint, &qj) in chain.joints.iter().zip(q) {
        t *= joint.origin;
        points.push(point(&t));
        t *= match joint.kind {
            crate::robot::JointKind::Revolute => {
                Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_axis_angle(&joint.axis, qj))
            }
            crate::robot::JointKind::Prismatic => {
                Isometry3::from_parts(Translation3::from(joint.axis.into_inner() * qj), UnitQuaternion::identity())
            }
        };
    }
    t *= chain.tip_offset;
    points.push(point(&t));
    points
}

/// Writes the run's rerun recording to `path` (atomically: a temporary file renamed into place).
#[cfg(feature = "rerun")]
pub fn write_recording(path: &std::path::Path, plan: &Plan, run: &RunOutput) -> Result<(), RunError> {
    use crate::report::recording::{Scene, recording};
    let mesh = crate::part::Mesh::load(&plan.settings.part).map_err(PlanError::from)?;
    let pose = plan.settings.pose.isometry();
    let f32s = |p: &nalgebra::Point3<f64>| -> [f32; 3] { p.coords.map(|v| v as f32).into() };
    let (_, jerk) = frame_excitation(&run.program, plan.toolpath.len());
    let links = |q: &[f64]| link_points(&plan.chain, q);
    let scene = Scene {
        vertices: mesh.vertices.iter().map(|v| f32s(&(pose * v))).collect(),
        triangles: mesh.triangles.clone(),
        path: plan.toolpath.position.iter().map(f32s).collect(),
        path_jerk: &jerk,
        joints: plan.chain.joint_names(),
        program: &run.program,
        links: &links,
    };
    let bytes = recording(&scene)?;
    let failed = |error| RunError::RecordingFile { path: path.to_path_buf(), error };
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(std::path::Path::new("."));
    std::fs::create_dir_all(dir).map_err(failed)?;
    let mut tmp = tempfile::NamedTempFile::new_in(dir).map_err(failed)?;
    std::io::Write::write_all(&mut tmp, &bytes).map_err(failed)?;
    // The same permissions as every other output (tempfile creates 0600).
    tmp.as_file().set_permissions(std::os::unix::fs::PermissionsExt::from_mode(0o644)).map_err(failed)?;
    tmp.persist(path).map_err(|e| failed(e.error))?;
    Ok(())
}
