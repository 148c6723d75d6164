//! `engrave solve`: plan, then solve the whole program at once; joints and report.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use clap::{ArgMatches, Args};

use engrave::config::SAMPLE_OUTPUT_DIR;
use engrave::pipeline::{self, Plan, PlanSettings, Report, SolveSettings};
use engrave::progress::Progress;

use super::Failure;
use super::args::{Flags, JobArgs, JobSource, SolverArgs, TableArgs, job_folder, thread_pool, value};
use super::bars::Bars;

#[derive(Args)]
pub struct SolveArgs {
    #[command(flatten)]
    pub source: JobSource,
    #[command(flatten)]
    pub job: JobArgs,
    #[command(flatten)]
    pub solver: SolverArgs,
    #[command(flatten)]
    pub tables: TableArgs,
    /// Output directory (created if missing; files are replaced atomically)
    #[arg(long, value_name = "DIR", default_value = SAMPLE_OUTPUT_DIR)]
    pub out: PathBuf,
    /// No progress bars or summary
    #[arg(long, short)]
    pub quiet: bool,
}

pub fn solve(args: SolveArgs, given: &ArgMatches) -> Result<ExitCode, Failure> {
    let start = Instant::now();
    let job = args.source.job(given, |f: &mut Flags| {
        args.job.apply(f)?;
        args.solver.apply(f)?;
        args.tables.apply(f)?;
        Ok(f.set("out", value(&args.out))?)
    })?;
    let settings = SolveSettings::of(&job)?;
    let out = job_folder(&job, "solve", &job.output.dir, &args.source.inputs())?;
    let pool = thread_pool(&job)?;
    let progress = Bars::new(args.quiet);
    // The device opens while the job is planned; one that cannot run the job is told before the solve.
    pipeline::open_device_beside(settings.backend, settings.device);
    let setup_s = start.elapsed().as_secs_f64();
    let (mut plan, plan_s) = {
        let t = Instant::now();
        (Plan::new_in(PlanSettings::of(&job)?, &job.output.dir, &progress)?, t.elapsed().as_secs_f64())
    };
    print_device(&settings, &pool, args.quiet)?;
    let solution = pool.install(|| pipeline::solve_plan(&plan, &settings, &progress))?;
    progress.spinner("writing outputs");
    let mut report = Report::new(&plan, &settings, &solution, pool.current_num_threads(), plan_s, start);
    report.time_s.setup = Some(setup_s);
    let written = pipeline::write_solve(out, &mut plan, &solution, &report, job.output.csv_tables)?;
    progress.finish();
    if !args.quiet {
        for line in solution.verdict.lines() {
            println!("{line}");
        }
        let m = &solution.metrics;
        println!(
            "solved {} frames x {} joints with {} on {} in {:.2} s ({} LM iterations, {}); image: pos err mean {:.3e} mm max {:.3e} mm, axis err mean {:.3e} deg max {:.3e} deg; all: qdd peak {:.3} rad/s^2, qddd max {:.1} rad/s^3, limit margin {:.3} rad",
            solution.frames,
            solution.dofs,
            solution.backend,
            solution.device_name(),
            solution.time_solve_s,
            solution.lm.iterations,
            solution.lm.stop.describe(),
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
    Failure::strict(&job, &solution.verdict)?;
    Ok(ExitCode::SUCCESS)
}

/// Says on stderr where the solve runs.
pub fn print_device(settings: &SolveSettings, pool: &rayon::ThreadPool, quiet: bool) -> Result<(), Failure> {
    let line = pipeline::describe_device(settings.backend, settings.device, pool.current_num_threads())?;
    if !quiet {
        eprintln!("{line}");
    }
    Ok(())
}
