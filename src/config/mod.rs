//! The job schema: every setting of a job as plain data, read from TOML,
//! so that a job can be kept, edited and re-run. [`JobDocument`] reads a
//! file (keys it leaves out keep the built-in sample's values), takes
//! `--set KEY=VALUE` and flag overrides, and yields a checked [`JobFile`].
//! Nothing here runs anything: the pipeline turns a job into work, and
//! picks the device when the job runs.

mod collision;
mod de;
mod document;
mod sample;
mod text;

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::part::{PartOrigin, Pose, SurfaceModel, Units, UpAxis};
use crate::problem::{WeightError, Weights};
use crate::retime::LimitSettings;
use crate::solve::{Backend, DeviceChoice, LmRule, LmSettings, PcgSettings, Precision};
use crate::toolpath::{ImageSize, OffPartPolicy, PlacementSpec, PowerRange, Raster};

pub use collision::{CapsuleKeys, CollisionKeys, CollisionMode, FixtureKeys, FixtureKind, sample_fixtures};
pub use document::{JobDocument, JobFileError, Origin};
pub use sample::{
    SAMPLE_OUTPUT_DIR, SAMPLE_OVERSCAN, SAMPLE_POSE, SAMPLE_RATE_HZ, SAMPLE_TIP, sample_image, sample_part,
    sample_path, sample_robot,
};

/// spike on the GPU: superblocks per first-level segment, at most.
pub const DEFAULT_SEGMENT_LENGTH: usize = 16;
/// Levenberg-Marquardt iterations, at most (the sample converges in 2-10;
/// every iteration is recorded, per trajectory, on the device too).
pub const MAX_ITERATIONS: usize = 10_000;

/// A solve stops once an accepted step lowers the cost by less than this
/// fraction (iterations past it change the tracking by nothing measurable).
pub const DEFAULT_TOLERANCE: f64 = 1e-4;
/// The damping of a converged solve's first step. The initialization is
/// close (per-frame IK at keyframes), so nearly Gauss-Newton steps fit from
/// the start; the reference paper's 1e-4 (the benchmark protocol) spends
/// the first iterations bringing the damping down (the sample without the
/// clamp: 2 iterations instead of 4).
pub const DEFAULT_DAMPING: f64 = 1e-6;
/// spike on the GPU: superblocks per segment at the deeper levels.
pub const DEFAULT_DEEP_SEGMENT_LENGTH: usize = 4;

/// A whole job. `Default` is the built-in sample (what `engrave run` does
/// with no arguments). Angles are radians, lengths metres, as on the command line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct JobFile {
    pub robot: RobotKeys,
    pub tool: ToolKeys,
    pub part: PartKeys,
    pub image: ImageKeys,
    pub path: PathKeys,
    pub process: ProcessKeys,
    pub weights: Weights,
    pub limits: LimitSettings,
    pub tolerance: ToleranceKeys,
    pub solver: SolverKeys,
    pub output: OutputKeys,
    pub collision: CollisionKeys,
    /// The cell's objects (`[[fixture]]`); the sample has a clamp.
    pub fixture: Vec<FixtureKeys>,
}

impl Default for JobFile {
    fn default() -> Self {
        Self {
            robot: RobotKeys::default(),
            tool: ToolKeys::default(),
            part: PartKeys::default(),
            image: ImageKeys::default(),
            path: PathKeys::default(),
            process: ProcessKeys::default(),
            weights: Weights::default(),
            limits: LimitSettings::default(),
            tolerance: ToleranceKeys::default(),
            solver: SolverKeys::default(),
            output: OutputKeys::default(),
            collision: CollisionKeys::default(),
            fixture: sample_fixtures(),
        }
    }
}

/// `[robot]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotKeys {
    pub urdf: PathBuf,
    /// `None`: the URDF's root link.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub base: Option<String>,
    /// The base link's pose in the world (cell) frame.
    pub base_pose: Pose,
}

