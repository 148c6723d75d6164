//! The flags every command shares, and how they become a job: the job file
//! (or the built-in sample), then the flags given on the command line (each
//! sets its job key), then `--set`.

use std::path::{Path, PathBuf};

use clap::parser::ValueSource;
use clap::{ArgMatches, Args};
use toml::Value;

use engrave::config::{
    JobDocument, JobFile, JobFileError, Origin, SAMPLE_OUTPUT_DIR, SAMPLE_OVERSCAN, SAMPLE_RATE_HZ, SAMPLE_TIP,
};
use engrave::part::Pose;
use engrave::problem::Weights;
use engrave::report::{OutputSet, Stamp};
use engrave::solve::{Backend, DeviceChoice, LmSettings, PcgSettings, Precision};
use engrave::toolpath::{PowerRange, Raster};

use super::Failure;

#[derive(Args)]
pub struct JobArgs {
    /// Image to engrave (PNG, JPEG or BMP); dark pixels get more power [default: the sample image]
    #[arg(long, value_name = "FILE")]
    pub image: Option<PathBuf>,
    /// Workpiece mesh (OBJ or STL, metres, up axis +z) [default: parts/workpieces/dome.obj]
    #[arg(long, value_name = "FILE")]
    pub part: Option<PathBuf>,
    /// Workpiece pose in the world (cell) frame: x,y,z in metres, roll,pitch,yaw in radians
    /// (rotation Rz(yaw) Ry(pitch) Rx(roll)); the world is the robot base frame unless --base-pose moves the robot
    #[arg(long, value_name = "X,Y,Z,ROLL,PITCH,YAW", default_value_t = engrave::config::SAMPLE_POSE, allow_hyphen_values = true)]
    pub pose: Pose,
    /// Robot model (URDF) [default: parts/robots/fr3.urdf]
    #[arg(long, value_name = "FILE")]
    pub robot: Option<PathBuf>,
    /// Base link of the kinematic chain [default: the URDF's root link]
    #[arg(long, value_name = "LINK")]
    pub base: Option<String>,
    /// Robot base pose in the world (cell) frame: x,y,z in metres, roll,pitch,yaw in radians, e.g. a pedestal
    /// or a ceiling mount (the job key robot.base_pose) [default: the world origin]
    #[arg(long, value_name = "X,Y,Z,ROLL,PITCH,YAW", allow_hyphen_values = true)]
    pub base_pose: Option<Pose>,
    /// Tip link of the kinematic chain, which carries the tool (tool.link)
    #[arg(long, value_name = "LINK", default_value_t = SAMPLE_TIP.to_string())]
    pub tip: String,
    /// Tool centre point in the tip link's frame: x,y,z in metres, roll,pitch,yaw in radians (tool.offset; the
    /// tool axis, tool.axis, is the TCP frame's +z unless the job says otherwise) [default: the tip link's frame]
    #[arg(long, value_name = "X,Y,Z,ROLL,PITCH,YAW", allow_hyphen_values = true)]
    pub tool_offset: Option<Pose>,
    /// Distance from the TCP to the surface along the tool axis in metres, e.g. a laser's focal distance
    /// (tool.standoff) [default: 0, the TCP on the surface]
    #[arg(long, value_name = "M")]
    pub standoff: Option<f64>,
    /// Resample the image to WIDTHxHEIGHT pixels (one frame per pixel) [default: the image's size]
    #[arg(long, value_name = "WxH")]
    pub raster: Option<Raster>,
    /// Overscan frames beyond each row end, on both sides (power 0, for the turnaround)
    #[arg(long, value_name = "N", default_value_t = SAMPLE_OVERSCAN)]
    pub overscan: u32,
    /// Process value range MIN,MAX in [0,1]: white pixels get MIN, black pixels MAX
    #[arg(long, value_name = "MIN,MAX", default_value_t = PowerRange::default())]
    pub power: PowerRange,
    /// Give light pixels more power instead of dark ones
    #[arg(long)]
    pub invert: bool,
    /// Frame rate in Hz (one frame per pixel); `run` also samples its programs at this rate
    #[arg(long, value_name = "HZ", default_value_t = SAMPLE_RATE_HZ)]
    pub rate: f64,
}

