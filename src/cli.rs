//! The `engrave` command line: argument parsing, progress bars, exit codes.

use std::io::{BufRead, IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::parser::ValueSource;
use clap::{ArgMatches, Args, CommandFactory, FromArgMatches, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use engrave::job::{self, Backend, DeviceChoice, JobError, Solution, SolveSettings, solve_plan};
use engrave::jobfile::{
    JobDocument, JobFile, JobFileError, Origin, PartKeys, SAMPLE_OUTPUT_DIR, SAMPLE_OVERSCAN, SAMPLE_RATE_HZ,
};
use engrave::part::{Dome, Pose};
use engrave::plan::{FailureKind, Plan, PlanError, PlanSettings, SAMPLE_POSE};
use engrave::problem::Weights;
use engrave::progress::Progress;
use engrave::report::OutputSet;
use engrave::repose::{Command as RCommand, PoseText, ReposeError, Session};
use engrave::run::{RunOutput, RunSettings};
use engrave::search::{self, ScoreSettings};
use engrave::solve::gpu::GpuError;
use engrave::solve::{LmSettings, PcgSettings};
use engrave::toolpath::{PowerRange, Raster};
use toml::Value;

/// Exit codes, documented in the README.
pub const EXIT_FAILURE: u8 = 1;
pub const EXIT_USAGE: u8 = 2;
pub const EXIT_INPUT: u8 = 3;
pub const EXIT_INFEASIBLE: u8 = 4;
pub const EXIT_OUTPUT: u8 = 5;

#[derive(Parser)]
#[command(
    name = "engrave",
    version,
    about = "Engrave a raster image onto a curved workpiece with a robot arm",
    long_about = "engrave turns a raster image and a workpiece mesh into a serpentine toolpath with one \
frame per pixel, for a robot arm described by a URDF. With no arguments every command works on the \
built-in sample: the Franka FR3, the domed panel in parts/workpieces and the 1152x912 sample image.",
    after_help = "Exit codes: 0 success, 1 internal error, 2 usage error, 3 invalid input file, \
4 infeasible job (rays miss the part, target out of reach, raster too large), 5 cannot write output."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Plan the toolpath: per-frame tool targets, written as targets.npy/.csv, plan.json, toolpath.png
    Plan(PlanArgs),
    /// Plan, then solve inverse kinematics for the whole program at once: joints.npy/.csv, report.json
    Solve(SolveArgs),
    /// The main job (with no arguments: the built-in sample): plan, solve, retime to the arm's limits,
    /// write the joint programs (program.csv/.npy, program_1khz.csv), report and excitation pictures
    Run(RunArgs),
    /// Solve a job, then read commands on stdin (move, rotate, pose, solve, write, show, quit) that move
    /// the part and re-solve warm from the previous solution, one line per solve. Re-solves stop once an
    /// accepted step lowers the cost by less than --tol (default 1e-4)
    Repose(ReposeArgs),
    /// Solve a grid (or a file) of candidate poses around the job's pose as one batch and rank them;
    /// writes search.csv and best.toml (the job at the best pose)
    #[command(after_help = search::SCORE)]
    SearchPose(SearchArgs),
    /// Time raster sizes x backends on the sample and print a table (and JSON)
    Bench(BenchArgs),
    /// Write the sample domed panel mesh (spherical cap) as OBJ and STL
    MakeDome(DomeArgs),
    /// Draw the sample images (engrave-sample.png 1152x912, calibration.png 576x456)
    MakeImages(ImagesArgs),
}

#[derive(Args)]
struct JobArgs {
    /// Image to engrave (PNG, JPEG or BMP); dark pixels get more power [default: the sample image]
    #[arg(long, value_name = "FILE")]
    image: Option<PathBuf>,
    /// Workpiece mesh (OBJ or STL, metres, up axis +z) [default: parts/workpieces/dome.obj]
    #[arg(long, value_name = "FILE")]
    part: Option<PathBuf>,
    /// Workpiece pose in the robot base frame: x,y,z in metres, roll,pitch,yaw in radians
    /// (rotation Rz(yaw) Ry(pitch) Rx(roll))
    #[arg(long, value_name = "X,Y,Z,ROLL,PITCH,YAW", default_value_t = SAMPLE_POSE, allow_hyphen_values = true)]
    pose: Pose,
    /// Robot model (URDF) [default: parts/robots/fr3.urdf]
    #[arg(long, value_name = "FILE")]
    robot: Option<PathBuf>,
    /// Base link of the kinematic chain [default: the URDF's root link]
    #[arg(long, value_name = "LINK")]
    base: Option<String>,
    /// Tip link of the kinematic chain: the tool frame, whose z axis is the tool axis
    #[arg(long, value_name = "LINK", default_value_t = PlanSettings::sample().tip)]
    tip: String,
    /// Resample the image to WIDTHxHEIGHT pixels (one frame per pixel) [default: the image's size]
    #[arg(long, value_name = "WxH")]
    raster: Option<Raster>,
    /// Overscan frames beyond each row end, on both sides (power 0, for the turnaround)
    #[arg(long, value_name = "N", default_value_t = SAMPLE_OVERSCAN)]
    overscan: u32,
    /// Process value range MIN,MAX in [0,1]: white pixels get MIN, black pixels MAX
    #[arg(long, value_name = "MIN,MAX", default_value_t = PowerRange::default())]
    power: PowerRange,
    /// Give light pixels more power instead of dark ones
    #[arg(long)]
    invert: bool,
    /// Frame rate in Hz (one frame per pixel); `run` also samples its programs at this rate
    #[arg(long, value_name = "HZ", default_value_t = SAMPLE_RATE_HZ)]
    rate: f64,
}

impl JobArgs {
    fn apply(&self, f: &mut Flags) -> Result<()> {
        f.set("image", "image.file", value(&self.image))?;
        f.set("part", "part.mesh", value(&self.part))?;
        f.set("pose", "part.pose", value(self.pose))?;
        f.set("robot", "robot.urdf", value(&self.robot))?;
        f.set("base", "robot.base", value(&self.base))?;
        f.set("tip", "robot.tip", value(&self.tip))?;
        f.set("raster", "image.raster", self.raster.map(|r| r.to_string().into()))?;
        f.set("overscan", "path.overscan", value(self.overscan))?;
        f.set("power", "image.power", value([self.power.min, self.power.max]))?;
        f.set("invert", "image.invert", value(self.invert))?;
        f.set("rate", "path.rate", value(self.rate))?;
        Ok(())
    }
}

#[derive(Args)]
struct PlanArgs {
    #[command(flatten)]
    job: JobArgs,
    /// Output directory (created if missing; files are replaced atomically)
    #[arg(long, value_name = "DIR", default_value = SAMPLE_OUTPUT_DIR)]
    out: PathBuf,
    /// No progress bars or summary
    #[arg(long, short)]
    quiet: bool,
}

#[derive(Args)]
struct SolverArgs {
    /// Linear backend: direct (block Cholesky), spike (parallel in time), pcg (block-Jacobi CG),
    /// perframe (the sequential per-frame baseline), dense (oracle, tiny problems only)
    /// [default: spike on the GPU, direct on the CPU]
    #[arg(long, value_name = "NAME")]
    backend: Option<Backend>,
    /// Where to solve: cpu, gpu or auto (auto picks the GPU when one is present)
    #[arg(long, value_name = "DEVICE", default_value = "auto")]
    device: Device,
    /// Levenberg-Marquardt iterations
    #[arg(long, value_name = "N", default_value_t = LmSettings::default().iterations)]
    iters: usize,
    /// Stop early once every accepted step lowers the cost by less than this fraction
    #[arg(long, value_name = "REL")]
    tol: Option<f64>,
    /// Worker threads [default: all cores]
    #[arg(long, value_name = "N")]
    threads: Option<usize>,
    /// Objective weights from a JSON file (keys as in report.json's "weights")
    #[arg(long, value_name = "FILE")]
    weights: Option<PathBuf>,
    /// Override one weight, e.g. --weight acceleration=1e-3 (repeatable)
    #[arg(long = "weight", value_name = "NAME=VALUE")]
    weight: Vec<String>,
    /// spike on the CPU: number of partitions [default: 4 per thread, interiors of at least 8 superblocks]
    #[arg(long, value_name = "P")]
    partitions: Option<usize>,
    /// spike on the GPU: superblocks per segment at the first level of the recursion, at most (halved
    /// while the card still holds a team for every segment: short chains are latency-bound)
    #[arg(long, value_name = "N", default_value_t = SolveSettings::default().segment_length)]
    segment_length: usize,
    /// spike on the GPU: superblocks per segment at the deeper levels (few blocks each, latency-bound:
    /// every level costs its segment length in serial steps)
    #[arg(long, value_name = "N", default_value_t = SolveSettings::default().deep_segment_length,
          value_parser = parse_segment_length)]
    deep_segment_length: usize,
    /// pcg: CG steps per Levenberg-Marquardt iteration, at most (fewer: faster, inexact steps)
    #[arg(long, value_name = "N", default_value_t = PcgSettings::default().max_iterations)]
    cg_steps: usize,
    /// pcg: stop CG once the residual is this fraction of the right-hand side
    #[arg(long, value_name = "REL", default_value_t = PcgSettings::default().tolerance)]
    cg_tol: f64,
    /// GPU: arithmetic of the band and its factors: f64, or f32 (on the sample the first factorization is then
    /// not positive definite)
    #[arg(long, value_name = "P", default_value = "f64")]
    gpu_precision: Precision,
}