/// `[tool]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ToolKeys {
    /// The chain's tip link, which carries the tool.
    pub link: String,
    /// The tool centre point in the tip link's frame.
    pub offset: Pose,
    /// The tool axis in the TCP frame, pointing at the work.
    pub axis: [f64; 3],
    /// Metres from the TCP to the surface along the axis.
    pub standoff: f64,
}

/// `[tolerance]`: what counts as a program that does what was asked.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ToleranceKeys {
    /// Tool position error allowed at an image pixel, mm.
    pub position_mm: f64,
    /// Tool axis error allowed at an image pixel, degrees.
    pub axis_deg: f64,
    /// A program outside tolerance fails the job (exit 4) instead of being marked.
    pub strict: bool,
}

/// `[part]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PartKeys {
    pub mesh: PathBuf,
    /// The length unit of the mesh file.
    pub units: Units,
    /// The mesh axis that points up, away from the surface to engrave.
    pub up: UpAxis,
    /// Where the part frame's origin sits on the mesh (before the pose).
    pub origin: PartOrigin,
    pub pose: Pose,
    /// Targets from the smooth surface fitted to the mesh, or from its triangles.
    pub surface: SurfaceModel,
    /// The smooth surface may lie this far from a mesh vertex, mm.
    pub fit_tolerance_mm: f64,
}

/// `[image]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImageKeys {
    pub file: PathBuf,
    /// `None`: the image's own size.
    #[serde(with = "raster_text", skip_serializing_if = "Option::is_none")]
    pub raster: Option<Raster>,
    /// [min, max].
    pub power: [f64; 2],
    pub invert: bool,
    /// Width and height on the part, mm; `None`: the part's whole footprint.
    #[serde(with = "image_size_text", skip_serializing_if = "Option::is_none")]
    pub size: Option<ImageSize>,
    /// Part-frame (x, y) of the image centre, mm; `None`: the footprint centre.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub center: Option<[f64; 2]>,
    /// Turn about the projection axis, degrees.
    pub rotation: f64,
    /// Whether white pixels may lie off the part.
    pub off_part: OffPartPolicy,
}

/// `[path]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PathKeys {
    pub overscan: u32,
    /// Frames per second (one frame per pixel), and the programs' sample rate.
    pub rate: f64,
}

/// `[process]`
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ProcessKeys {
    /// `None`: the nominal pace, one pixel per frame.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub feed_mm_s: Option<f64>,
    pub dynamic_power: bool,
}

/// `[solver]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SolverKeys {
    /// `None`: spike on the GPU, direct on the CPU.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub backend: Option<Backend>,
    pub device: DeviceChoice,
    pub iterations: usize,
    /// Stop once an accepted step lowers the cost by less than this
    /// fraction; 0: every iteration (the benchmark protocol).
    pub tolerance: f64,
    /// Try a rejected LM step at 1/2, 1/4 and 1/8 of its length before the
    /// damping grows; false: the reference paper's LM (the benchmark protocol).
    pub backtrack: bool,
    /// LM damping (relative to diag(H)) before the first iteration; `bench`
    /// without a tolerance uses the reference paper's 1e-4.
    pub damping: f64,
    pub segment_length: usize,
    pub deep_segment_length: usize,
    pub cg_steps: usize,
    pub cg_tolerance: f64,
    /// spike on the CPU; `None`: 4 per thread, interiors of at least 8 superblocks.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub partitions: Option<usize>,
    pub precision: Precision,
    /// Worker threads; `None`: one per core.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub threads: Option<usize>,
}

/// `[output]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OutputKeys {
    pub dir: PathBuf,
    pub compare: bool,
    /// Also write the 1 kHz stream as CSV (program_1khz.npy is always written).
    pub csv_1khz: bool,
    /// Also write joints.csv and targets.csv (joints.npy and targets.npy are always written).
    pub csv_tables: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rerun: Option<PathBuf>,
}

