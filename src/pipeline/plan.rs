//! The first step of every job: robot + placed part + image -> checked
//! per-frame targets, and the files that describe them.

use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;

use super::cell::{Cell, CellError, CellSummary};
use crate::config::{self, CollisionKeys, FixtureKeys, JobFile, JobFileError, ToolKeys};
use crate::error::{ErrorKind, Kinded};
use crate::memory::shortfall;
use crate::part::{
    FitError, FitReport, Footprint, Mesh, MeshError, PartFrame, PartFrameReport, Pose, Surface, SurfaceModel,
};
use crate::progress::Progress;
use crate::report::{self, OutputError, OutputSet, StageWriter};
use crate::robot::{Chain, Reach, RobotError, Tool, load_chain};
use crate::toolpath::{
    OffPart, OffPartPolicy, Placement, PlacementSpec, PowerRange, ProcessImage, ProcessImageError, Raster, Toolpath,
    ToolpathError, ToolpathSpec,
};

/// Everything that defines a plan.
#[derive(Debug, Clone, serde::Serialize)]
pub struct PlanSettings {
    pub robot: PathBuf,
    /// Chain base link; `None` takes the URDF's root link.
    pub base: Option<String>,
    /// The base link's pose in the world frame.
    pub mount: Pose,
    /// The tip link and the tool on it.
    pub tool: ToolKeys,
    pub part: PathBuf,
    /// How the mesh file's coordinates become the part frame.
    pub part_frame: PartFrame,
    pub surface: SurfaceModel,
    pub fit_tolerance_mm: f64,
    pub pose: Pose,
    pub image: PathBuf,
    /// Where the image lies on the part.
    pub placement: PlacementSpec,
    pub off_part: OffPartPolicy,
    /// Resample the image to this raster; `None` keeps its own size.
    pub raster: Option<Raster>,
    pub power: PowerRange,
    pub invert: bool,
    pub overscan: u32,
    pub dt: f64,
    /// The arm's capsules and what they must keep clear of.
    pub collision: CollisionKeys,
    pub fixtures: Vec<FixtureKeys>,
}

impl PlanSettings {
    /// FR3 + dome + sample image at 1152x912 at the sample pose, no overscan.
    pub fn sample() -> Self {
        Self {
            robot: config::sample_robot(),
            base: None,
            mount: Pose::IDENTITY,
            tool: ToolKeys::default(),
            part: config::sample_part(),
            part_frame: PartFrame::default(),
            surface: SurfaceModel::Smooth,
            fit_tolerance_mm: 0.05,
            pose: config::SAMPLE_POSE,
            image: config::sample_image(),
            placement: PlacementSpec::default(),
            off_part: OffPartPolicy::Error,
            raster: None,
            power: PowerRange::default(),
            invert: false,
            overscan: 0,
            dt: 1.0 / config::SAMPLE_RATE_HZ,
            collision: CollisionKeys::default(),
            fixtures: config::sample_fixtures(),
        }
    }

    /// The plan `job` makes, checked.
    pub fn of(job: &JobFile) -> Result<Self, JobFileError> {
        job.validate()?;
        let [min, max] = job.image.power;
        Ok(Self {
            robot: job.robot.urdf.clone(),
            base: job.robot.base.clone(),
            mount: job.robot.base_pose,
            tool: job.tool.clone(),
            part: job.part.mesh.clone(),
            part_frame: PartFrame { origin: job.part.origin, units: job.part.units, up: job.part.up },
            surface: job.part.surface,
            fit_tolerance_mm: job.part.fit_tolerance_mm,
            pose: job.part.pose,
            image: job.image.file.clone(),
            placement: job.image.placement(),
            off_part: job.image.off_part,
            raster: job.image.raster,
            power: PowerRange { min, max },
            invert: job.image.invert,
            overscan: job.path.overscan,
            dt: 1.0 / job.path.rate,
            collision: job.collision.clone(),
            fixtures: job.fixture.clone(),
        })
    }
}

