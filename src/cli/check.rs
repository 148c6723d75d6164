//! `engrave check`: the verdict on a joints file against a job, without solving.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{ArgMatches, Args};

use engrave::ErrorKind;
use engrave::pipeline::{self, Plan, PlanSettings, Tolerance};
use engrave::progress::Progress;
use engrave::report;

use super::Failure;
use super::args::{Flags, JobArgs, JobSource};
use super::bars::Bars;

#[derive(Args)]
pub struct CheckArgs {
    #[command(flatten)]
    pub source: JobSource,
    #[command(flatten)]
    pub job: JobArgs,
    /// Joint path to check: float64 .npy of frames x joints in rad, as `solve` writes joints.npy
    #[arg(long, value_name = "FILE.npy")]
    pub joints: PathBuf,
    /// Also draw the clearance per frame into this PNG (nothing else is written)
    #[arg(long, value_name = "FILE.png")]
    pub picture: Option<PathBuf>,
    /// No progress bars
    #[arg(long, short)]
    pub quiet: bool,
}

pub fn check(args: CheckArgs, given: &ArgMatches) -> Result<ExitCode, Failure> {
    let job = args.source.job(given, |f: &mut Flags| args.job.apply(f))?;
    let progress = Bars::new(args.quiet);
    let plan = Plan::new(PlanSettings::of(&job)?, &progress)?;
    let (q, columns) = report::read_npy(&args.joints).map_err(|e| Failure::new(ErrorKind::Input, e))?;
    let verdict = pipeline::check_joints(&plan, &q, columns, Tolerance::of(&job.tolerance))
        .map_err(|e| Failure::new(engrave::error::Kinded::kind(&e), e))?;
    progress.finish();
    for line in verdict.lines() {
        println!("{line}");
    }
    if let (Some(path), Some(c)) = (&args.picture, &verdict.clearance) {
        let picture = c.picture(&plan.toolpath.map);
        picture.save(path).map_err(|e| Failure::new(ErrorKind::Output, e))?;
        println!("  {}", path.display());
    }
    // A check is a verdict: a program that fails it exits 4.
    match verdict.failure() {
        Some(what) => {
            Err(Failure::new(ErrorKind::Infeasible, anyhow::anyhow!("the joint path fails the check: {what}")))
        }
        None => Ok(ExitCode::SUCCESS),
    }
}