impl Default for RobotKeys {
    fn default() -> Self {
        Self { urdf: sample_robot(), base: None, base_pose: Pose::IDENTITY }
    }
}

impl Default for ToolKeys {
    /// The FR3 sample's `tool` link: the engraving head's tip, touching the surface.
    fn default() -> Self {
        Self { link: SAMPLE_TIP.into(), offset: Pose::IDENTITY, axis: [0.0, 0.0, 1.0], standoff: 0.0 }
    }
}

impl Default for ToleranceKeys {
    fn default() -> Self {
        Self { position_mm: 0.1, axis_deg: 1.0, strict: false }
    }
}

impl Default for PartKeys {
    fn default() -> Self {
        Self {
            mesh: sample_part(),
            units: Units::M,
            up: UpAxis::PlusZ,
            origin: PartOrigin::Mesh,
            pose: SAMPLE_POSE,
            surface: SurfaceModel::Smooth,
            fit_tolerance_mm: 0.05,
        }
    }
}

impl Default for ImageKeys {
    fn default() -> Self {
        let power = PowerRange::default();
        Self {
            file: sample_image(),
            raster: None,
            power: [power.min, power.max],
            invert: false,
            size: None,
            center: None,
            rotation: 0.0,
            off_part: OffPartPolicy::Error,
        }
    }
}

impl Default for PathKeys {
    fn default() -> Self {
        Self { overscan: SAMPLE_OVERSCAN, rate: SAMPLE_RATE_HZ }
    }
}

impl Default for SolverKeys {
    fn default() -> Self {
        let pcg = PcgSettings::default();
        Self {
            backend: None,
            device: DeviceChoice::Auto,
            iterations: LmSettings::default().iterations,
            tolerance: DEFAULT_TOLERANCE,
            backtrack: true,
            damping: DEFAULT_DAMPING,
            segment_length: DEFAULT_SEGMENT_LENGTH,
            deep_segment_length: DEFAULT_DEEP_SEGMENT_LENGTH,
            cg_steps: pcg.max_iterations,
            cg_tolerance: pcg.tolerance,
            partitions: None,
            precision: Precision::F64,
            threads: None,
        }
    }
}

impl Default for OutputKeys {
    fn default() -> Self {
        Self { dir: SAMPLE_OUTPUT_DIR.into(), compare: false, csv_1khz: false, csv_tables: false, rerun: None }
    }
}