#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    #[error(transparent)]
    Robot(#[from] RobotError),
    #[error(transparent)]
    Mesh(#[from] MeshError),
    #[error(transparent)]
    Image(#[from] ProcessImageError),
    #[error(transparent)]
    Toolpath(#[from] ToolpathError),
    #[error(
        "{count} of {total} targets are out of the arm's reach (first: frame {frame}, row {row}, column {col}, {distance:.3} m from the shoulder, reach {reach:.3} m); {hint}"
    )]
    Unreachable {
        count: usize,
        total: usize,
        frame: usize,
        row: u32,
        col: i64,
        distance: f64,
        reach: f64,
        hint: String,
    },
    #[error(
        "a {raster} raster with overscan {overscan} is {frames} frames and needs about {need_mib} MiB to plan, but only {available_mib} MiB of memory is available; use a smaller raster (image.raster)"
    )]
    TooLarge { raster: Raster, overscan: u32, frames: usize, need_mib: u64, available_mib: u64 },
    #[error("{off}; {}", match picture {
        Ok(path) => format!("{} shows where", path.display()),
        Err(why) => format!("(no picture of it: {why})"),
    })]
    OffPart { off: Box<OffPart>, picture: Result<PathBuf, String> },
    #[error("part: {0}; use part.surface = \"mesh\" to take targets from the triangles")]
    Fit(#[from] FitError),
    #[error(
        "the smooth surface lies up to {:.4} mm from the mesh (RMS {:.4} mm; worst at vertex ({:.1}, {:.1}, {:.1}) mm of the part frame), above part.fit_tolerance_mm = {tolerance_mm}: the mesh has a crease or step there; raise the tolerance or use part.surface = \"mesh\"",
        fit.max_mm, fit.rms_mm, fit.worst_mm[0], fit.worst_mm[1], fit.worst_mm[2]
    )]
    FitTolerance { fit: SurfaceFit, tolerance_mm: f64 },
    #[error(transparent)]
    Output(#[from] OutputError),
    #[error(transparent)]
    Cell(#[from] CellError),
}

/// A pixel's stretch on the part (see [`Plan::stretch`]).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Stretch {
    pub factor: f64,
    pub row: u32,
    pub column: u32,
    pub direction: &'static str,
}

/// How far the smooth surface lies from the mesh's vertices.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SurfaceFit {
    pub max_mm: f64,
    pub rms_mm: f64,
    /// The vertex farthest from the surface, part frame, mm.
    pub worst_mm: [f64; 3],
    /// Knot spans along x and y.
    pub spans: [usize; 2],
}

impl From<FitReport> for SurfaceFit {
    fn from(r: FitReport) -> Self {
        Self { max_mm: r.max_mm, rms_mm: r.rms_mm, worst_mm: (r.worst.coords * 1e3).into(), spans: r.spans }
    }
}

impl Kinded for PlanError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Robot(_) | Self::Mesh(_) | Self::Image(_) | Self::Cell(_) => ErrorKind::Input,
            Self::Toolpath(ToolpathError::BadPeriod(_)) => ErrorKind::Input,
            Self::Toolpath(_)
            | Self::OffPart { .. }
            | Self::Fit(_)
            | Self::FitTolerance { .. }
            | Self::Unreachable { .. }
            | Self::TooLarge { .. } => ErrorKind::Infeasible,
            Self::Output(_) => ErrorKind::Output,
        }
    }
}

/// Seconds spent per planning step, in order.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Timings(pub Vec<(String, f64)>);

impl Timings {
    fn time<T>(&mut self, step: &str, f: impl FnOnce() -> T) -> T {
        let start = Instant::now();
        let out = f();
        self.0.push((step.to_string(), start.elapsed().as_secs_f64()));
        out
    }
}

/// `f`'s value and the seconds it took.
fn seconds<T>(f: impl FnOnce() -> T) -> (T, f64) {
    let start = Instant::now();
    (f(), start.elapsed().as_secs_f64())
}

/// A checked plan: targets for every frame.
pub struct Plan {
    pub settings: PlanSettings,
    pub chain: Chain,
    pub raster: Raster,
    pub footprint: Footprint,
    /// The mesh's bounding box and the part frame's origin in the file.
    pub part_frame: PartFrameReport,
    /// How far the smooth surface lies from the mesh (`None`: targets from the mesh).
    pub fit: Option<SurfaceFit>,
    pub placement: Placement,
    pub toolpath: Toolpath,
    /// The pixel most stretched by the part's slope (rigid with the part: `reposed` keeps it).
    pub stretch: Option<Stretch>,
    /// The collision world, where clearance is checked.
    pub cell: Option<Cell>,
    pub timings: Timings,
}

