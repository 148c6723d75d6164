//! The outputs step: what a job leaves in its output folder (the plan's
//! files, the joints, the programs, the pictures, report.json and the job
//! itself), staged into one [`OutputSet`] and renamed into place together.

use std::path::PathBuf;
use std::time::Instant;

use image::RgbImage;

use super::plan::{Plan, PlanError, PlanFiles};
use super::report::Report;
use super::run::{RunError, RunOutput, RunSettings};
use super::solve::Solution;
use crate::config::JobFile;
use crate::diff::Samples;
use crate::progress::Progress;
use crate::report::maps::{self, LogScale, Panel};
use crate::report::metrics::Derivatives;
use crate::report::plot::{self, Axes, Series};
use crate::report::program::{frame_excitation, write_program_csv, write_program_npy, write_sampled_npy};
use crate::report::{OutputSet, StageWriter, write_joints_csv, write_npy, write_png};
use crate::retime::{Program, Sampling};

/// Writes what `run` leaves: the job as job.toml (whose output folder is
/// `out`'s, so that `engrave run DIR/job.toml` makes the same files; when
/// that is the job file being run, it stays as it is), the
/// programs and pictures, the joints, report.json and the plan's files.
/// `report` is completed with the run's figures and the time the files took.
pub fn write_run(
    mut out: OutputSet,
    job: &JobFile,
    plan: &mut Plan,
    settings: &RunSettings,
    run: &RunOutput,
    mut report: Report,
    progress: &dyn Progress,
) -> Result<Vec<PathBuf>, RunError> {
    progress.start("writing programs and pictures", 0);
    let files = Instant::now();
    let dir = out.dir().to_path_buf();
    // A job run from its own output folder (`engrave run OUT/job.toml`) keeps its file.
    if !out.is_input("job.toml") {
        out.stage("job.toml", |w| w.write_all(job.to_toml(&dir).as_bytes()))?;
    }
    // Every file that depends on nothing else at once: programs, pictures, joints, the plan's tables.
    let program = ProgramFiles::new(plan, run, settings.csv_1khz)?;
    let plan_files = PlanFiles::new(plan, settings.csv_tables);
    let mut writers = program.writers(plan, run);
    writers.extend(solution_writers(plan, &run.solution, settings.csv_tables));
    writers.extend(plan_files.writers(plan));
    out.stage_parallel(writers)?;
    drop(program);
    if let Some(baseline) = &run.baseline {
        let picture = compare_picture(plan, &run.solution, baseline);
        out.stage("compare_excitation.png", |w| write_png(&picture, w))?;
        let picture = reversal_picture(plan, &run.solution, baseline);
        out.stage("reversal.png", |w| write_png(&picture, w))?;
    }
    plan.stage_summary(&mut out, plan_files)?;
    report.add_run(run, settings, files.elapsed().as_secs_f64(), out.write_seconds());
    stage_report(&mut out, &report)?;
    progress.finish();
    Ok(out.commit().map_err(PlanError::from)?)
}

/// Writes what `solve` leaves: the joints, report.json and the plan's files
/// (the tables also as CSV with `csv_tables`), beside what `out` already holds.
pub fn write_solve(
    mut out: OutputSet,
    plan: &mut Plan,
    solution: &Solution,
    report: &Report,
    csv_tables: bool,
) -> Result<Vec<PathBuf>, RunError> {
    let plan_files = PlanFiles::new(plan, csv_tables);
    let mut writers = solution_writers(plan, solution, csv_tables);
    writers.extend(plan_files.writers(plan));
    out.stage_parallel(writers)?;
    plan.stage_summary(&mut out, plan_files)?;
    stage_report(&mut out, report)?;
    Ok(out.commit().map_err(PlanError::from)?)
}

/// joints.npy, joints.csv with `csv` and, where clearance is checked, clearance.png.
fn solution_writers<'a>(plan: &'a Plan, solution: &'a Solution, csv: bool) -> Vec<(&'static str, StageWriter<'a>)> {
    let (n, names, dt) = (solution.dofs, plan.chain.joint_names(), plan.settings.dt);
    let mut files: Vec<(&str, StageWriter)> = vec![("joints.npy", Box::new(move |w| write_npy(w, &solution.q, n)))];
    if csv {
        files.push(("joints.csv", Box::new(move |w| write_joints_csv(w, &names, &solution.q, dt))));
    }
    if let Some(c) = &solution.verdict.clearance {
        let map = &plan.toolpath.map;
        files.push(("clearance.png", Box::new(move |w| write_png(&c.picture(map), w))));
    }
    files
}

