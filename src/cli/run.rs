//! `engrave run`, the main job: plan, solve, retime, and write the
//! programs, pictures, report and the job itself.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use clap::{ArgMatches, Args};

use engrave::config::JobFile;
use engrave::pipeline::{self, Plan, PlanSettings, Report, RunOutput, RunSettings};
use engrave::progress::Progress;
use engrave::report::OutputSet;
use engrave::retime::JointUtilisation;

use super::Failure;
use super::args::{Flags, JobArgs, JobSource, ProgramArgs, SolverArgs, job_folder, thread_pool, value};
use super::bars::Bars;
use super::solve::print_device;

#[derive(Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub source: JobSource,
    /// Write the job (the job file or the sample, with the flags and --set applied) to FILE as commented
    /// TOML and exit without solving
    #[arg(long, value_name = "FILE")]
    pub write_job: Option<PathBuf>,
    #[command(flatten)]
    pub job: JobArgs,
    #[command(flatten)]
    pub solver: SolverArgs,
    #[command(flatten)]
    pub program: ProgramArgs,
    /// Write a rerun recording (workpiece, toolpath coloured by jerk, robot and tool over time, joint
    /// curves) to FILE.rrd; needs a build with `--features rerun`
    #[arg(long, value_name = "FILE.rrd")]
    pub rerun: Option<PathBuf>,
    /// No progress bars or summary
    #[arg(long, short)]
    pub quiet: bool,
}

impl RunArgs {
    fn apply(&self, f: &mut Flags) -> Result<(), Failure> {
        self.job.apply(f)?;
        self.solver.apply(f)?;
        self.program.apply(f)?;
        f.set("rerun", value(&self.rerun))?;
        Ok(())
    }
}

pub fn run(args: RunArgs, given: &ArgMatches) -> Result<ExitCode, Failure> {
    let start = Instant::now();
    let job = args.source.job(given, |f| args.apply(f))?;
    if let Some(path) = &args.write_job {
        write_job(&job, path)?;
        if !args.quiet {
            println!("wrote {}", path.display());
        }
        return Ok(ExitCode::SUCCESS);
    }
    let settings = RunSettings::of(&job)?;
    let out = job_folder(&job, "run", &job.output.dir, &args.source.inputs())?;
    // Before planning: a robot without rate limits is told at once which to give.
    pipeline::check_rate_limits(&job)?;
    let out_dir = &job.output.dir;
    let pool = thread_pool(&job)?;
    let progress = Bars::new(args.quiet);
    // The device opens while the job is planned; one that cannot run the job is told before the solve.
    pipeline::open_device_beside(settings.solve.backend, settings.solve.device);
    let setup_s = start.elapsed().as_secs_f64();
    let (mut plan, plan_s) = {
        let t = Instant::now();
        (Plan::new_in(PlanSettings::of(&job)?, &job.output.dir, &progress)?, t.elapsed().as_secs_f64())
    };
    print_device(&settings.solve, &pool, args.quiet)?;
    let result = pool.install(|| pipeline::run(&plan, &settings, &progress))?;
    let mut report = Report::new(&plan, &settings.solve, &result.solution, pool.current_num_threads(), plan_s, start);
    report.time_s.setup = Some(setup_s);
    let written = pool.install(|| pipeline::write_run(out, &job, &mut plan, &settings, &result, report, &progress))?;
    #[cfg(feature = "rerun")]
    if let Some(path) = &settings.rerun {
        progress.start("writing the rerun recording", 0);
        pool.install(|| pipeline::write_recording(path, &plan, &result))?;
    }
    progress.finish();
    if !args.quiet {
        print_summary(&result, out_dir);
        for path in written {
            println!("  {}", path.display());
        }
    }
    Failure::strict(&job, &result.solution.verdict)?;
    Ok(ExitCode::SUCCESS)
}

/// What a run made: the verdict, then three lines of figures.
pub fn print_summary(result: &RunOutput, out_dir: &Path) {
    let s = &result.solution;
    for line in s.verdict.lines() {
        println!("{line}");
    }
    let m = &s.metrics;
    let r = &result.retime;
    println!(
        "{} frames, {} on {}, solved in {:.2} s ({} LM iterations, {}); program {:.1} min, {} samples at {} Hz",
        s.frames,
        s.backend,
        s.device_name(),
        s.time_solve_s,
        s.lm.iterations,
        s.lm.stop.describe(),
        r.duration_s / 60.0,
        r.samples,
        r.rate
    );
    println!(
        "tracking in the image: position max {:.2e} mm, axis max {:.2e} deg; peak jerk {:.1} rad/s^3, peak acceleration {:.2} rad/s^2",
        m.image.pos_err_mm.max, m.image.axis_err_deg.max, m.all.qddd_max, m.all.qdd_peak
    );
    let peak = |f: fn(&JointUtilisation) -> f64| r.utilisation.iter().map(f).fold(0.0, f64::max);
    println!(
        "limit use (peak over joints): velocity {:.0}%, acceleration {:.0}%, jerk {:.0}%; files in {}",
        100.0 * peak(|u| u.velocity),
        100.0 * peak(|u| u.acceleration),
        100.0 * peak(|u| u.jerk),
        out_dir.display()
    );
}

/// Writes the job as commented TOML to `path`, atomically.
fn write_job(job: &JobFile, path: &Path) -> Result<(), Failure> {
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let Some(name) = path.file_name().map(|n| n.to_string_lossy().into_owned()) else {
        let error = anyhow::anyhow!("cannot write {}: not a file name", path.display());
        return Err(Failure::new(engrave::ErrorKind::Output, error));
    };
    let text = job.to_toml(dir);
    let mut out = OutputSet::new(dir)?;
    out.stage(&name, |w| w.write_all(text.as_bytes()))?;
    out.commit()?;
    Ok(())
}