/// The plan's tables (targets.npy, and targets.csv with `csv`) and
/// toolpath.png, to be written alongside whatever else a command writes,
/// each recording the time it took for plan.json.
pub struct PlanFiles {
    rows: Vec<f64>,
    csv: bool,
    took: std::sync::Mutex<[f64; 3]>,
}

impl PlanFiles {
    pub fn new(plan: &Plan, csv: bool) -> Self {
        Self { rows: report::target_rows(&plan.toolpath), csv, took: std::sync::Mutex::new([0.0; 3]) }
    }

    pub fn writers<'a>(&'a self, plan: &'a Plan) -> Vec<(&'static str, StageWriter<'a>)> {
        let (rows, columns, took) = (&self.rows, report::TARGET_COLUMNS.len(), &self.took);
        let toolpath = &plan.toolpath;
        let mut files = vec![
            ("targets.npy", timed_writer(took, 0, Box::new(move |w| report::write_npy(w, rows, columns)))),
            (
                "toolpath.png",
                timed_writer(took, 2, Box::new(|w| report::write_png(&report::toolpath_picture(toolpath), w))),
            ),
        ];
        if self.csv {
            files.push(("targets.csv", timed_writer(took, 1, Box::new(move |w| report::write_csv(w, rows)))));
        }
        files
    }
}

/// `write`, recording how long it took in `took[slot]`.
fn timed_writer<'a, const N: usize>(
    took: &'a std::sync::Mutex<[f64; N]>,
    slot: usize,
    write: StageWriter<'a>,
) -> StageWriter<'a> {
    Box::new(move |w| {
        let start = Instant::now();
        let written = write(w);
        took.lock().unwrap_or_else(|e| e.into_inner())[slot] = start.elapsed().as_secs_f64();
        written
    })
}

/// Bytes per frame while planning and writing (toolpath, table, CSV chunks).
const BYTES_PER_FRAME: u64 = 260;

impl Plan {
    pub fn new(settings: PlanSettings, progress: &dyn Progress) -> Result<Self, PlanError> {
        let mut timings = Timings::default();
        let chain = timings
            .time("load_robot", || load_chain(&settings.robot, settings.base.as_deref(), &settings.tool.link))?;
        let chain = Chain { tool: tool_of(&settings.tool), mount: settings.mount.isometry(), ..chain };
        let (surface, part_frame) = timings.time("load_part", || {
            let (mesh, report) = settings.part_frame.apply(Mesh::load(&settings.part)?);
            Surface::new(mesh, &settings.pose, &settings.part).map(|s| (s, report))
        })?;
        let (surface, fit) = match settings.surface {
            SurfaceModel::Mesh => (surface, None),
            SurfaceModel::Smooth => {
                let (surface, fit) = timings.time("fit_surface", || surface.with_fit())?;
                if fit.max_mm > settings.fit_tolerance_mm || fit.max_mm.is_nan() {
                    return Err(PlanError::FitTolerance { fit: fit.into(), tolerance_mm: settings.fit_tolerance_mm });
                }
                (surface, Some(fit.into()))
            }
        };
        let raster = match settings.raster {
            Some(raster) => raster,
            None => ProcessImage::dimensions(&settings.image)?,
        };
        check_memory(raster, settings.overscan)?;
        let image = timings.time("load_image", || {
            ProcessImage::load(&settings.image, settings.raster, settings.power, settings.invert)
        })?;
        let spec = ToolpathSpec { overscan: settings.overscan, dt: settings.dt, off_part: settings.off_part };
        let placement = Placement::new(&settings.placement, &surface.footprint(), image.raster);
        // The toolpath and the collision world share nothing: built at once.
        let ((toolpath, ray_cast_s), (cell, collision_s)) = rayon::join(
            || seconds(|| Toolpath::plan(&image, &surface, &placement, spec, progress)),
            || seconds(|| Cell::new(&settings.collision, &settings.fixtures, &chain, &settings.robot, &surface)),
        );
        timings.0.push(("ray_cast".into(), ray_cast_s));
        let toolpath = toolpath?;
        timings.time("reach_check", || check_reach(&chain, &toolpath))?;
        timings.0.push(("collision_world".into(), collision_s));
        let cell = cell?;
        Ok(Self {
            cell,
            raster: image.raster,
            footprint: surface.footprint(),
            part_frame,
            fit,
            placement,
            settings,
            chain,
            stretch: stretch(&toolpath, &placement),
            toolpath,
            timings,
        })
    }

