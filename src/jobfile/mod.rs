//! Job files: every setting of `engrave run` as TOML, so that a job can be
//! kept, edited and re-run. [`JobDocument`] reads a file (keys it leaves out
//! keep the built-in sample's values), takes `--set KEY=VALUE` and flag
//! overrides, and yields a checked [`JobFile`]; [`JobFile::plan_settings`]
//! and [`JobFile::run_settings`] turn that into the settings the jobs take.

mod de;
mod document;
mod text;

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::job::{self, Backend, DeviceChoice, SolveSettings};
use crate::part::Pose;
use crate::plan::{PlanSettings, SAMPLE_POSE};
use crate::problem::{WeightError, Weights};
use crate::run::{LimitScale, RunSettings};
use crate::solve::{LmSettings, PcgSettings};
use crate::toolpath::{PowerRange, Raster};

pub use document::{JobDocument, JobFileError, Origin};

/// Overscan frames per row end of the built-in sample job.
pub const SAMPLE_OVERSCAN: u32 = 16;
/// Frame rate of the built-in sample job, Hz.
pub const SAMPLE_RATE_HZ: f64 = 120.0;
/// Output directory of the built-in sample job.
pub const SAMPLE_OUTPUT_DIR: &str = "out";

/// A whole job. `Default` is the built-in sample (what `engrave run` does
/// with no arguments). Angles are radians, lengths metres, as on the command line.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct JobFile {
    pub robot: RobotKeys,
    pub part: PartKeys,
    pub image: ImageKeys,
    pub path: PathKeys,
    pub process: ProcessKeys,
    pub weights: Weights,
    pub limits: LimitScale,
    pub solver: SolverKeys,
    pub output: OutputKeys,
}

/// `[robot]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotKeys {
    pub urdf: PathBuf,
    /// `None`: the URDF's root link.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub base: Option<String>,
    pub tip: String,
}

/// `[part]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PartKeys {
    pub mesh: PathBuf,
    pub pose: Pose,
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
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tolerance: Option<f64>,
    pub segment_length: usize,
    pub cg_steps: usize,
    pub cg_tolerance: f64,
}

/// `[output]`
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OutputKeys {
    pub dir: PathBuf,
    pub compare: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rerun: Option<PathBuf>,
}

impl Default for RobotKeys {
    fn default() -> Self {
        let sample = PlanSettings::sample();
        Self { urdf: sample.robot, base: sample.base, tip: sample.tip }
    }
}

impl Default for PartKeys {
    fn default() -> Self {
        Self { mesh: PlanSettings::sample().part, pose: SAMPLE_POSE }
    }
}

impl Default for ImageKeys {
    fn default() -> Self {
        let sample = PlanSettings::sample();
        let power = sample.power;
        Self { file: sample.image, raster: sample.raster, power: [power.min, power.max], invert: sample.invert }
    }
}

impl Default for PathKeys {
    fn default() -> Self {
        Self { overscan: SAMPLE_OVERSCAN, rate: SAMPLE_RATE_HZ }
    }
}

impl Default for SolverKeys {
    fn default() -> Self {
        let solve = SolveSettings::default();
        Self {
            backend: None,
            device: DeviceChoice::Auto,
            iterations: LmSettings::default().iterations,
            tolerance: None,
            segment_length: solve.segment_length,
            cg_steps: solve.pcg.max_iterations,
            cg_tolerance: solve.pcg.tolerance,
        }
    }
}

impl Default for OutputKeys {
    fn default() -> Self {
        Self { dir: SAMPLE_OUTPUT_DIR.into(), compare: false, rerun: None }
    }
}

impl JobFile {
    /// Checks every value against its allowed range (types were checked when it was read).
    pub fn validate(&self) -> Result<(), JobFileError> {
        let pose = &self.part.pose;
        let units = [("x", "m"), ("y", "m"), ("z", "m"), ("roll", "rad"), ("pitch", "rad"), ("yaw", "rad")];
        for ((name, unit), value) in units.into_iter().zip(pose.to_array()) {
            let why = format!("must be a finite number ({unit})");
            check(value.is_finite(), &format!("part.pose.{name}"), value, &why)?;
        }
        let [min, max] = self.image.power;
        if PowerRange::new(min, max).is_none() {
            let value = toml::Value::from(vec![min, max]);
            return Err(invalid("image.power", value, &format!("must be [MIN, MAX] with {}", PowerRange::ALLOWED)));
        }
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
        let solver = &self.solver;
        // The counts below are reported only when they are 0 or 1, so `as i64` is exact.
        if solver.iterations < 1 {
            return Err(invalid("solver.iterations", solver.iterations as i64, "must be at least 1"));
        }
        if let Some(tol) = solver.tolerance {
            check(tol > 0.0 && tol < 1.0, "solver.tolerance", tol, "must be a fraction of the cost, 0 < value < 1")?;
        }
        if solver.segment_length < 2 {
            let why = "must be at least 2 (a segment holds an interior and a separator)";
            return Err(invalid("solver.segment_length", solver.segment_length as i64, why));
        }
        if solver.cg_steps < 1 {
            return Err(invalid("solver.cg_steps", solver.cg_steps as i64, "must be at least 1"));
        }
        let tol = solver.cg_tolerance;
        check(tol > 0.0 && tol < 1.0, "solver.cg_tolerance", tol, "must be a fraction of |rhs|, 0 < value < 1")?;
        Ok(())
    }

    /// The plan this job makes, checked.
    pub fn plan_settings(&self) -> Result<PlanSettings, JobFileError> {
        self.validate()?;
        let [min, max] = self.image.power;
        Ok(PlanSettings {
            robot: self.robot.urdf.clone(),
            base: self.robot.base.clone(),
            tip: self.robot.tip.clone(),
            part: self.part.mesh.clone(),
            pose: self.part.pose,
            image: self.image.file.clone(),
            raster: self.image.raster,
            power: PowerRange { min, max },
            invert: self.image.invert,
            overscan: self.path.overscan,
            dt: 1.0 / self.path.rate,
        })
    }

    /// How this job solves and retimes, checked. A job without a backend
    /// gets spike where it will solve on a GPU and direct on the CPU (which
    /// opens the GPU to find out).
    pub fn run_settings(&self) -> Result<RunSettings, JobFileError> {
        self.validate()?;
        let s = &self.solver;
        let solve = SolveSettings {
            backend: s.backend.unwrap_or_else(|| job::default_backend(s.device)),
            device: s.device,
            lm: LmSettings { iterations: s.iterations, tolerance: s.tolerance, ..LmSettings::default() },
            weights: self.weights.clone(),
            segment_length: s.segment_length,
            pcg: PcgSettings { tolerance: s.cg_tolerance, max_iterations: s.cg_steps },
            ..SolveSettings::default()
        };
        Ok(RunSettings {
            solve,
            feed_mm_s: self.process.feed_mm_s,
            dynamic_power: self.process.dynamic_power,
            compare: self.output.compare,
            rate: self.path.rate,
            rerun: self.output.rerun.clone(),
            limits: self.limits,
        })
    }
}

fn invalid(key: &str, value: impl Into<toml::Value>, expected: &str) -> JobFileError {
    JobFileError::Value {
        origin: Origin::Sample,
        key: key.to_string(),
        value: value.into().to_string(),
        expected: expected.to_string(),
    }
}

fn check(ok: bool, key: &str, value: f64, expected: &str) -> Result<(), JobFileError> {
    if ok { Ok(()) } else { Err(invalid(key, value, expected)) }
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
