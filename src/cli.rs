//! The `engrave` command line: argument parsing, progress bars, exit codes.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use engrave::part::{Dome, Pose};
use engrave::plan::{FailureKind, Plan, PlanError, PlanSettings, SAMPLE_POSE};
use engrave::progress::Progress;
use engrave::report::OutputSet;
use engrave::toolpath::{PowerRange, Raster};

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
    /// Write the sample domed panel mesh (spherical cap) as OBJ and STL
    MakeDome(DomeArgs),
    /// Draw the sample images (engrave-sample.png 1152x912, calibration.png 576x456)
    MakeImages(ImagesArgs),
}

#[derive(Args, Clone)]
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
    #[arg(long, value_name = "LINK", default_value = "tool")]
    tip: String,
    /// Resample the image to WIDTHxHEIGHT pixels (one frame per pixel) [default: the image's size]
    #[arg(long, value_name = "WxH")]
    raster: Option<Raster>,
    /// Overscan frames beyond each row end, on both sides (power 0, for the turnaround)
    #[arg(long, value_name = "N", default_value_t = 0)]
    overscan: u32,
    /// Process value range MIN,MAX in [0,1]: white pixels get MIN, black pixels MAX
    #[arg(long, value_name = "MIN,MAX", default_value = "0,1")]
    power: PowerRange,
    /// Give light pixels more power instead of dark ones
    #[arg(long)]
    invert: bool,
    /// Frame rate in Hz (one frame per pixel)
    #[arg(long, value_name = "HZ", default_value_t = 120.0)]
    rate: f64,
}

impl JobArgs {
    fn settings(&self) -> PlanSettings {
        let sample = PlanSettings::sample();
        PlanSettings {
            robot: self.robot.clone().unwrap_or(sample.robot),
            base: self.base.clone(),
            tip: self.tip.clone(),
            part: self.part.clone().unwrap_or(sample.part),
            pose: self.pose,
            image: self.image.clone().unwrap_or(sample.image),
            raster: self.raster,
            power: self.power,
            invert: self.invert,
            overscan: self.overscan,
            dt: 1.0 / self.rate,
        }
    }
}

#[derive(Args)]
struct PlanArgs {
    #[command(flatten)]
    job: JobArgs,
    /// Output directory (created if missing; files are replaced atomically)
    #[arg(long, value_name = "DIR", default_value = "out")]
    out: PathBuf,
    /// No progress bars or summary
    #[arg(long, short)]
    quiet: bool,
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
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let code = if e.use_stderr() { EXIT_USAGE } else { 0 };
            e.print()?;
            return Ok(ExitCode::from(code));
        }
    };
    match cli.command {
        Command::Plan(args) => plan(args),
        Command::MakeDome(args) => make_dome(args),
        Command::MakeImages(args) => make_images(args),
    }
}

/// Maps an error to its documented exit code.
pub fn exit_code(error: &anyhow::Error) -> ExitCode {
    let code = match error.downcast_ref::<PlanError>().map(PlanError::kind) {
        Some(FailureKind::Input) => EXIT_INPUT,
        Some(FailureKind::Infeasible) => EXIT_INFEASIBLE,
        Some(FailureKind::Output) => EXIT_OUTPUT,
        None if error
            .downcast_ref::<engrave::report::OutputError>()
            .is_some() =>
        {
            EXIT_OUTPUT
        }
        None => EXIT_FAILURE,
    };
    ExitCode::from(code)
}

fn plan(args: PlanArgs) -> Result<ExitCode> {
    let start = Instant::now();
    let progress = Bars::new(args.quiet);
    let mut plan = Plan::new(args.job.settings(), &progress)?;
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

fn make_dome(args: DomeArgs) -> Result<ExitCode> {
    let (width, depth) = args
        .size
        .split_once(['x', 'X'])
        .and_then(|(w, d)| Some((w.trim().parse::<f64>().ok()?, d.trim().parse::<f64>().ok()?)))
        .with_context(|| {
            format!(
                "--size '{}' is not WIDTHxDEPTH in metres (e.g. 0.40x0.32)",
                args.size
            )
        })?;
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
        println!(
            "wrote {} ({} triangles)",
            path.display(),
            mesh.triangles.len()
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn make_images(args: ImagesArgs) -> Result<ExitCode> {
    let mut out = OutputSet::new(&args.out)?;
    let images = [
        (
            "engrave-sample.png",
            engrave::sample::engraving_sample(1152, 912),
        ),
        (
            "calibration.png",
            engrave::sample::calibration_chart(576, 456),
        ),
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
        Self {
            quiet,
            bar: Mutex::new(None),
        }
    }

    fn target(&self) -> ProgressDrawTarget {
        if self.quiet {
            ProgressDrawTarget::hidden()
        } else {
            ProgressDrawTarget::stderr()
        }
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