    /// As [`Plan::new`]; where image pixels miss the part, their picture is
    /// also written into `dir` (beside its job, which it leaves as it was).
    pub fn new_in(settings: PlanSettings, dir: &Path, progress: &dyn Progress) -> Result<Self, PlanError> {
        match Self::new(settings, progress) {
            Err(PlanError::Toolpath(ToolpathError::OffPart(off))) => {
                let picture = write_off_part_picture(&off, dir).map_err(|e| e.to_string());
                Err(PlanError::OffPart { off, picture })
            }
            other => other,
        }
    }

    /// This plan with the part moved to `pose`, without ray casting: the
    /// toolpath is rigid with the part (rays are cast, and overscan frames
    /// extended, in part coordinates, then placed), so moving every target
    /// by new * old^-1 is planning anew, to rounding. The reach is checked again.
    pub fn reposed(&self, pose: Pose) -> Result<Self, PlanError> {
        let mut timings = Timings::default();
        let motion = pose.isometry() * self.settings.pose.isometry().inverse();
        let path = &self.toolpath;
        let toolpath = timings.time("repose", || Toolpath {
            position: path.position.par_iter().map(|p| motion * p).collect(),
            axis: path.axis.par_iter().map(|a| motion.rotation * a).collect(),
            power: path.power.clone(),
            ..*path
        });
        timings.time("reach_check", || check_reach(&self.chain, &toolpath))?;
        Ok(Self {
            settings: PlanSettings { pose, ..self.settings.clone() },
            chain: self.chain.clone(),
            raster: self.raster,
            footprint: self.footprint,
            part_frame: self.part_frame,
            fit: self.fit,
            placement: self.placement,
            toolpath,
            stretch: self.stretch,
            cell: self.cell.as_ref().map(|c| c.reposed(&pose)),
            timings,
        })
    }

    pub fn frames(&self) -> usize {
        self.toolpath.len()
    }

    /// Stages targets.npy, toolpath.png, plan.json and, with `csv`, targets.csv.
    pub fn stage_outputs(&mut self, out: &mut OutputSet, csv: bool) -> Result<(), PlanError> {
        let files = PlanFiles::new(self, csv);
        out.stage_parallel(files.writers(self))?;
        self.stage_summary(out, files)
    }

    /// After `files`' writers ran: records the time each took and stages plan.json.
    pub fn stage_summary(&mut self, out: &mut OutputSet, files: PlanFiles) -> Result<(), PlanError> {
        let took = files.took.into_inner().unwrap_or_else(|e| e.into_inner());
        for (step, seconds) in ["write_npy", "write_csv", "write_png"].into_iter().zip(took) {
            if step != "write_csv" || files.csv {
                self.timings.0.push((step.to_string(), seconds));
            }
        }
        let summary = self.summary();
        out.stage("plan.json", |w| {
            serde_json::to_writer_pretty(&mut *w, &summary)?;
            writeln!(w)
        })?;
        Ok(())
    }

    pub fn summary(&self) -> PlanSummary {
        PlanSummary {
            frames: self.frames(),
            image_frames: self.raster.pixels(),
            raster: self.raster,
            overscan: self.settings.overscan,
            frames_per_row: self.toolpath.map.frames_per_row(),
            dt: self.settings.dt,
            duration_s: self.frames() as f64 * self.settings.dt,
            footprint: self.footprint,
            part_frame: self.part_frame,
            surface: self.settings.surface,
            fit: self.fit,
            placement: self.placement,
            pixel_pitch_m: self.placement.pitch(),
            stretch: self.stretch,
            pose: self.settings.pose,
            robot: self.settings.robot.display().to_string(),
            base: self.chain.base.clone(),
            base_pose: self.settings.mount,
            tool: self.settings.tool.clone(),
            joints: self.chain.joint_names().into_iter().map(String::from).collect(),
            part: self.settings.part.display().to_string(),
            image: self.settings.image.display().to_string(),
            power: self.settings.power,
            invert: self.settings.invert,
            columns: report::TARGET_COLUMNS.to_vec(),
            collision: self.cell.as_ref().map(CellSummary::of),
            timings_s: self.timings.0.iter().cloned().collect(),
        }
    }
}

