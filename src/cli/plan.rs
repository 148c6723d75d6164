//! `engrave plan`: the toolpath's targets and the files that describe them.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use clap::{ArgMatches, Args};

use engrave::config::SAMPLE_OUTPUT_DIR;
use engrave::pipeline::{Plan, PlanError, PlanSettings};
use engrave::progress::Progress;

use super::Failure;
use super::args::{Flags, JobArgs, JobSource, job_folder, value};
use super::bars::Bars;

#[derive(Args)]
pub struct PlanArgs {
    #[command(flatten)]
    pub source: JobSource,
    #[command(flatten)]
    pub job: JobArgs,
    /// Output directory (created if missing; files are replaced atomically)
    #[arg(long, value_name = "DIR", default_value = SAMPLE_OUTPUT_DIR)]
    pub out: PathBuf,
    /// No progress bars or summary
    #[arg(long, short)]
    pub quiet: bool,
}

pub fn plan(args: PlanArgs, given: &ArgMatches) -> Result<ExitCode, Failure> {
    let start = Instant::now();
    let job = args.source.job(given, |f: &mut Flags| {
        args.job.apply(f)?;
        Ok(f.set("out", value(&args.out))?)
    })?;
    let mut out = job_folder(&job, "plan", &job.output.dir, &args.source.inputs())?;
    let progress = Bars::new(args.quiet);
    let mut plan = Plan::new_in(PlanSettings::of(&job)?, &job.output.dir, &progress)?;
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
