//! `engrave search-pose`: candidate poses around the job's, solved as one
//! batch and ranked.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{ArgMatches, Args};

use engrave::ErrorKind;
use engrave::config::{JobFile, PartKeys};
use engrave::pipeline::search::{self, ScoreSettings};
use engrave::pipeline::{Plan, PlanError, PlanSettings, SolveSettings};
use engrave::report::OutputSet;

use super::Failure;
use super::args::{Flags, JobArgs, JobSource, SolverArgs, job_inputs, thread_pool};
use super::bars::Bars;
use super::solve::print_device;

/// The score, as `--help` and the table state it.
pub const SCORE: &str = "score = jerk/median + tracking/median + median margin/margin over the feasible \
candidates (peak joint jerk, max position error in the image, closest joint-limit approach; each term 1 for \
a median candidate, weighted by --score-weights), lower is better; infeasible: a joint at or beyond its limit, or \
tracking beyond --max-position-error / --max-axis-error";

#[derive(Args)]
pub struct SearchArgs {
    #[command(flatten)]
    pub source: JobSource,
    #[command(flatten)]
    pub job: JobArgs,
    #[command(flatten)]
    pub solver: SolverArgs,
    /// Offsets from the nominal pose along the robot base x axis, mm (the grid is the product of all lists)
    #[arg(long, value_name = "MM,...", value_delimiter = ',', allow_hyphen_values = true)]
    pub dx: Vec<f64>,
    /// Offsets along the base y axis, mm
    #[arg(long, value_name = "MM,...", value_delimiter = ',', allow_hyphen_values = true)]
    pub dy: Vec<f64>,
    /// Offsets along the base z axis, mm
    #[arg(long, value_name = "MM,...", value_delimiter = ',', allow_hyphen_values = true)]
    pub dz: Vec<f64>,
    /// Turns about the base z axis through the part origin, degrees (they add to the yaw)
    #[arg(long, value_name = "DEG,...", value_delimiter = ',', allow_hyphen_values = true)]
    pub dyaw: Vec<f64>,
    /// Candidate poses from FILE instead of a grid, one per line: X Y Z (m) ROLL PITCH YAW (deg), as the
    /// `repose` command `pose` takes them; `#` starts a comment
    #[arg(long, value_name = "FILE", conflicts_with_all = ["dx", "dy", "dz", "dyaw"])]
    pub candidates: Option<PathBuf>,
    /// Feasibility: the largest position error in the image, mm
    #[arg(long, value_name = "MM", default_value_t = ScoreSettings::default().max_position_error_mm)]
    pub max_position_error: f64,
    /// Feasibility: the largest tool-axis error in the image, degrees
    #[arg(long, value_name = "DEG", default_value_t = ScoreSettings::default().max_axis_error_deg)]
    pub max_axis_error: f64,
    /// Weights of the score's jerk, tracking and margin terms
    #[arg(long, value_name = "J,T,M", value_delimiter = ',', default_value = "1,1,1")]
    pub score_weights: Vec<f64>,
    /// Also solve the best candidate alone and print the batch / single time ratio
    #[arg(long)]
    pub compare_single: bool,
    /// Output directory for search.csv and best.toml [default: the job's output directory]
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// No progress bars
    #[arg(long, short)]
    pub quiet: bool,
}

impl SearchArgs {
    fn apply(&self, f: &mut Flags) -> Result<(), Failure> {
        self.job.apply(f)?;
        self.solver.apply(f)
    }
}

pub fn search_pose(args: SearchArgs, given: &ArgMatches) -> Result<ExitCode, Failure> {
    let job = args.source.job(given, |f| args.apply(f))?;
    let settings = SolveSettings::of(&job)?;
    let &[jerk, track, margin] = args.score_weights.as_slice() else {
        return Err(Failure::usage(format!("--score-weights takes 3 numbers J,T,M, got {}", args.score_weights.len())));
    };
    let score = ScoreSettings {
        max_position_error_mm: args.max_position_error,
        max_axis_error_deg: args.max_axis_error,
        weights: [jerk, track, margin],
    };
    // Before planning: a bad threshold is found in a moment, not after the plan.
    score.validate()?;
    let nominal = job.part.pose;
    let candidates = match &args.candidates {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .map_err(|e| Failure::new(ErrorKind::Input, anyhow::anyhow!("reading {}: {e}", path.display())))?;
            search::parse_candidates(&text)?
        }
        None => search::grid(&nominal, &args.dx, &args.dy, &args.dz, &args.dyaw)?,
    };
    let pool = thread_pool(&job)?;
    let progress = Bars::new(args.quiet);
    // Before planning: a device that cannot run the job is found at once.
    print_device(&settings, &pool, args.quiet)?;
    // search.csv and best.toml join the folder's job: its manifest stays.
    let dir = args.out.clone().unwrap_or_else(|| job.output.dir.clone());
    let mut more = args.source.inputs();
    more.extend(args.candidates.as_deref());
    let mut out = OutputSet::job(&dir, &job_inputs(&job, &more), None)?;
    let plan = Plan::new(PlanSettings::of(&job)?, &progress)?;
    let result =
        pool.install(|| search::search(&plan, candidates, &settings, &score, args.compare_single, &progress))?;
    out.stage("search.csv", |w| search::write_csv(w, &result))?;
    let best = result
        .best()
        .map(|best| JobFile { part: PartKeys { pose: best.candidate.pose, ..job.part.clone() }, ..job.clone() });
    if let Some(best) = &best {
        out.stage("best.toml", |w| w.write_all(best.to_toml(&dir).as_bytes()))?;
    }
    let written = out.commit().map_err(PlanError::from)?;
    println!("{SCORE}");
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
        return Ok(super::failure::exit_code(ErrorKind::Infeasible));
    }
    Ok(ExitCode::SUCCESS)
}
