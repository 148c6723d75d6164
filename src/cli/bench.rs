//! `engrave bench`: raster sizes x backends, or the horizon x batch sweep,
//! with the benchmark protocol (fixed iterations, timed GPU replays).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{ArgMatches, Args};
use serde_json::Value;

use engrave::pipeline::bench::{self, RasterRow, SweepCases, SweepRow};
use engrave::pipeline::{self, PlanSettings, Solution, SolveSettings};
use engrave::report::OutputSet;
use engrave::solve::{Backend, LmSettings, Replays};
use engrave::toolpath::Raster;

use super::Failure;
use super::args::{Flags, JobArgs, JobSource, SolverArgs, thread_pool};

#[derive(Args)]
pub struct BenchArgs {
    #[command(flatten)]
    pub source: JobSource,
    #[command(flatten)]
    pub job: JobArgs,
    #[command(flatten)]
    pub solver: SolverArgs,
    /// Raster sizes to time
    #[arg(long, value_name = "WxH,...", value_delimiter = ',', default_value = "64x48,288x228")]
    pub sizes: Vec<Raster>,
    /// Backends to time, in the same run
    #[arg(long, value_name = "NAME,...", value_delimiter = ',', default_value = "direct,spike,pcg,perframe")]
    pub backends: Vec<Backend>,
    /// Write the results as JSON here
    #[arg(long, value_name = "FILE", default_value = "bench.json")]
    pub json: PathBuf,
    /// GPU: warm graph replays timed per case (the median is reported)
    #[arg(long, value_name = "N", default_value_t = 10)]
    pub repeats: usize,
    /// GPU: untimed replays before the timed ones
    #[arg(long, value_name = "N", default_value_t = 3)]
    pub warmups: usize,
    /// Sweep: trajectory lengths T (frames) cut from the first raster's program, solved as batches of
    /// every --batches size
    #[arg(long, value_name = "T,...", value_delimiter = ',')]
    pub horizons: Vec<usize>,
    /// Sweep: batch sizes B
    #[arg(long, value_name = "B,...", value_delimiter = ',', default_value = "4")]
    pub batches: Vec<usize>,
}

pub fn bench(args: BenchArgs, given: &ArgMatches) -> Result<ExitCode, Failure> {
    let job = args.source.job(given, |f: &mut Flags| {
        args.job.apply(f)?;
        args.solver.apply(f)
    })?;
    let plan = PlanSettings::of(&job)?;
    let mut settings = SolveSettings::of(&job)?;
    // The protocol runs every iteration of the paper's LM; a tolerance, and
    // with it the solve `run` does (backtracking and damping as the job
    // says), only where asked for here.
    settings.lm.tolerance = args.solver.tol.filter(|&t| t > 0.0);
    if settings.lm.tolerance.is_none() {
        settings.lm = LmSettings { iterations: settings.lm.iterations, ..LmSettings::default() };
    }
    settings.replays = Some(Replays { warmups: args.warmups, repeats: args.repeats });
    let pool = thread_pool(&job)?;
    println!("{}", pipeline::describe_device(Backend::Spike, settings.device, pool.current_num_threads())?);
    let rows = if args.horizons.is_empty() {
        pool.install(|| bench_rasters(&args, &plan, &settings))?
    } else {
        pool.install(|| bench_sweep(&args, &plan, &settings))?
    };
    let dir = args.json.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let mut out = OutputSet::new(dir)?;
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

fn bench_rasters(args: &BenchArgs, plan: &PlanSettings, settings: &SolveSettings) -> Result<Vec<Value>, Failure> {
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
    let mut print = |row: &RasterRow, solution: &Solution, wall_s: f64| {
        if let Some(g) = &row.gpu {
            eprintln!(
                "  {} {}: {wall_s:.2} s in all: init {:.2} s, compile {:.2} s, cold {:.3} s, steady {} ms",
                row.raster,
                row.backend,
                solution.time_init_s,
                g.compile_s,
                g.cold_s,
                ms(g.steady_s)
            );
        }
        let m = &row.metrics;
        let rss = row.peak_rss_bytes.unwrap_or(0) as f64 / (1 << 20) as f64;
        let g = row.gpu.as_ref();
        println!(
            "{:>10} {:>9} {:>9} {:>9.3} {:>8.1} {:>9.0} {:>10.5} {:>10.5} {:>9.4} {:>10.3} {:>10.1} {:>9} {:>8} {:>10} {:>8}",
            row.raster.to_string(),
            row.frames,
            row.backend.to_string(),
            row.time_s,
            row.ms_per_iteration,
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
    };
    for &size in &args.sizes {
        for row in bench::rasters(plan, size, &args.backends, settings, &mut print)? {
            rows.push(serde_json::to_value(&row).map_err(anyhow::Error::from)?);
        }
    }
    Ok(rows)
}

/// Horizon x batch sweep on windows of one program.
fn bench_sweep(args: &BenchArgs, plan: &PlanSettings, settings: &SolveSettings) -> Result<Vec<Value>, Failure> {
    let Some(&size) = args.sizes.first() else {
        return Err(Failure::usage("--horizons needs a raster (--sizes)".into()));
    };
    for (flag, values) in [("--horizons", &args.horizons), ("--batches", &args.batches)] {
        if values.contains(&0) {
            return Err(Failure::usage(format!("{flag} 0: every value must be at least 1")));
        }
    }
    println!(
        "{:>7} {:>5} {:>9} {:>9} {:>11} {:>10} {:>12} {:>8}",
        "T", "B", "backend", "device", "steady_ms", "ms/iter", "final_cost", "dev_MiB"
    );
    let cases = SweepCases { horizons: &args.horizons, batches: &args.batches, backends: &args.backends };
    let mut print = |row: &SweepRow| {
        println!(
            "{:>7} {:>5} {:>9} {:>9} {:>11} {:>10} {:>12.5e} {:>8}",
            row.horizon,
            row.batch,
            row.backend.to_string(),
            row.device,
            ms(Some(row.steady_s)),
            ms(Some(row.steady_s / row.iterations.max(1) as f64)),
            row.final_cost,
            row.device_bytes_peak.map_or("-".into(), |b| format!("{:.0}", b as f64 / (1 << 20) as f64)),
        );
    };
    let rows = bench::sweep(plan, size, &cases, settings, &mut print)?;
    rows.iter().map(|r| serde_json::to_value(r).map_err(|e| anyhow::Error::from(e).into())).collect()
}