fn parse_segment_length(text: &str) -> Result<usize, String> {
    match text.parse::<usize>() {
        Ok(n) if n >= 2 => Ok(n),
        _ => Err("must be at least 2 (a segment holds an interior and a separator)".into()),
    }
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Precision {
    F32,
    F64,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Device {
    Cpu,
    Gpu,
    Auto,
}

impl SolverArgs {
    fn apply(&self, f: &mut Flags) -> Result<()> {
        f.set("backend", "solver.backend", value(self.backend))?;
        let device = match self.device {
            Device::Cpu => DeviceChoice::Cpu,
            Device::Gpu => DeviceChoice::Gpu,
            Device::Auto => DeviceChoice::Auto,
        };
        f.set("device", "solver.device", value(device))?;
        f.set("iters", "solver.iterations", value(self.iters))?;
        f.set("tol", "solver.tolerance", value(self.tol))?;
        f.set("segment_length", "solver.segment_length", value(self.segment_length))?;
        f.set("cg_steps", "solver.cg_steps", value(self.cg_steps))?;
        f.set("cg_tol", "solver.cg_tolerance", value(self.cg_tol))?;
        if let Some(path) = &self.weights {
            f.set("weights", "weights", value(Weights::from_file(path)?))?;
        }
        // --weight NAME=VALUE is --set weights.NAME=VALUE.
        for assignment in &self.weight {
            f.doc.assign(&format!("weights.{assignment}"), Origin::Flag("--weight".into()))?;
        }
        Ok(())
    }

    /// `solve` with the options that are not job keys (they tune the machine, not the job).
    fn tuned(&self, solve: SolveSettings) -> SolveSettings {
        SolveSettings {
            spike_partitions: self.partitions,
            deep_segment_length: self.deep_segment_length,
            single: self.gpu_precision == Precision::F32,
            ..solve
        }
    }

    fn thread_pool(&self) -> Result<rayon::ThreadPool> {
        let mut builder = rayon::ThreadPoolBuilder::new();
        if let Some(n) = self.threads {
            builder = builder.num_threads(n);
        }
        Ok(builder.build()?)
    }
}

#[derive(Args)]
struct SolveArgs {
    #[command(flatten)]
    job: JobArgs,
    #[command(flatten)]
    solver: SolverArgs,
    /// Output directory (created if missing; files are replaced atomically)
    #[arg(long, value_name = "DIR", default_value = SAMPLE_OUTPUT_DIR)]
    out: PathBuf,
    /// No progress bars or summary
    #[arg(long, short)]
    quiet: bool,
}

/// Where a command's job comes from: a job file (or the sample), then the
/// flags, then `--set`.
#[derive(Args)]
struct JobSource {
    /// Job file (TOML, as `run --write-job` writes it) [default: the built-in sample]; flags given on the
    /// command line win over its keys
    #[arg(value_name = "JOB.toml")]
    job_file: Option<PathBuf>,
    /// Override a key of the job, e.g. --set part.pose.z=0.27 (repeatable; applied after the job file and
    /// the flags; VALUE is read as TOML, else taken as a string)
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
}

impl JobSource {
    fn job(&self, given: &ArgMatches, apply: impl FnOnce(&mut Flags) -> Result<()>) -> Result<JobFile> {
        effective_job(self.job_file.as_deref(), given, apply, &self.set)
    }
}

#[derive(Args)]
struct RunArgs {
    #[command(flatten)]
    source: JobSource,
    /// Write the job (the job file or the sample, with the flags and --set applied) to FILE as commented
    /// TOML and exit without solving
    #[arg(long, value_name = "FILE")]
    write_job: Option<PathBuf>,
    #[command(flatten)]
    job: JobArgs,
    #[command(flatten)]
    solver: SolverArgs,
    #[command(flatten)]
    program: ProgramArgs,
    /// Write a rerun recording (workpiece, toolpath coloured by jerk, robot and tool over time, joint
    /// curves) to FILE.rrd; needs a build with `--features rerun`
    #[arg(long, value_name = "FILE.rrd")]
    rerun: Option<PathBuf>,
    /// No progress bars or summary
    #[arg(long, short)]
    quiet: bool,
}

impl RunArgs {
    fn apply(&self, f: &mut Flags) -> Result<()> {
        self.job.apply(f)?;
        self.solver.apply(f)?;
        self.program.apply(f)?;
        f.set("rerun", "output.rerun", value(&self.rerun))?;
        Ok(())
    }
}

/// How `run` retimes a solution and where it writes the programs.
#[derive(Args)]
struct ProgramArgs {
    /// Tool speed inside the image in mm/s, held constant there [default: the nominal pace, one pixel per
    /// frame at --rate]; lowered for the whole job where the arm's limits do not allow it
    #[arg(long, value_name = "MM_PER_S")]
    feed: Option<f64>,
    /// Keep the requested feed where possible and scale the process value with speed where it must drop
    /// (a laser's dynamic power mode)
    #[arg(long)]
    dynamic_power: bool,
    /// Also solve the per-frame IK baseline and draw compare_excitation.png and reversal.png
    #[arg(long)]
    compare: bool,
    /// Output directory (created if missing; files are replaced atomically)
    #[arg(long, value_name = "DIR", default_value = SAMPLE_OUTPUT_DIR)]
    out: PathBuf,
}

impl ProgramArgs {
    fn apply(&self, f: &mut Flags) -> Result<()> {
        f.set("feed", "process.feed_mm_s", value(self.feed))?;
        f.set("dynamic_power", "process.dynamic_power", value(self.dynamic_power))?;
        f.set("compare", "output.compare", value(self.compare))?;
        f.set("out", "output.dir", value(&self.out))?;
        Ok(())
    }
}

#[derive(Args)]
struct ReposeArgs {
    #[command(flatten)]
    source: JobSource,
    #[command(flatten)]
    job: JobArgs,
    #[command(flatten)]
    solver: SolverArgs,
    #[command(flatten)]
    program: ProgramArgs,
    /// Record every solve in a rerun recording FILE.rrd, one step of the timeline "solve" each: the placed
    /// part, the toolpath coloured by jerk, the robot along the program; needs a build with `--features rerun`
    #[arg(long, value_name = "FILE.rrd")]
    rerun: Option<PathBuf>,
    /// No progress bars (the line of each solve is still printed)
    #[arg(long, short)]
    quiet: bool,
}

impl ReposeArgs {
    fn apply(&self, f: &mut Flags) -> Result<()> {
        self.job.apply(f)?;
        self.solver.apply(f)?;
        self.program.apply(f)
    }
}

#[derive(Args)]
struct SearchArgs {
    #[command(flatten)]
    source: JobSource,
    #[command(flatten)]
    job: JobArgs,
    #[command(flatten)]
    solver: SolverArgs,
    /// Offsets from the nominal pose along the robot base x axis, mm (the grid is the product of all lists)
    #[arg(long, value_name = "MM,...", value_delimiter = ',', allow_hyphen_values = true)]
    dx: Vec<f64>,
    /// Offsets along the base y axis, mm
    #[arg(long, value_name = "MM,...", value_delimiter = ',', allow_hyphen_values = true)]
    dy: Vec<f64>,
    /// Offsets along the base z axis, mm
    #[arg(long, value_name = "MM,...", value_delimiter = ',', allow_hyphen_values = true)]
    dz: Vec<f64>,
    /// Turns about the base z axis through the part origin, degrees (they add to the yaw)
    #[arg(long, value_name = "DEG,...", value_delimiter = ',', allow_hyphen_values = true)]
    dyaw: Vec<f64>,
    /// Candidate poses from FILE instead of a grid, one per line: X Y Z (m) ROLL PITCH YAW (deg), as the
    /// `repose` command `pose` takes them; `#` starts a comment
    #[arg(long, value_name = "FILE", conflicts_with_all = ["dx", "dy", "dz", "dyaw"])]
    candidates: Option<PathBuf>,
    /// Feasibility: the largest position error in the image, mm
    #[arg(long, value_name = "MM", default_value_t = ScoreSettings::default().max_position_error_mm)]
    max_position_error: f64,
    /// Feasibility: the largest tool-axis error in the image, degrees
    #[arg(long, value_name = "DEG", default_value_t = ScoreSettings::default().max_axis_error_deg)]
    max_axis_error: f64,
    /// Weights of the score's jerk, tracking and margin terms
    #[arg(long, value_name = "J,T,M", value_delimiter = ',', default_value = "1,1,1")]
    score_weights: Vec<f64>,
    /// Also solve the best candidate alone and print the batch / single time ratio
    #[arg(long)]
    compare_single: bool,
    /// Output directory for search.csv and best.toml [default: the job's output directory]
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// No progress bars
    #[arg(long, short)]
    quiet: bool,
}

impl SearchArgs {
    fn apply(&self, f: &mut Flags) -> Result<()> {
        self.job.apply(f)?;
        self.solver.apply(f)
    }
}

/// A job document and the flags of the command line: a flag sets its key
/// only where it was given, so that a job file's keys survive the flags'
/// defaults.
struct Flags<'a> {
    given: &'a ArgMatches,
    doc: JobDocument,
}

impl Flags<'_> {
    /// Sets `key` to `value` when the flag with id `id` was on the command line.
    fn set(&mut self, id: &str, key: &str, value: Option<Value>) -> Result<(), JobFileError> {
        match value {
            Some(value) if self.given.value_source(id) == Some(ValueSource::CommandLine) => {
                self.doc.set(key, value, Origin::Flag(format!("--{}", id.replace('_', "-"))))
            }
            _ => Ok(()),
        }
    }
}