impl JobFile {
    /// Checks every value against its allowed range (types were checked when it was read).
    pub fn validate(&self) -> Result<(), JobFileError> {
        let units = [("x", "m"), ("y", "m"), ("z", "m"), ("roll", "rad"), ("pitch", "rad"), ("yaw", "rad")];
        for (key, pose) in [
            ("part.pose", &self.part.pose),
            ("robot.base_pose", &self.robot.base_pose),
            ("tool.offset", &self.tool.offset),
        ] {
            for ((name, unit), value) in units.into_iter().zip(pose.to_array()) {
                let why = format!("must be a finite number ({unit})");
                check(value.is_finite(), &format!("{key}.{name}"), value, &why)?;
            }
        }
        let axis = self.tool.axis;
        let length = axis.iter().map(|a| a * a).sum::<f64>().sqrt();
        if !(length.is_finite() && length > 1e-9) {
            let value = toml::Value::from(axis.to_vec());
            return Err(invalid("tool.axis", value, "must be a nonzero direction [x, y, z] in the TCP frame"));
        }
        let standoff = self.tool.standoff;
        check(standoff.is_finite() && standoff >= 0.0, "tool.standoff", standoff, "must be a number of metres >= 0")?;
        let tolerance = &self.tolerance;
        let mm = tolerance.position_mm;
        check(mm.is_finite() && mm > 0.0, "tolerance.position_mm", mm, "must be a positive number of mm")?;
        let deg = tolerance.axis_deg;
        check(deg.is_finite() && deg > 0.0, "tolerance.axis_deg", deg, "must be a positive number of degrees")?;
        let [min, max] = self.image.power;
        if PowerRange::new(min, max).is_none() {
            let value = toml::Value::from(vec![min, max]);
            return Err(invalid("image.power", value, &format!("must be [MIN, MAX] with {}", PowerRange::ALLOWED)));
        }
        let tol = self.part.fit_tolerance_mm;
        check(tol.is_finite() && tol > 0.0, "part.fit_tolerance_mm", tol, "must be a positive number of mm")?;
        let image = &self.image;
        if let Some(size) = image.size {
            for (name, value) in [("width", size.width_mm), ("height", size.height_mm)] {
                if let Some(v) = value {
                    check(
                        v.is_finite() && v > 0.0,
                        "image.size",
                        v,
                        &format!("{name} must be a positive number of mm"),
                    )?;
                }
            }
        }
        if let Some([x, y]) = image.center {
            for v in [x, y] {
                check(v.is_finite(), "image.center", v, "must be [x, y] in mm in the part frame, finite")?;
            }
        }
        check(image.rotation.is_finite(), "image.rotation", image.rotation, "must be a finite number of degrees")?;
        let rate = self.path.rate;
        check(rate.is_finite() && rate > 0.0, "path.rate", rate, "must be a positive number of Hz")?;
        if let Some(feed) = self.process.feed_mm_s {
            check(feed.is_finite() && feed > 0.0, "process.feed_mm_s", feed, "must be a positive number of mm/s")?;
        }
        self.weights.validate().map_err(|e| match e {
            WeightError::Range { name, value, range } => {
                invalid(&format!("weights.{name}"), value, &format!("must be {range}"))
            }
            other => unreachable!("checking weights only checks ranges: {other}"),
        })?;
        let limits = &self.limits;
        for (name, value) in [
            ("velocity_scale", limits.velocity_scale),
            ("acceleration_scale", limits.acceleration_scale),
            ("jerk_scale", limits.jerk_scale),
        ] {
            let ok = value > 0.0 && value <= 1.0;
            check(ok, &format!("limits.{name}"), value, "must be a fraction of the URDF limit, 0 < value <= 1")?;
        }
        for (name, values, unit) in [
            ("velocity", &limits.velocity, "rad/s"),
            ("acceleration", &limits.acceleration, "rad/s^2"),
            ("jerk", &limits.jerk, "rad/s^3"),
        ] {
            for (j, &value) in values.iter().enumerate() {
                let why = format!("must be a positive number of {unit}");
                check(value.is_finite() && value > 0.0, &format!("limits.{name}[{j}]"), value, &why)?;
            }
        }
        let solver = &self.solver;
        // The counts below are reported only when they are 0 or 1, so `as i64` is exact.
        if !(1..=MAX_ITERATIONS).contains(&solver.iterations) {
            let why = format!("must be from 1 to {MAX_ITERATIONS}");
            return Err(invalid("solver.iterations", solver.iterations.min(i64::MAX as usize) as i64, &why));
        }
        let tol = solver.tolerance;
        check(
            (0.0..1.0).contains(&tol),
            "solver.tolerance",
            tol,
            "must be a fraction of the cost, 0 <= value < 1 (0: every iteration)",
        )?;
        let (min, max) = (LmRule::SCHEDULE.lambda_min, LmRule::SCHEDULE.lambda_max);
        let damping = solver.damping;
        let range = format!("must be within the damping's range, {min:e} <= value <= {max:e}");
        check(damping >= min && damping <= max, "solver.damping", damping, &range)?;
        let why = "must be at least 2 (a segment holds an interior and a separator)";
        for (key, length) in [
            ("solver.segment_length", solver.segment_length),
            ("solver.deep_segment_length", solver.deep_segment_length),
        ] {
            if length < 2 {
                return Err(invalid(key, length as i64, why));
            }
        }
        if solver.partitions == Some(0) {
            return Err(invalid("solver.partitions", 0, "must be at least 1"));
        }
        if solver.threads == Some(0) {
            return Err(invalid("solver.threads", 0, "must be at least 1"));
        }
        if solver.cg_steps < 1 {
            return Err(invalid("solver.cg_steps", solver.cg_steps as i64, "must be at least 1"));
        }
        let tol = solver.cg_tolerance;
        check(tol > 0.0 && tol < 1.0, "solver.cg_tolerance", tol, "must be a fraction of |rhs|, 0 < value < 1")?;
        self.collision.validate()?;
        collision::validate_fixtures(&self.fixture)?;
        Ok(())
    }
}