fn stage_report(out: &mut OutputSet, report: &Report) -> Result<(), RunError> {
    out.stage("report.json", |w| {
        serde_json::to_writer_pretty(&mut *w, report)?;
        writeln!(w)
    })?;
    Ok(())
}

/// What a run's programs and pictures are made from: the 1 kHz sampling of
/// the time scaling (held only for its CSV) and each frame's peak
/// acceleration and jerk.
struct ProgramFiles<'a> {
    fast: Sampling<'a>,
    fast_csv: Option<Program>,
    acc: Vec<f64>,
    jerk: Vec<f64>,
    feed: String,
}

/// The rate of program_1khz, Hz.
const FAST_RATE: f64 = 1000.0;

impl<'a> ProgramFiles<'a> {
    fn new(plan: &Plan, run: &'a RunOutput, csv_1khz: bool) -> Result<Self, RunError> {
        let fast = run.scaling.sampling(FAST_RATE)?;
        let fast_csv = if csv_1khz { Some(run.scaling.sample(FAST_RATE)?) } else { None };
        let (acc, jerk) = frame_excitation(&run.program, plan.toolpath.len());
        let feed = format!("{:.1} mm/s", run.nominal_feed_mm_s * run.retime.feed);
        Ok(Self { fast, fast_csv, acc, jerk, feed })
    }

    /// The programs (the 1 kHz stream also as CSV with `csv_1khz`) and the excitation maps.
    fn writers<'b>(&'b self, plan: &'b Plan, run: &'b RunOutput) -> Vec<(&'static str, StageWriter<'b>)> {
        let names = plan.chain.joint_names();
        let excitation = move |values: &[f64], what: &str, units: &str| {
            let panel = [Panel { name: "joint solve, retimed program", values }];
            let title = format!("{what} at each pixel's frame ({units}), feed {}", self.feed);
            maps::excitation_map(&plan.toolpath.map, &panel, LogScale::spanning(&panel), &title, units)
        };
        let (program, fast) = (&run.program, &self.fast);
        let mut files: Vec<(&str, StageWriter)> = vec![
            ("program.npy", Box::new(move |w| write_program_npy(w, program))),
            ("program_1khz.npy", Box::new(move |w| write_sampled_npy(w, fast))),
            ("excitation.png", Box::new(move |w| write_png(&excitation(&self.jerk, "peak joint jerk", "rad/s^3"), w))),
            (
                "acceleration.png",
                Box::new(move |w| write_png(&excitation(&self.acc, "peak joint acceleration", "rad/s^2"), w)),
            ),
        ];
        if let Some(fast) = &self.fast_csv {
            let names = names.clone();
            files.push(("program_1khz.csv", Box::new(move |w| write_program_csv(w, &names, fast))));
        }
        files.push(("program.csv", Box::new(move |w| write_program_csv(w, &names, program))));
        files
    }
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
    maps::excitation_map(&plan.toolpath.map, &panels, LogScale::spanning(&panels), title, "rad/s^3")
}

/// Joint accelerations through the serpentine reversal after the middle row.
pub fn reversal_picture(plan: &Plan, solution: &Solution, baseline: &Solution) -> RgbImage {
    let dt = plan.settings.dt;
    let n = solution.dofs;
    let per_row = plan.toolpath.map.frames_per_row();
    let row = (plan.raster.height as usize / 2).min(plan.raster.height.saturating_sub(2) as usize);
    let overscan = plan.settings.overscan as usize;
    // From 40 pixels before the row's end to 40 after the next row's start.
    let end = (row + 1) * per_row;
    let first = end.saturating_sub(overscan + 40).max(1);
    let last = (end + overscan + 40).min(plan.toolpath.len() - 1);
    let t: Vec<f64> = (first..last).map(|f| (f - first) as f64 * dt).collect();
    let acc = |q: &[f64], j: usize| -> Vec<f64> {
        let q = Samples::new(q, n);
        (first..last).map(|f| q.second(f - 1, j) / (dt * dt)).collect()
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

/// The chain's base, joint origins, tip, TCP and working point at `q`
/// (world frame, m): the robot and its tool drawn as one line strip.
pub fn link_points(chain: &crate::robot::Chain, q: &[f64]) -> Vec<[f32; 3]> {
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};
    let point = |t: &Isometry3<f64>| t.translation.vector.map(|v| v as f32).into();
    let mut t = chain.mount;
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
    for step in [chain.tip_offset, chain.tool.offset, chain.tool.working_frame()] {
        t *= step;
        points.push(point(&t));
    }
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