/// A flag's value as TOML; `None` for an absent optional value.
fn value(x: impl serde::Serialize) -> Option<Value> {
    Value::try_from(x).ok()
}

/// The job a command runs: the job file (or the built-in sample), then the
/// flags given on the command line, then `--set`.
fn effective_job(
    file: Option<&Path>,
    given: &ArgMatches,
    apply: impl FnOnce(&mut Flags) -> Result<()>,
    sets: &[String],
) -> Result<JobFile> {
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

/// The built-in sample with the plan (and solver) flags that were given.
fn sample_job(given: &ArgMatches, job: &JobArgs, solver: Option<&SolverArgs>) -> Result<JobFile> {
    let apply = |f: &mut Flags| {
        job.apply(f)?;
        solver.map_or(Ok(()), |s| s.apply(f))
    };
    effective_job(None, given, apply, &[])
}

#[derive(Args)]
struct BenchArgs {
    #[command(flatten)]
    job: JobArgs,
    #[command(flatten)]
    solver: SolverArgs,
    /// Raster sizes to time
    #[arg(long, value_name = "WxH,...", value_delimiter = ',', default_value = "64x48,288x228")]
    sizes: Vec<Raster>,
    /// Backends to time, in the same run
    #[arg(long, value_name = "NAME,...", value_delimiter = ',', default_value = "direct,spike,pcg,perframe")]
    backends: Vec<Backend>,
    /// Write the results as JSON here
    #[arg(long, value_name = "FILE", default_value = "bench.json")]
    json: PathBuf,
    /// GPU: warm graph replays timed per case (the median is reported)
    #[arg(long, value_name = "N", default_value_t = 10)]
    repeats: usize,
    /// GPU: untimed replays before the timed ones
    #[arg(long, value_name = "N", default_value_t = 3)]
    warmups: usize,
    /// Sweep: trajectory lengths T (frames) cut from the first raster's program, solved as batches of
    /// every --batches size
    #[arg(long, value_name = "T,...", value_delimiter = ',')]
    horizons: Vec<usize>,
    /// Sweep: batch sizes B
    #[arg(long, value_name = "B,...", value_delimiter = ',', default_value = "4")]
    batches: Vec<usize>,
}

#[derive(Args)]
struct DomeArgs {
    /// Output directory for dome.obj and dome.stl
    #[arg(long, value_name = "DIR", default_value = "parts/workpieces")]
    out: PathBuf,
    /// Radius of curvature in metres
    #[arg(long, value_name = "M", default_value_t = 0.6)]
    radius: f64,
    /// Footprint WIDTHxDEPTH in metres
    #[arg(long, value_name = "WxD", default_value = "0.40x0.32")]
    size: String,
    /// Mesh resolution: quads along the width and the depth (two triangles each)
    #[arg(long, value_name = "NXxNY", default_value = "80x64")]
    cells: Raster,
}

#[derive(Args)]
struct ImagesArgs {
    /// Output directory
    #[arg(long, value_name = "DIR", default_value = "parts/images")]
    out: PathBuf,
}

pub fn run() -> Result<ExitCode> {
    // The matches say which flags were given, which decides whether they override a job file.
    let parsed = Cli::command().try_get_matches().and_then(|m| Ok((Cli::from_arg_matches(&m)?, m)));
    let (cli, matches) = match parsed {
        Ok(parsed) => parsed,
        Err(e) => {
            let code = if e.use_stderr() { EXIT_USAGE } else { 0 };
            e.print()?;
            return Ok(ExitCode::from(code));
        }
    };
    let given = matches.subcommand().map(|(_, m)| m).context("no command")?;
    match cli.command {
        Command::Plan(args) => plan(args, given),
        Command::Solve(args) => solve(args, given),
        Command::Run(args) => run_job(args, given),
        Command::Repose(args) => repose(args, given),
        Command::SearchPose(args) => search_pose(args, given),
        Command::Bench(args) => bench(args, given),
        Command::MakeDome(args) => make_dome(args),
        Command::MakeImages(args) => make_images(args),
    }
}

/// Maps an error to its documented exit code.
pub fn exit_code(error: &anyhow::Error) -> ExitCode {
    if error.downcast_ref::<engrave::problem::WeightError>().is_some() {
        return ExitCode::from(EXIT_INPUT);
    }
    if let Some(e) = error.downcast_ref::<JobFileError>() {
        // A bad value typed on the command line is a usage error, one in a file invalid input;
        // a weight out of range is invalid input either way (as it was before job files).
        let typed = e.origin().is_some_and(Origin::is_command_line);
        let weight = e.key().is_some_and(|k| k.starts_with("weights"));
        return ExitCode::from(if typed && !weight { EXIT_USAGE } else { EXIT_INPUT });
    }
    match error.downcast_ref::<JobError>() {
        Some(
            JobError::Solve(_)
            | JobError::TooLarge { .. }
            | JobError::Gpu(GpuError::Solve(_) | GpuError::OutOfMemory { .. } | GpuError::BlockTooLarge(_)),
        ) => return ExitCode::from(EXIT_INFEASIBLE),
        Some(JobError::CpuOnly(_)) => return ExitCode::from(EXIT_USAGE),
        _ => {}
    }
    match error.downcast_ref::<engrave::run::RunError>() {
        Some(engrave::run::RunError::Feed(_) | engrave::run::RunError::NoRerun) => return ExitCode::from(EXIT_USAGE),
        Some(engrave::run::RunError::RecordingFile { .. }) => return ExitCode::from(EXIT_OUTPUT),
        Some(engrave::run::RunError::Retime(_)) => return ExitCode::from(EXIT_INFEASIBLE),
        _ => {}
    }
    let code = match error.downcast_ref::<PlanError>().map(PlanError::kind) {
        Some(FailureKind::Input) => EXIT_INPUT,
        Some(FailureKind::Infeasible) => EXIT_INFEASIBLE,
        Some(FailureKind::Output) => EXIT_OUTPUT,
        None if error.downcast_ref::<engrave::report::OutputError>().is_some() => EXIT_OUTPUT,
        None => EXIT_FAILURE,
    };
    ExitCode::from(code)
}

fn plan(args: PlanArgs, given: &ArgMatches) -> Result<ExitCode> {
    let start = Instant::now();
    let job = sample_job(given, &args.job, None)?;
    let progress = Bars::new(args.quiet);
    let mut plan = Plan::new(job.plan_settings()?, &progress)?;
    let mut out = OutputSet::new(&args.out).map_err(PlanError::from)?;
    progress.spinner("writing targets.npy, targets.csv, toolpath.png, plan.json");
    plan.stage_outputs(&mut out)?;
    let written = out.commit().map_err(PlanError::from)?;
    progress.finish();
    if !args.quiet {
        let s = plan.summary();
        println!(
            "planned {} frames ({} raster, overscan {}, {:.1} h at {:.0} Hz) in {:.2} s",
            s.frames,
            s.raster,
            s.overscan,
            s.duration_s / 3600.0,
            1.0 / s.dt,
            start.elapsed().as_secs_f64()
        );
        for path in written {
            println!("  {}", path.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn solve(args: SolveArgs, given: &ArgMatches) -> Result<ExitCode> {
    let start = Instant::now();
    let job = sample_job(given, &args.job, Some(&args.solver))?;
    let settings = args.solver.tuned(job.run_settings()?.solve);
    let pool = args.solver.thread_pool()?;
    let progress = Bars::new(args.quiet);
    let (mut plan, plan_s) = {
        let t = Instant::now();
        (Plan::new(job.plan_settings()?, &progress)?, t.elapsed().as_secs_f64())
    };
    report_device(&settings, &pool, args.quiet)?;
    let solution = pool.install(|| solve_plan(&plan, &settings, &progress))?;
    let out = OutputSet::new(&args.out).map_err(PlanError::from)?;
    progress.spinner("writing outputs");
    let report =
        solve_report(&plan, &settings, &solution, pool.current_num_threads(), plan_s, start.elapsed().as_secs_f64());
    let written = commit_solution(out, &mut plan, &solution, &report)?;
    progress.finish();
    if !args.quiet {
        let m = &solution.metrics;
        println!(
            "solved {} frames x {} joints with {} on {} in {:.2} s ({} LM iterations); image: pos err mean {:.3e} mm max {:.3e} mm, axis err mean {:.3e} deg max {:.3e} deg; all: qdd peak {:.3} rad/s^2, qddd max {:.1} rad/s^3, limit margin {:.3} rad",
            solution.frames,
            solution.dofs,
            solution.backend,
            solution.device_name(),
            solution.time_solve_s,
            solution.lm.iterations,
            m.image.pos_err_mm.mean,
            m.image.pos_err_mm.max,
            m.image.axis_err_deg.mean,
            m.image.axis_err_deg.max,
            m.all.qdd_peak,
            m.all.qddd_max,
            m.all.limit_margin_rad
        );
        for path in written {
            println!("  {}", path.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn run_job(args: RunArgs, given: &ArgMatches) -> Result<ExitCode> {
    let start = Instant::now();
    let job = args.source.job(given, |f| args.apply(f))?;
    if let Some(path) = &args.write_job {
        job.write(path)?;
        if !args.quiet {
            println!("wrote {}", path.display());
        }
        return Ok(ExitCode::SUCCESS);
    }
    let mut settings = job.run_settings()?;
    settings.solve = args.solver.tuned(settings.solve);
    let out_dir = &job.output.dir;
    let pool = args.solver.thread_pool()?;
    let progress = Bars::new(args.quiet);
    let (mut plan, plan_s) = {
        let t = Instant::now();
        (Plan::new(job.plan_settings()?, &progress)?, t.elapsed().as_secs_f64())
    };
    report_device(&settings.solve, &pool, args.quiet)?;
    let result = pool.install(|| engrave::run::run(&plan, &settings, &progress)).map_err(run_error)?;
    let mut out = OutputSet::new(out_dir).map_err(PlanError::from)?;
    // The effective job beside what it made: `engrave run OUT/job.toml` makes it again.
    out.stage("job.toml", |w| w.write_all(job.to_toml(out_dir).as_bytes()))?;
    let written = write_run(out, &mut plan, &settings, &result, &pool, &progress, plan_s, start)?;
    #[cfg(feature = "rerun")]
    if let Some(path) = &settings.rerun {
        progress.start("writing the rerun recording", 0);
        pool.install(|| engrave::run::write_recording(path, &plan, &result)).map_err(run_error)?;
    }
    progress.finish();
    if !args.quiet {
        let s = &result.solution;
        let m = &s.metrics;
        let r = &result.retime;
        let feed_note = if r.feed_reduction > 0.0 {
            format!(" (lowered {:.1}% by {})", 100.0 * r.feed_reduction, r.limiting)
        } else {
            String::new()
        };
        println!(
            "{} frames, {} on {}, solved in {:.2} s; program {:.1} min at {:.1} mm/s{feed_note}, {} samples at {} Hz",
            s.frames,
            s.backend,
            s.device_name(),
            s.time_solve_s,
            r.duration_s / 60.0,
            result.nominal_feed_mm_s * r.feed,
            r.samples,
            r.rate
        );
        println!(
            "tracking in the image: position max {:.2e} mm, axis max {:.2e} deg; peak jerk {:.1} rad/s^3, peak acceleration {:.2} rad/s^2",
            m.image.pos_err_mm.max, m.image.axis_err_deg.max, m.all.qddd_max, m.all.qdd_peak
        );
        let peak = |f: fn(&engrave::retime::JointUtilisation) -> f64| r.utilisation.iter().map(f).fold(0.0, f64::max);
        println!(
            "limit use (peak over joints): velocity {:.0}%, acceleration {:.0}%, jerk {:.0}%; files in {}",
            100.0 * peak(|u| u.velocity),
            100.0 * peak(|u| u.acceleration),
            100.0 * peak(|u| u.jerk),
            out_dir.display()
        );
        for path in written {
            println!("  {}", path.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Stages a run's programs, pictures, report and plan files beside what
/// `out` already holds, and writes them all.
#[allow(clippy::too_many_arguments)]
fn write_run(
    mut out: OutputSet,
    plan: &mut Plan,
    settings: &RunSettings,
    result: &RunOutput,
    pool: &rayon::ThreadPool,
    progress: &Bars,
    plan_s: f64,
    start: Instant,
) -> Result<Vec<PathBuf>> {
    progress.start("writing programs and pictures", 0);
    let files = Instant::now();
    pool.install(|| engrave::run::stage_outputs(&mut out, plan, result)).map_err(run_error)?;
    let s = &result.solution;
    let mut report =
        solve_report(plan, &settings.solve, s, pool.current_num_threads(), plan_s, start.elapsed().as_secs_f64());
    report["retime"] = serde_json::to_value(&result.retime)?;
    report["feed_mm_s"] = serde_json::json!(result.nominal_feed_mm_s * result.retime.feed);
    report["feed_nominal_mm_s"] = serde_json::json!(result.nominal_feed_mm_s);
    report["time_s"]["retime"] = serde_json::json!(result.time_retime_s);
    report["time_s"]["files"] = serde_json::json!(files.elapsed().as_secs_f64());
    report["limits"] = serde_json::to_value(settings.limits)?;
    if let Some(b) = &result.baseline {
        report["baseline"] =
            serde_json::json!({ "metrics": b.metrics, "device": b.device_name(), "time_s": b.time_solve_s });
    }
    let written = commit_solution(out, plan, s, &report)?;
    progress.finish();
    Ok(written)
}

fn repose(args: ReposeArgs, given: &ArgMatches) -> Result<ExitCode> {
    let job = args.source.job(given, |f| args.apply(f))?;
    let mut settings = job.run_settings()?;
    settings.solve = args.solver.tuned(settings.solve);
    // `write` writes what `run` writes but the run's recording; --rerun records the session instead.
    settings.rerun = None;
    if args.rerun.is_some() && !cfg!(feature = "rerun") {
        return Err(engrave::run::RunError::NoRerun.into());
    }
    let pool = args.solver.thread_pool()?;
    let progress = Bars::new(args.quiet);
    report_device(&settings.solve, &pool, args.quiet)?;
    let mut session = pool.install(|| Session::start(job, settings.solve.clone(), &progress)).map_err(repose_error)?;
    println!("{}", session.last());
    #[cfg(feature = "rerun")]
    let recording = match &args.rerun {
        Some(path) => Some(engrave::repose::SessionRecording::create(path, &session).map_err(repose_error)?),
        None => None,
    };
    let typed = std::io::stdin().is_terminal();
    if typed {
        eprintln!("type commands, one per line ('help' lists them, 'quit' or end of input ends)");
    }
    let prompt = || {
        if typed {
            eprint!("> ");
        }
    };
    prompt();
    for line in std::io::stdin().lock().lines() {
        let line = line.context("reading commands from stdin")?;
        let command = match RCommand::parse(&line) {
            Ok(Some(command)) => command,
            Ok(None) => {
                prompt();
                continue;
            }
            Err(e) => {
                eprintln!("error: {e}");
                prompt();
                continue;
            }
        };
        let solved = match command {
            RCommand::Change(change) => {
                Some(pool.install(|| session.change(&change, &progress)).map(|r| r.to_string()))
            }
            RCommand::Solve { cold } => Some(pool.install(|| session.resolve(cold, &progress)).map(|r| r.to_string())),
            RCommand::Write(dir) => {
                match write_session(&mut session, dir, &settings, &pool, &progress) {
                    Ok((dir, count)) => println!("wrote {count} files to {}", dir.display()),
                    Err(e) => eprintln!("error: write: {e:#}"),
                }
                None
            }
            RCommand::Show => {
                println!("pose {} (x y z m, roll pitch yaw deg)", PoseText(&session.pose()));
                println!("last {}", session.last());
                None
            }
            RCommand::Help => {
                println!("{}", engrave::repose::HELP);
                None
            }
            RCommand::Quit => break,
        };
        match solved {
            Some(Ok(line)) => {
                println!("{line}");
                #[cfg(feature = "rerun")]
                if let Some(recording) = &recording {
                    if let Err(e) = recording.log(&session) {
                        eprintln!("error: rerun: {e}");
                    }
                }
            }
            // The session kept its pose and solution.
            Some(Err(e)) => eprintln!("error: {e} (the pose stays {})", PoseText(&session.pose())),
            None => {}
        }
        std::io::stdout().flush()?;
        prompt();
    }
    #[cfg(feature = "rerun")]
    if let Some(recording) = recording {
        recording.finish().map_err(repose_error)?;
    }
    Ok(ExitCode::SUCCESS)
}

/// Retimes the session's solution and writes what `run` writes, plus the
/// job at the current pose as job.toml (whose output directory is `dir`,
/// so that `engrave run DIR/job.toml` makes the same files).
fn write_session(
    session: &mut Session,
    dir: Option<PathBuf>,
    settings: &RunSettings,
    pool: &rayon::ThreadPool,
    progress: &Bars,
) -> Result<(PathBuf, usize)> {
    let start = Instant::now();
    let dir = dir.unwrap_or_else(|| session.job().output.dir.clone());
    let mut job = session.job().clone();
    job.output.dir = dir.clone();
    let solution = session.solution().clone();
    let result =
        pool.install(|| engrave::run::finish(session.plan(), settings, solution, progress)).map_err(run_error)?;
    let mut out = OutputSet::new(&dir).map_err(PlanError::from)?;
    out.stage("job.toml", |w| w.write_all(job.to_toml(&dir).as_bytes()))?;
    let plan_s = session.last().plan_s;
    let written = write_run(out, session.plan_mut(), settings, &result, pool, progress, plan_s, start)?;
    Ok((dir, written.len()))
}

fn repose_error(e: ReposeError) -> anyhow::Error {
    match e {
        ReposeError::JobFile(e) => e.into(),
        ReposeError::Plan(e) => e.into(),
        ReposeError::Job(e) => e.into(),
        #[cfg(feature = "rerun")]
        e @ ReposeError::Recording(_) => e.into(),
    }
}

fn search_pose(args: SearchArgs, given: &ArgMatches) -> Result<ExitCode> {
    let job = args.source.job(given, |f| args.apply(f))?;
    let settings = args.solver.tuned(job.run_settings()?.solve);
    let &[jerk, track, margin] = args.score_weights.as_slice() else {
        anyhow::bail!("--score-weights takes 3 numbers J,T,M, got {}", args.score_weights.len());
    };
    let score = ScoreSettings {
        max_position_error_mm: args.max_position_error,
        max_axis_error_deg: args.max_axis_error,
        weights: [jerk, track, margin],
    };
    let nominal = job.part.pose;
    let candidates = match &args.candidates {
        Some(path) => {
            let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
            search::parse_candidates(&text)?
        }
        None => search::grid(&nominal, &args.dx, &args.dy, &args.dz, &args.dyaw),
    };
    let pool = args.solver.thread_pool()?;
    let progress = Bars::new(args.quiet);
    report_device(&settings, &pool, args.quiet)?;
    let plan = Plan::new(job.plan_settings()?, &progress)?;
    let result =
        pool.install(|| search::search(&plan, candidates, &settings, &score, args.compare_single, &progress))?;
    let dir = args.out.clone().unwrap_or_else(|| job.output.dir.clone());
    let mut out = OutputSet::new(&dir).map_err(PlanError::from)?;
    out.stage("search.csv", |w| search::write_csv(w, &result))?;
    let best = result
        .best()
        .map(|best| JobFile { part: PartKeys { pose: best.candidate.pose, ..job.part.clone() }, ..job.clone() });
    if let Some(best) = &best {
        out.stage("best.toml", |w| w.write_all(best.to_toml(&dir).as_bytes()))?;
    }
    let written = out.commit().map_err(PlanError::from)?;
    println!("{}", search::SCORE);
    print!("{}", search::table(&result));
    let b = &result.batch;
    println!(
        "{} candidates planned, {} solved as one batch on {}: {:.3} s ({} LM iterations), initialization {:.3} s",
        result.ranked.len(),
        b.batch,
        result.device,
        b.solve_s,
        b.iterations,
        b.init_s
    );
    if let Some(single) = &result.single {
        println!(
            "the best candidate alone: {:.3} s ({} LM iterations); batch / single = {:.2} for B = {}",
            single.solve_s,
            single.iterations,
            b.solve_s / single.solve_s,
            b.batch
        );
    }
    for path in &written {
        println!("  {}", path.display());
    }
    if best.is_none() {
        eprintln!("no feasible candidate: no best.toml");
        return Ok(ExitCode::from(EXIT_INFEASIBLE));
    }
    Ok(ExitCode::SUCCESS)
}

/// Unwraps a run error so that its exit code is the inner job's, plan's or output's.
fn run_error(e: engrave::run::RunError) -> anyhow::Error {
    use engrave::run::RunError;
    match e {
        RunError::Job(j) => j.into(),
        RunError::Plan(p) => p.into(),
        RunError::Output(o) => o.into(),
        other => other.into(),
    }
}

fn report_device(settings: &SolveSettings, pool: &rayon::ThreadPool, quiet: bool) -> Result<()> {
    let on_gpu = job::use_gpu(settings)?;
    if !quiet {
        match job::gpu() {
            Ok(gpu) if on_gpu => eprintln!("device: gpu, {} ({})", gpu.name(), gpu.arch()),
            Err(why) if settings.device == DeviceChoice::Auto => {
                eprintln!("device: cpu ({} threads); {why}", pool.current_num_threads())
            }
            _ => eprintln!("device: cpu ({} threads)", pool.current_num_threads()),
        }
    }
    Ok(())
}

/// Stages the joints, the report and the plan's files beside what `out`
/// already holds, and writes them all.
fn commit_solution(
    mut out: OutputSet,
    plan: &mut Plan,
    solution: &Solution,
    report: &serde_json::Value,
) -> Result<Vec<PathBuf>> {
    stage_joints(&mut out, plan, solution)?;
    out.stage("report.json", |w| {
        serde_json::to_writer_pretty(&mut *w, report)?;
        writeln!(w)
    })?;
    plan.stage_outputs(&mut out)?;
    Ok(out.commit().map_err(PlanError::from)?)
}

fn stage_joints(out: &mut OutputSet, plan: &Plan, solution: &Solution) -> Result<()> {
    let n = solution.dofs;
    out.stage("joints.npy", |w| engrave::report::write_npy(w, &solution.q, n))?;
    let names = plan.chain.joint_names();
    out.stage("joints.csv", |w| engrave::report::write_joints_csv(w, &names, &solution.q, plan.settings.dt))?;
    Ok(())
}

fn solve_report(
    plan: &Plan,
    settings: &SolveSettings,
    s: &Solution,
    threads: usize,
    plan_s: f64,
    total_s: f64,
) -> serde_json::Value {
    serde_json::json!({
        "frames": s.frames,
        "image_frames": plan.raster.pixels(),
        "dofs": s.dofs,
        "backend": s.backend,
        "device": if s.gpu.is_some() { "gpu" } else { "cpu" },
        "device_name": s.device_name(),
        "device_bytes_peak": s.gpu.as_ref().map(|g| g.device_bytes_peak),
        "gpu": s.gpu,
        "threads": threads,
        "iterations": s.lm.iterations,
        "cost_trace": s.lm.cost_trace.iter().map(|c| c[0]).collect::<Vec<_>>(),
        "accepted": s.lm.accepted.iter().map(|a| a[0]).collect::<Vec<_>>(),
        "damping": s.lm.damping.iter().map(|d| d[0]).collect::<Vec<_>>(),
        "final_cost": s.final_cost,
        "time_s": {
            "plan": plan_s,
            "init": s.time_init_s,
            "solve": s.time_solve_s,
            "assemble": s.lm.time_assemble_s,
            "factor_solve": s.lm.time_solve_s,
            "evaluate": s.lm.time_evaluate_s,
            "compile": s.gpu.as_ref().map(|g| g.compile_s),
            "cold": s.gpu.as_ref().map(|g| g.cold_s),
            "steady": s.gpu.as_ref().and_then(|g| g.steady_s),
            "total": total_s,
        },
        "peak_rss_bytes": engrave::report::peak_rss_bytes(),
        "metrics": s.metrics,
        "weights": settings.weights,
        "raster": plan.raster,
        "overscan": plan.settings.overscan,
    })
}

fn bench(args: BenchArgs, given: &ArgMatches) -> Result<ExitCode> {
    let job = sample_job(given, &args.job, Some(&args.solver))?;
    let plan = job.plan_settings()?;
    let mut settings = args.solver.tuned(job.run_settings()?.solve);
    settings.steady_repeats = args.repeats;
    settings.steady_warmups = args.warmups;
    let pool = args.solver.thread_pool()?;
    match job::gpu() {
        Ok(gpu) if settings.device != DeviceChoice::Cpu => println!("device: gpu, {} ({})", gpu.name(), gpu.arch()),
        Err(why) if settings.device == DeviceChoice::Auto => {
            println!("device: cpu ({} threads); {why}", pool.current_num_threads())
        }
        _ => println!("device: cpu ({} threads)", pool.current_num_threads()),
    }
    let rows = if args.horizons.is_empty() {
        pool.install(|| bench_rasters(&args, &plan, &settings))?
    } else {
        pool.install(|| bench_sweep(&args, &plan, &settings))?
    };
    let mut out =
        OutputSet::new(args.json.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(std::path::Path::new(".")))?;
    let name = args.json.file_name().and_then(|n| n.to_str()).unwrap_or("bench.json").to_string();
    out.stage(&name, |w| {
        serde_json::to_writer_pretty(&mut *w, &rows)?;
        writeln!(w)
    })?;
    out.commit()?;
    Ok(ExitCode::SUCCESS)
}

fn ms(seconds: Option<f64>) -> String {
    seconds.map_or("-".into(), |s| format!("{:.2}", 1e3 * s))
}

fn bench_rasters(args: &BenchArgs, plan: &PlanSettings, settings: &SolveSettings) -> Result<Vec<serde_json::Value>> {
    let mut rows = Vec::new();
    println!(
        "{:>10} {:>9} {:>9} {:>9} {:>8} {:>9} {:>10} {:>10} {:>9} {:>10} {:>10} {:>9} {:>8} {:>10} {:>8}",
        "raster",
        "frames",
        "backend",
        "time_s",
        "ms/iter",
        "rss_MiB",
        "pos_mean",
        "pos_max",
        "axis_max",
        "qdd_peak",
        "qddd_max",
        "compile_s",
        "cold_s",
        "steady_ms",
        "dev_MiB"
    );
    for size in &args.sizes {
        let plan = Plan::new(PlanSettings { raster: Some(*size), ..plan.clone() }, &engrave::progress::Silent)?;
        for &backend in &args.backends {
            let s = SolveSettings { backend, ..settings.clone() };
            let start = Instant::now();
            let solution = solve_plan(&plan, &s, &engrave::progress::Silent)?;
            if let Some(g) = &solution.gpu {
                eprintln!(
                    "  {size} {backend}: {:.2} s in all: init {:.2} s, compile {:.2} s, cold {:.3} s, steady {} ms",
                    start.elapsed().as_secs_f64(),
                    solution.time_init_s,
                    g.compile_s,
                    g.cold_s,
                    ms(g.steady_s)
                );
            }
            let m = &solution.metrics;
            let per_iter = 1e3 * solution.time_solve_s / solution.lm.iterations.max(1) as f64;
            let rss = engrave::report::peak_rss_bytes().unwrap_or(0) as f64 / (1 << 20) as f64;
            let g = solution.gpu.as_ref();
            println!(
                "{:>10} {:>9} {:>9} {:>9.3} {:>8.1} {:>9.0} {:>10.5} {:>10.5} {:>9.4} {:>10.3} {:>10.1} {:>9} {:>8} {:>10} {:>8}",
                size.to_string(),
                solution.frames,
                backend.to_string(),
                solution.time_solve_s,
                per_iter,
                rss,
                m.image.pos_err_mm.mean,
                m.image.pos_err_mm.max,
                m.image.axis_err_deg.max,
                m.all.qdd_peak,
                m.all.qddd_max,
                g.map_or("-".into(), |g| format!("{:.3}", g.compile_s)),
                g.map_or("-".into(), |g| format!("{:.3}", g.cold_s)),
                ms(g.and_then(|g| g.steady_s)),
                g.map_or("-".into(), |g| format!("{:.0}", g.device_bytes_peak as f64 / (1 << 20) as f64)),
            );
            rows.push(serde_json::json!({
                "raster": size, "frames": solution.frames, "backend": backend, "device": solution.device_name(),
                "threads": rayon::current_num_threads(), "time_s": solution.time_solve_s,
                "ms_per_iteration": per_iter, "iterations": solution.lm.iterations,
                "final_cost": solution.final_cost, "cost_trace": solution.lm.cost_trace.iter().map(|c| c[0]).collect::<Vec<_>>(),
                "peak_rss_bytes": engrave::report::peak_rss_bytes(), "metrics": m, "gpu": solution.gpu,
            }));
        }
    }
    Ok(rows)
}

/// Horizon x batch sweep on windows of one program.
fn bench_sweep(args: &BenchArgs, plan: &PlanSettings, settings: &SolveSettings) -> Result<Vec<serde_json::Value>> {
    let size = *args.sizes.first().context("--horizons needs a raster (--sizes)")?;
    let plan = Plan::new(PlanSettings { raster: Some(size), ..plan.clone() }, &engrave::progress::Silent)?;
    engrave::with_dofs!(plan.chain.dofs(), sweep_fixed(args, settings, &plan))
}

fn sweep_fixed<const N: usize>(
    args: &BenchArgs,
    settings: &SolveSettings,
    plan: &Plan,
) -> Result<Vec<serde_json::Value>> {
    let (problem, rest) = job::build_problem::<N>(plan, &settings.weights)?;
    let q = engrave::solve::initialize(&problem, job::layout(plan), &rest);
    println!(
        "{:>7} {:>5} {:>9} {:>9} {:>11} {:>10} {:>12} {:>8}",
        "T", "B", "backend", "device", "steady_ms", "ms/iter", "final_cost", "dev_MiB"
    );
    let mut rows = Vec::new();
    for &horizon in &args.horizons {
        for &batch in &args.batches {
            let (windows, q0) = job::windows(&problem, &q, horizon, batch).with_context(|| {
                format!("T = {horizon} does not fit the {} frames of the program", problem.frames())
            })?;
            for &backend in &args.backends {
                let s = SolveSettings { backend, ..settings.clone() };
                let row = sweep_case(&s, &windows, &q0, &rest)?;
                println!(
                    "{:>7} {:>5} {:>9} {:>9} {:>11} {:>10} {:>12.5e} {:>8}",
                    horizon,
                    batch,
                    backend.to_string(),
                    row.device,
                    ms(Some(row.seconds)),
                    ms(Some(row.seconds / row.iterations.max(1) as f64)),
                    row.final_cost,
                    row.device_bytes.map_or("-".into(), |b| format!("{:.0}", b as f64 / (1 << 20) as f64)),
                );
                rows.push(serde_json::json!({
                    "horizon": horizon, "batch": batch, "backend": backend, "device": row.device,
                    "steady_s": row.seconds, "iterations": row.iterations, "final_cost": row.final_cost,
                    "device_bytes_peak": row.device_bytes, "samples_s": row.samples,
                    "spike_segments": row.spike_segments,
                }));
            }
        }
    }
    Ok(rows)
}

struct SweepRow {
    device: String,
    seconds: f64,
    iterations: usize,
    final_cost: f64,
    device_bytes: Option<usize>,
    samples: Vec<f64>,
    spike_segments: Option<[usize; 2]>,
}

fn sweep_case<const N: usize>(
    settings: &SolveSettings,
    problem: &engrave::problem::Problem<N>,
    q0: &[f64],
    rest: &nalgebra::SVector<f64, N>,
) -> Result<SweepRow> {
    let total = |costs: &[f64]| costs.iter().sum::<f64>();
    if job::use_gpu(settings)? {
        let gpu = job::gpu()?;
        if settings.backend == Backend::Perframe {
            let (_, costs, seconds) = engrave::solve::gpu::per_frame_baseline(gpu, problem, rest, 16)?;
            return Ok(SweepRow {
                device: "gpu".into(),
                seconds,
                iterations: 1,
                final_cost: total(&costs),
                device_bytes: None,
                samples: vec![seconds],
                spike_segments: None,
            });
        }
        let (_, report, run) = job::run_gpu(problem, q0, settings)?;
        return Ok(SweepRow {
            device: "gpu".into(),
            seconds: run.steady_s.unwrap_or(run.cold_s),
            iterations: report.iterations,
            final_cost: total(report.final_cost()),
            device_bytes: Some(run.device_bytes_peak),
            samples: run.steady_samples_s,
            spike_segments: run.spike_segments,
        });
    }
    let start = Instant::now();
    let (iterations, final_cost) = if settings.backend == Backend::Perframe {
        let (_, costs) = engrave::solve::per_frame_baseline(problem, rest, &engrave::progress::Silent);
        (1, total(&costs))
    } else {
        let mut q = q0.to_vec();
        let mut solver = job::cpu_solver(settings, problem)?;
        let report = engrave::solve::levenberg_marquardt(
            problem,
            &mut q,
            solver.as_mut(),
            &settings.lm,
            &engrave::progress::Silent,
        )?;
        (report.iterations, total(report.final_cost()))
    };
    let seconds = start.elapsed().as_secs_f64();
    Ok(SweepRow {
        device: "cpu".into(),
        seconds,
        iterations,
        final_cost,
        device_bytes: None,
        samples: vec![seconds],
        spike_segments: None,
    })
}

fn make_dome(args: DomeArgs) -> Result<ExitCode> {
    let (width, depth) = args
        .size
        .split_once(['x', 'X'])
        .and_then(|(w, d)| Some((w.trim().parse::<f64>().ok()?, d.trim().parse::<f64>().ok()?)))
        .with_context(|| format!("--size '{}' is not WIDTHxDEPTH in metres (e.g. 0.40x0.32)", args.size))?;
    let dome = Dome {
        radius: args.radius,
        width,
        depth,
        cells_x: args.cells.width as usize,
        cells_y: args.cells.height as usize,
    };
    let mesh = dome.mesh()?;
    let mut out = OutputSet::new(&args.out)?;
    out.stage("dome.obj", |w| mesh.write_obj(w))?;
    out.stage("dome.stl", |w| mesh.write_stl(w))?;
    for path in out.commit()? {
        println!("wrote {} ({} triangles)", path.display(), mesh.triangles.len());
    }
    Ok(ExitCode::SUCCESS)
}

fn make_images(args: ImagesArgs) -> Result<ExitCode> {
    let mut out = OutputSet::new(&args.out)?;
    let images = [
        ("engrave-sample.png", engrave::sample::engraving_sample(1152, 912)),
        ("calibration.png", engrave::sample::calibration_chart(576, 456)),
    ];
    for (name, img) in &images {
        out.stage(name, |w| engrave::report::write_png(img, w))?;
    }
    for path in out.commit()? {
        println!("wrote {}", path.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// indicatif bars on stderr, hidden when stderr is not a terminal or with --quiet.
struct Bars {
    quiet: bool,
    bar: Mutex<Option<ProgressBar>>,
}

impl Bars {
    fn new(quiet: bool) -> Self {
        Self { quiet, bar: Mutex::new(None) }
    }

    fn target(&self) -> ProgressDrawTarget {
        if self.quiet { ProgressDrawTarget::hidden() } else { ProgressDrawTarget::stderr() }
    }

    fn replace(&self, bar: ProgressBar) {
        let mut slot = self.bar.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(old) = slot.replace(bar) {
            old.finish_and_clear();
        }
    }

    fn spinner(&self, message: &str) {
        let bar = ProgressBar::with_draw_target(None, self.target());
        bar.set_message(message.to_string());
        bar.enable_steady_tick(std::time::Duration::from_millis(120));
        self.replace(bar);
    }
}

impl Progress for Bars {
    fn start(&self, stage: &str, total: u64) {
        if total == 0 {
            return self.spinner(stage);
        }
        let bar = ProgressBar::with_draw_target(Some(total), self.target());
        bar.set_style(
            ProgressStyle::with_template("{prefix:>12} [{bar:40}] {pos}/{len} rows ({eta})")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        bar.set_prefix(stage.to_string());
        self.replace(bar);
    }

    fn advance(&self, done: u64) {
        if let Some(bar) = self.bar.lock().unwrap_or_else(|e| e.into_inner()).as_ref() {
            bar.set_position(done);
        }
    }

    fn finish(&self) {
        if let Some(bar) = self.bar.lock().unwrap_or_else(|e| e.into_inner()).take() {
            bar.finish_and_clear();
        }
    }
}