fn invalid(key: &str, value: impl Into<toml::Value>, expected: &str) -> JobFileError {
    JobFileError::Value {
        origin: Origin::Sample,
        key: key.to_string(),
        value: crate::error::shorten(&value.into().to_string()),
        expected: expected.to_string(),
    }
}

fn check(ok: bool, key: &str, value: f64, expected: &str) -> Result<(), JobFileError> {
    if ok { Ok(()) } else { Err(invalid(key, value, expected)) }
}

impl ImageKeys {
    /// Where the image lies on the part.
    pub fn placement(&self) -> PlacementSpec {
        PlacementSpec { size: self.size, center_mm: self.center, rotation_deg: self.rotation }
    }
}

/// An image size as `[WIDTH, HEIGHT]` in mm, either of them `"auto"` (the raster's aspect ratio).
mod image_size_text {
    use serde::{Deserialize, Deserializer, Serializer, de};
    use toml::Value;

    use crate::toolpath::ImageSize;

    const FORMAT: &str = "[WIDTH, HEIGHT] in mm, one of them may be \"auto\", e.g. [150, 110] or [150, \"auto\"]";

    pub fn serialize<S: Serializer>(size: &Option<ImageSize>, s: S) -> Result<S::Ok, S::Error> {
        use serde::Serialize;
        let side = |v: Option<f64>| v.map_or(Value::from("auto"), Value::from);
        match size {
            Some(size) => vec![side(size.width_mm), side(size.height_mm)].serialize(s),
            None => s.serialize_none(),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<ImageSize>, D::Error> {
        let value = Value::deserialize(d)?;
        let side = |v: &Value| match v {
            Value::String(text) if text == "auto" => Some(None),
            Value::Integer(i) => Some(Some(*i as f64)),
            Value::Float(f) => Some(Some(*f)),
            _ => None,
        };
        let size = match value.as_array().map(Vec::as_slice) {
            Some([w, h]) => side(w).zip(side(h)).filter(|(w, h)| w.is_some() || h.is_some()),
            _ => None,
        };
        size.map(|(width_mm, height_mm)| Some(ImageSize { width_mm, height_mm }))
            .ok_or_else(|| de::Error::invalid_value(de::Unexpected::Other("an image size"), &FORMAT))
    }
}

/// A raster as the text `WxH`, checked by `Raster`'s parser.
mod raster_text {
    use serde::{Deserialize, Deserializer, Serializer, de};

    use crate::toolpath::Raster;

    pub const FORMAT: &str = "WIDTHxHEIGHT with both at least 1, e.g. \"1152x912\"";

    pub fn serialize<S: Serializer>(raster: &Option<Raster>, s: S) -> Result<S::Ok, S::Error> {
        match raster {
            Some(raster) => s.collect_str(raster),
            None => s.serialize_none(),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Raster>, D::Error> {
        let value = toml::Value::deserialize(d)?;
        let raster = value.as_str().and_then(|text| text.parse().ok());
        raster.map(Some).ok_or_else(|| de::Error::invalid_value(de::Unexpected::Other("a raster"), &FORMAT))
    }
}

#[cfg(test)]
mod tests;
