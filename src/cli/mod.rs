//! The `engrave` command line: argument parsing, one file per command,
//! exit codes. Commands call the pipeline and print; `anyhow` lives here only.

mod args;
mod bars;
mod bench;
mod check;
mod failure;
mod make;
mod plan;
mod repose;
mod run;
mod search_pose;
mod signals;
mod solve;

use std::process::ExitCode;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};
use engrave::ErrorKind;

pub use failure::Failure;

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
    Plan(plan::PlanArgs),
    /// Plan, then solve inverse kinematics for the whole program at once: joints.npy/.csv, report.json
    Solve(solve::SolveArgs),
    /// The main job (with no arguments: the built-in sample): plan, solve, retime to the arm's limits,
    /// write the joint programs (program.csv/.npy, program_1khz.npy; program_1khz.csv with --csv-1khz), report and excitation pictures
    Run(run::RunArgs),
    /// Solve a job, then read commands on stdin (move, rotate, pose, solve, write, show, quit) that move
    /// the part and re-solve warm from the previous solution, one line per solve. Re-solves stop once an
    /// accepted step lowers the cost by less than --tol (default 1e-4)
    Repose(repose::ReposeArgs),
    /// Solve a grid (or a file) of candidate poses around the job's pose as one batch and rank them;
    /// writes search.csv and best.toml (the job at the best pose)
    #[command(after_help = search_pose::SCORE)]
    SearchPose(search_pose::SearchArgs),
    /// Check a joint path (joints.npy) against a job without solving: tracking, joint limits and
    /// collision clearance; exits 4 when it fails
    Check(check::CheckArgs),
    /// Time raster sizes x backends on the sample and print a table (and JSON)
    Bench(bench::BenchArgs),
    /// Write the sample domed panel mesh (spherical cap) as OBJ and STL
    MakeDome(make::DomeArgs),
    /// Draw the sample images (engrave-sample.png 1152x912, calibration.png 576x456)
    MakeImages(make::ImagesArgs),
}

pub fn run() -> Result<ExitCode, Failure> {
    signals::install();
    // The matches say which flags were given, which decides whether they override a job file.
    let parsed = Cli::command().try_get_matches().and_then(|m| Ok((Cli::from_arg_matches(&m)?, m)));
    let (cli, matches) = match parsed {
        Ok(parsed) => parsed,
        Err(e) => {
            e.print().map_err(Failure::from)?;
            return Ok(if e.use_stderr() { failure::exit_code(ErrorKind::Usage) } else { ExitCode::SUCCESS });
        }
    };
    let Some((_, given)) = matches.subcommand() else {
        return Err(Failure::from(anyhow::anyhow!("no command")));
    };
    match cli.command {
        Command::Plan(args) => plan::plan(args, given),
        Command::Solve(args) => solve::solve(args, given),
        Command::Run(args) => run::run(args, given),
        Command::Repose(args) => repose::repose(args, given),
        Command::SearchPose(args) => search_pose::search_pose(args, given),
        Command::Check(args) => check::check(args, given),
        Command::Bench(args) => bench::bench(args, given),
        Command::MakeDome(args) => make::make_dome(args),
        Command::MakeImages(args) => make::make_images(args),
    }
}