/// What plan.json records.
#[derive(Debug, serde::Serialize)]
pub struct PlanSummary {
    pub frames: usize,
    pub image_frames: usize,
    pub raster: Raster,
    pub overscan: u32,
    pub frames_per_row: usize,
    pub dt: f64,
    pub duration_s: f64,
    pub footprint: Footprint,
    pub part_frame: PartFrameReport,
    pub surface: SurfaceModel,
    pub fit: Option<SurfaceFit>,
    pub placement: Placement,
    pub pixel_pitch_m: [f64; 2],
    /// The pixel most stretched by the part's slope.
    pub stretch: Option<Stretch>,
    pub pose: Pose,
    pub robot: String,
    pub base: String,
    pub base_pose: Pose,
    pub tool: ToolKeys,
    pub joints: Vec<String>,
    pub part: String,
    pub image: String,
    pub power: PowerRange,
    pub invert: bool,
    pub columns: Vec<&'static str>,
    /// The collision world (`None`: clearance off).
    pub collision: Option<CellSummary>,
    pub timings_s: std::collections::BTreeMap<String, f64>,
}

/// The largest stretch of a pixel on the part: its distance on the
/// surface to the next pixel along its row or down its column over the
/// pitch in the image's plane (1 on a flat part; above 1 on slopes).
fn stretch(toolpath: &Toolpath, placement: &Placement) -> Option<Stretch> {
    let map = &toolpath.map;
    let p = &toolpath.position;
    let [along, down] = placement.pitch();
    let mut worst: Option<Stretch> = None;
    for row in 0..map.height {
        for col in 0..map.width {
            let here = p[map.frame(row, col)];
            let steps = [
                (col + 1 < map.width).then(|| ((p[map.frame(row, col + 1)] - here).norm() / along, "along the row")),
                (row + 1 < map.height).then(|| ((p[map.frame(row + 1, col)] - here).norm() / down, "down the column")),
            ];
            for (factor, direction) in steps.into_iter().flatten() {
                if worst.as_ref().is_none_or(|w| factor > w.factor) {
                    worst = Some(Stretch { factor, row: row as u32, column: col as u32, direction });
                }
            }
        }
    }
    worst
}

/// The picture of the pixels off the part, written after a failed plan.
pub const OFF_PART_PICTURE: &str = "toolpath_off_part.png";

fn write_off_part_picture(off: &OffPart, dir: &Path) -> Result<PathBuf, OutputError> {
    let mut out = OutputSet::new(dir)?;
    let picture = report::off_part_picture(&off.view);
    out.stage(OFF_PART_PICTURE, |w| report::write_png(&picture, w))?;
    Ok(out.commit()?.remove(0))
}

/// The tool as the kinematics take it (the job checked the axis is nonzero).
fn tool_of(keys: &ToolKeys) -> Tool {
    let [x, y, z] = keys.axis;
    Tool {
        offset: keys.offset.isometry(),
        axis: nalgebra::Unit::new_normalize(nalgebra::Vector3::new(x, y, z)),
        standoff: keys.standoff,
    }
}

fn check_memory(raster: Raster, overscan: u32) -> Result<(), PlanError> {
    let frames = raster.height as usize * (raster.width as usize + 2 * overscan as usize);
    match shortfall(frames as u64 * BYTES_PER_FRAME) {
        Some((need_mib, available_mib)) => {
            Err(PlanError::TooLarge { raster, overscan, frames, need_mib, available_mib })
        }
        None => Ok(()),
    }
}

fn check_reach(chain: &Chain, path: &Toolpath) -> Result<(), PlanError> {
    let reach = Reach::of(chain);
    let mut count = 0;
    let mut first = None;
    for i in 0..path.len() {
        if let Some(v) = reach.violation(&path.position[i], &path.axis[i]) {
            count += 1;
            first.get_or_insert((i, v));
        }
    }
    match first {
        None => Ok(()),
        Some((frame, (distance, reach))) => {
            let (row, col) = path.map.cell(frame);
            let hint = if path.map.in_image(frame) {
                "move the part closer (part.pose)".to_string()
            } else {
                // Overscan runs on at the pixel pitch: at a coarse raster it reaches far beyond the part.
                let beyond = if col < 0 { -col } else { col - path.map.width as i64 + 1 };
                format!(
                    "it is a turnaround frame {beyond} pixels beyond the row end: lower path.overscan, use a finer raster (image.raster) or move the part closer (part.pose)"
                )
            };
            Err(PlanError::Unreachable { count, total: path.len(), frame, row, col, distance, reach, hint })
        }
    }
}