impl JobArgs {
    pub fn apply(&self, f: &mut Flags) -> Result<(), Failure> {
        f.set("image", value(&self.image))?;
        f.set("part", value(&self.part))?;
        f.set("pose", value(self.pose))?;
        f.set("robot", value(&self.robot))?;
        f.set("base", value(&self.base))?;
        f.set("base_pose", value(self.base_pose))?;
        f.set("tip", value(&self.tip))?;
        f.set("tool_offset", value(self.tool_offset))?;
        f.set("standoff", value(self.standoff))?;
        f.set("raster", self.raster.map(|r| r.to_string().into()))?;
        f.set("overscan", value(self.overscan))?;
        f.set("power", value([self.power.min, self.power.max]))?;
        f.set("invert", value(self.invert))?;
        f.set("rate", value(self.rate))?;
        Ok(())
    }
}

#[derive(Args)]
pub struct SolverArgs {
    /// Linear backend: direct (block Cholesky), spike (parallel in time), pcg (block-Jacobi CG),
    /// perframe (the sequential per-frame baseline), dense (oracle, tiny problems only)
    /// [default: spike on the GPU, direct on the CPU]
    #[arg(long, value_name = "NAME")]
    pub backend: Option<Backend>,
    /// Where to solve: cpu, gpu or auto (auto picks the GPU when one is present)
    #[arg(long, value_name = "DEVICE", default_value = "auto")]
    pub device: Device,
    /// Levenberg-Marquardt iterations
    #[arg(long, value_name = "N", default_value_t = LmSettings::default().iterations)]
    pub iters: usize,
    /// Stop once every accepted step lowers the cost by less than this fraction, at most --iters
    /// (solver.tolerance) [default: 1e-4; 0: every iteration; bench: every iteration unless given]
    #[arg(long, value_name = "REL")]
    pub tol: Option<f64>,
    /// Worker threads [default: all cores]
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
    /// Objective weights from a JSON file (keys as in report.json's "weights")
    #[arg(long, value_name = "FILE")]
    pub weights: Option<PathBuf>,
    /// Override one weight, e.g. --weight acceleration=1e-3 (repeatable)
    #[arg(long = "weight", value_name = "NAME=VALUE")]
    pub weight: Vec<String>,
    /// spike on the CPU: number of partitions [default: 4 per thread, interiors of at least 8 superblocks]
    #[arg(long, value_name = "P")]
    pub partitions: Option<usize>,
    /// spike on the GPU: superblocks per segment at the first level of the recursion, at most (halved
    /// while the card still holds a team for every segment: short chains are latency-bound)
    #[arg(long, value_name = "N", default_value_t = engrave::config::DEFAULT_SEGMENT_LENGTH)]
    pub segment_length: usize,
    /// spike on the GPU: superblocks per segment at the deeper levels (few blocks each, latency-bound:
    /// every level costs its segment length in serial steps)
    #[arg(long, value_name = "N", default_value_t = engrave::config::DEFAULT_DEEP_SEGMENT_LENGTH)]
    pub deep_segment_length: usize,
    /// pcg: CG steps per Levenberg-Marquardt iteration, at most (fewer: faster, inexact steps)
    #[arg(long, value_name = "N", default_value_t = PcgSettings::default().max_iterations)]
    pub cg_steps: usize,
    /// pcg: stop CG once the residual is this fraction of the right-hand side
    #[arg(long, value_name = "REL", default_value_t = PcgSettings::default().tolerance)]
    pub cg_tol: f64,
    /// GPU: arithmetic of the band and its factors: f64, or f32 (on the sample the first factorization is then
    /// not positive definite)
    #[arg(long, value_name = "P", default_value = "f64")]
    pub gpu_precision: PrecisionFlag,
    /// Exit 4 when the program is outside tolerance (tolerance.position_mm, tolerance.axis_deg) instead of
    /// writing it marked as such (tolerance.strict)
    #[arg(long)]
    pub strict: bool,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PrecisionFlag {
    F32,
    F64,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Device {
    Cpu,
    Gpu,
    Auto,
}

impl SolverArgs {
    pub fn apply(&self, f: &mut Flags) -> Result<(), Failure> {
        f.set("backend", value(self.backend))?;
        let device = match self.device {
            Device::Cpu => DeviceChoice::Cpu,
            Device::Gpu => DeviceChoice::Gpu,
            Device::Auto => DeviceChoice::Auto,
        };
        f.set("device", value(device))?;
        f.set("iters", value(self.iters))?;
        f.set("tol", value(self.tol))?;
        f.set("segment_length", value(self.segment_length))?;
        f.set("cg_steps", value(self.cg_steps))?;
        f.set("cg_tol", value(self.cg_tol))?;
        f.set("threads", value(self.threads))?;
        f.set("partitions", value(self.partitions))?;
        f.set("deep_segment_length", value(self.deep_segment_length))?;
        let precision = match self.gpu_precision {
            PrecisionFlag::F32 => Precision::F32,
            PrecisionFlag::F64 => Precision::F64,
        };
        f.set("gpu_precision", value(precision))?;
        f.set("strict", value(self.strict))?;
        if let Some(path) = &self.weights {
            f.set("weights", value(Weights::from_file(path)?))?;
        }
        // --weight NAME=VALUE is --set weights.NAME=VALUE.
        for assignment in &self.weight {
            f.doc.assign(&format!("weights.{assignment}"), Origin::Flag("--weight".into()))?;
        }
        Ok(())
    }
}

/// The output folder of `job` for `command`, held from now until its files
/// are written (a second writer is refused at once, not after a solve);
/// the job's input files, and `more`, are never overwritten.
pub fn job_folder(job: &JobFile, command: &str, dir: &Path, more: &[&Path]) -> Result<OutputSet, Failure> {
    use std::hash::{Hash, Hasher};
    let mut hasher = std::collections::hash_map::DefaultHasher::new();
    job.to_toml(dir).hash(&mut hasher);
    let stamp = Stamp { command: command.into(), job: format!("{:016x}", hasher.finish()) };
    Ok(OutputSet::job(dir, &job_inputs(job, more), Some(stamp))?)
}

/// The files `job` reads, and `more`: never replaced by an output.
pub fn job_inputs<'a>(job: &'a JobFile, more: &[&'a Path]) -> Vec<&'a Path> {
    let inputs = [job.robot.urdf.as_path(), &job.part.mesh, &job.image.file];
    inputs.into_iter().chain(more.iter().copied()).collect()
}

/// Worker threads per core, at most: more only wait on each other.
const THREADS_PER_CORE: usize = 4;

/// The worker threads `job` asks for (`solver.threads`, else one per core).
pub fn thread_pool(job: &JobFile) -> Result<rayon::ThreadPool, Failure> {
    let mut builder = rayon::ThreadPoolBuilder::new();
    if let Some(n) = job.solver.threads {
        let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
        if n > THREADS_PER_CORE * cores {
            let most = THREADS_PER_CORE * cores;
            return Err(Failure::usage(format!(
                "solver.threads = {n}: at most {most} ({THREADS_PER_CORE} per core, {cores} cores); more only wait on each other"
            )));
        }
        builder = builder.num_threads(n);
    }
    builder.build().map_err(|e| Failure::from(anyhow::Error::from(e)))
}

/// Where a command's job comes from: a job file (or the sample), then the
/// flags, then `--set`.
#[derive(Args)]
pub struct JobSource {
    /// Job file (TOML, as `run --write-job` writes it) [default: the built-in sample]; flags given on the
    /// command line win over its keys
    #[arg(value_name = "JOB.toml")]
    pub job_file: Option<PathBuf>,
    /// Override a key of the job, e.g. --set part.pose.z=0.27 (repeatable; applied after the job file and
    /// the flags; VALUE is read as TOML, else taken as a string)
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

impl JobSource {
    /// The files this source reads, which outputs must never replace.
    pub fn inputs(&self) -> Vec<&Path> {
        self.job_file.iter().map(PathBuf::as_path).collect()
    }

    pub fn job(
        &self,
        given: &ArgMatches,
        apply: impl FnOnce(&mut Flags) -> Result<(), Failure>,
    ) -> Result<JobFile, Failure> {
        effective_job(self.job_file.as_deref(), given, apply, &self.set)
    }
}

/// How `run` retimes a solution and where it writes the programs.
#[derive(Args)]
pub struct ProgramArgs {
    /// Joint acceleration limits in rad/s^2 instead of the URDF's: one per joint, or one for all
    /// (the job key limits.acceleration)
    #[arg(long, value_name = "A,...", value_delimiter = ',')]
    pub acceleration_limits: Vec<f64>,
    /// Joint jerk limits in rad/s^3 instead of the URDF's: one per joint, or one for all (limits.jerk)
    #[arg(long, value_name = "J,...", value_delimiter = ',')]
    pub jerk_limits: Vec<f64>,
    /// Tool speed inside the image in mm/s, held constant there [default: the nominal pace, one pixel per
    /// frame at --rate]; lowered for the whole job where the arm's limits do not allow it
    #[arg(long, value_name = "MM_PER_S")]
    pub feed: Option<f64>,
    /// Keep the requested feed where possible and scale the process value with speed where it must drop
    /// (a laser's dynamic power mode)
    #[arg(long)]
    pub dynamic_power: bool,
    /// Also solve the per-frame IK baseline and draw compare_excitation.png and reversal.png
    #[arg(long)]
    pub compare: bool,
    /// Also write the 1 kHz stream as program_1khz.csv (output.csv_1khz; program_1khz.npy is always written)
    #[arg(long = "csv-1khz")]
    pub csv_1khz: bool,
    #[command(flatten)]
    pub tables: TableArgs,
    /// Output directory (created if missing; files are replaced atomically)
    #[arg(long, value_name = "DIR", default_value = SAMPLE_OUTPUT_DIR)]
    pub out: PathBuf,
}

impl ProgramArgs {
    pub fn apply(&self, f: &mut Flags) -> Result<(), Failure> {
        let list = |v: &Vec<f64>| (!v.is_empty()).then(|| value(v)).flatten();
        f.set("acceleration_limits", list(&self.acceleration_limits))?;
        f.set("jerk_limits", list(&self.jerk_limits))?;
        f.set("feed", value(self.feed))?;
        f.set("dynamic_power", value(self.dynamic_power))?;
        f.set("compare", value(self.compare))?;
        f.set("csv_1khz", value(self.csv_1khz))?;
        self.tables.apply(f)?;
        f.set("out", value(&self.out))?;
        Ok(())
    }
}

/// The per-frame tables as text, for the commands that write them.
#[derive(Args)]
pub struct TableArgs {
    /// Also write joints.csv and targets.csv, the per-frame solution and targets as text
    /// (output.csv_tables; joints.npy and targets.npy are always written)
    #[arg(long = "csv-tables")]
    pub csv_tables: bool,
}

impl TableArgs {
    pub fn apply(&self, f: &mut Flags) -> Result<(), Failure> {
        Ok(f.set("csv_tables", value(self.csv_tables))?)
    }
}

/// Each flag that sets a job key, and the key: a flag given on the command
/// line wins over the job file, and `--set KEY=VALUE` reaches every key.
pub const FLAG_KEYS: &[(&str, &str)] = &[
    ("image", "image.file"),
    ("raster", "image.raster"),
    ("power", "image.power"),
    ("invert", "image.invert"),
    ("part", "part.mesh"),
    ("pose", "part.pose"),
    ("robot", "robot.urdf"),
    ("base", "robot.base"),
    ("base_pose", "robot.base_pose"),
    ("tip", "tool.link"),
    ("tool_offset", "tool.offset"),
    ("standoff", "tool.standoff"),
    ("strict", "tolerance.strict"),
    ("overscan", "path.overscan"),
    ("rate", "path.rate"),
    ("feed", "process.feed_mm_s"),
    ("dynamic_power", "process.dynamic_power"),
    ("weights", "weights"),
    ("backend", "solver.backend"),
    ("device", "solver.device"),
    ("iters", "solver.iterations"),
    ("tol", "solver.tolerance"),
    ("segment_length", "solver.segment_length"),
    ("cg_steps", "solver.cg_steps"),
    ("cg_tol", "solver.cg_tolerance"),
    ("threads", "solver.threads"),
    ("partitions", "solver.partitions"),
    ("deep_segment_length", "solver.deep_segment_length"),
    ("gpu_precision", "solver.precision"),
    ("acceleration_limits", "limits.acceleration"),
    ("jerk_limits", "limits.jerk"),
    ("out", "output.dir"),
    ("compare", "output.compare"),
    ("csv_1khz", "output.csv_1khz"),
    ("csv_tables", "output.csv_tables"),
    ("rerun", "output.rerun"),
];

/// A job document and the flags of the command line: a flag sets its key
/// only where it was given, so that a job file's keys survive the flags'
/// defaults.
pub struct Flags<'a> {
    pub given: &'a ArgMatches,
    pub doc: JobDocument,
}

impl Flags<'_> {
    /// Sets the job key of flag `id` (see [`FLAG_KEYS`]) to `value` when
    /// the flag was on the command line.
    pub fn set(&mut self, id: &str, value: Option<Value>) -> Result<(), JobFileError> {
        let Some(&(_, key)) = FLAG_KEYS.iter().find(|(flag, _)| *flag == id) else {
            unreachable!("flag --{id} is missing from FLAG_KEYS")
        };
        match value {
            Some(value) if self.given.value_source(id) == Some(ValueSource::CommandLine) => {
                self.doc.set(key, value, Origin::Flag(format!("--{}", id.replace('_', "-"))))
            }
            _ => Ok(()),
        }
    }
}

/// A flag's value as TOML; `None` for an absent optional value.
pub fn value(x: impl serde::Serialize) -> Option<Value> {
    Value::try_from(x).ok()
}

/// The job a command runs: the job file (or the built-in sample), then the
/// flags given on the command line, then `--set`.
pub fn effective_job(
    file: Option<&Path>,
    given: &ArgMatches,
    apply: impl FnOnce(&mut Flags) -> Result<(), Failure>,
    sets: &[String],
) -> Result<JobFile, Failure> {
    let doc = match file {
        Some(path) => JobDocument::load(path)?,
        None => JobDocument::sample(),
    };
    let mut flags = Flags { given, doc };
    apply(&mut flags)?;
    for assignment in sets {
        flags.doc.assign(assignment, Origin::Set)?;
    }
    Ok(flags.doc.job()?)
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    use super::*;

    /// Every flag of the table exists on a command and every key on the job.
    #[test]
    fn every_flag_sets_a_job_key() {
        let cli = super::super::Cli::command();
        let flags: Vec<String> = cli
            .get_subcommands()
            .flat_map(|c| c.get_arguments().map(|a| a.get_id().to_string()).collect::<Vec<_>>())
            .collect();
        let job = toml::Table::try_from(JobFile::default()).unwrap();
        for (flag, key) in FLAG_KEYS {
            assert!(flags.iter().any(|f| f == flag), "--{flag} is no command's flag");
            let (table, name) = key.split_once('.').unwrap_or((key, ""));
            let table = job.get(table).and_then(|t| t.as_table()).unwrap_or_else(|| panic!("{key}: no [{table}]"));
            // Optional keys are left out of the sample's table; the schema documents them.
            assert!(name.is_empty() || table.contains_key(name) || JOB_OPTIONAL.contains(key), "{key}");
        }
    }

    const JOB_OPTIONAL: &[&str] = &[
        "image.raster",
        "robot.base",
        "process.feed_mm_s",
        "solver.backend",
        "output.rerun",
        "solver.partitions",
        "solver.threads",
        "limits.acceleration",
        "limits.jerk",
    ];
}
