//! `engrave repose`: solve a job, then read line commands on stdin that move
//! the part and re-solve warm from the previous solution.

use std::io::{BufRead, IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use clap::{ArgMatches, Args};

use engrave::error::shorten;
use engrave::part::{PoseText, PoseWordsError, pose_in_degrees};
use engrave::pipeline::{self, Axis, Change, Report, RunError, RunSettings, Session};

use super::Failure;
use super::args::{Flags, JobArgs, JobSource, ProgramArgs, SolverArgs, job_folder, thread_pool};
use super::bars::Bars;
use super::solve::print_device;

#[derive(Args)]
pub struct ReposeArgs {
    #[command(flatten)]
    pub source: JobSource,
    #[command(flatten)]
    pub job: JobArgs,
    #[command(flatten)]
    pub solver: SolverArgs,
    #[command(flatten)]
    pub program: ProgramArgs,
    /// Record every solve in a rerun recording FILE.rrd, one step of the timeline "solve" each: the placed
    /// part, the toolpath coloured by jerk, the robot along the program; needs a build with `--features rerun`
    #[arg(long, value_name = "FILE.rrd")]
    pub rerun: Option<PathBuf>,
    /// No progress bars (the line of each solve is still printed)
    #[arg(long, short)]
    pub quiet: bool,
}

impl ReposeArgs {
    fn apply(&self, f: &mut Flags) -> Result<(), Failure> {
        self.job.apply(f)?;
        self.solver.apply(f)?;
        self.program.apply(f)
    }
}

/// The commands, one per line.
pub const HELP: &str = "\
commands (one per line; lengths mm unless noted, angles degrees):
  move DX DY DZ                 translate the part in the world frame (mm)
  rotate x|y|z DEG              turn the part about a world-frame axis through the part origin
  pose X Y Z ROLL PITCH YAW     place the part: X Y Z in metres, angles in degrees (as show prints it)
  solve [cold]                  re-solve the current pose (warm, or cold from the initialization)
  write [DIR]                   write the programs, report, pictures and job.toml [default: the job's output dir]
  show                          print the pose and the last solve
  help                          this list
  quit                          end (so does the end of the input)";

/// One line of input.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    Change(Change),
    Solve { cold: bool },
    Write(Option<PathBuf>),
    Show,
    Help,
    Quit,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CommandError {
    #[error("unknown command '{0}' (help lists the commands)")]
    Unknown(String),
    #[error("{command} takes {usage}, got {got} argument{}", if *.got == 1 { "" } else { "s" })]
    Arguments { command: &'static str, usage: &'static str, got: usize },
    #[error("{command}: '{token}' is not a finite number")]
    Number { command: &'static str, token: String },
    #[error("rotate: '{0}' is not an axis (x, y or z)")]
    Axis(String),
    #[error("solve: '{0}' is not 'cold' (solve, or solve cold)")]
    SolveMode(String),
    #[error(transparent)]
    Pose(#[from] PoseWordsError),
}

impl Command {
    /// Parses one line; `None` for a blank line or a `#` comment.
    pub fn parse(line: &str) -> Result<Option<Self>, CommandError> {
        let line = line.split('#').next().unwrap_or_default();
        let mut words = line.split_whitespace();
        let Some(name) = words.next() else { return Ok(None) };
        let args: Vec<&str> = words.collect();
        let arity = |command: &'static str, usage: &'static str, ok: bool| {
            if ok { Ok(()) } else { Err(CommandError::Arguments { command, usage, got: args.len() }) }
        };
        Ok(Some(match name.to_ascii_lowercase().as_str() {
            "move" => {
                arity("move", "3 numbers DX DY DZ (mm)", args.len() == 3)?;
                let v = numbers("move", &args)?;
                Command::Change(Change::Move([v[0], v[1], v[2]]))
            }
            "rotate" => {
                arity("rotate", "an axis and an angle, x|y|z DEG", args.len() == 2)?;
                let axis = match args[0].to_ascii_lowercase().as_str() {
                    "x" => Axis::X,
                    "y" => Axis::Y,
                    "z" => Axis::Z,
                    _ => return Err(CommandError::Axis(shorten(args[0]))),
                };
                Command::Change(Change::Rotate(axis, numbers("rotate", &args[1..])?[0]))
            }
            "pose" => Command::Change(Change::Pose(pose_in_degrees(&args)?)),
            "solve" => match args.as_slice() {
                [] => Command::Solve { cold: false },
                [mode] if mode.eq_ignore_ascii_case("cold") => Command::Solve { cold: true },
                [mode] => return Err(CommandError::SolveMode(shorten(mode))),
                _ => {
                    return Err(CommandError::Arguments {
                        command: "solve",
                        usage: "nothing or 'cold'",
                        got: args.len(),
                    });
                }
            },
            "write" => {
                arity("write", "at most one directory", args.len() <= 1)?;
                Command::Write(args.first().map(PathBuf::from))
            }
            "show" => Command::Show,
            "help" | "?" => Command::Help,
            "quit" | "exit" => Command::Quit,
            _ => return Err(CommandError::Unknown(shorten(name))),
        }))
    }
}

fn numbers(command: &'static str, words: &[&str]) -> Result<Vec<f64>, CommandError> {
    words
        .iter()
        .map(|w| {
            w.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| CommandError::Number { command, token: shorten(w) })
        })
        .collect()
}

pub fn repose(args: ReposeArgs, given: &ArgMatches) -> Result<ExitCode, Failure> {
    let job = args.source.job(given, |f| args.apply(f))?;
    let mut settings = RunSettings::of(&job)?;
    // `write` writes what `run` writes but the run's recording; --rerun records the session instead.
    settings.rerun = None;
    if args.rerun.is_some() && !cfg!(feature = "rerun") {
        return Err(RunError::NoRerun.into());
    }
    let pool = thread_pool(&job)?;
    let progress = Bars::new(args.quiet);
    print_device(&settings.solve, &pool, args.quiet)?;
    pipeline::check_rate_limits(&job)?;
    let mut session = pool.install(|| Session::start(job, settings.solve.clone(), &progress))?;
    println!("{}", session.last());
    #[cfg(feature = "rerun")]
    let recording = match &args.rerun {
        Some(path) => Some(engrave::pipeline::SessionRecording::create(path, &session)?),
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
    for (number, bytes) in std::io::stdin().lock().split(b'\n').enumerate() {
        let bytes = bytes.map_err(|e| Failure::from(anyhow::anyhow!("reading commands from stdin: {e}")))?;
        // A line that is not text is reported like any other bad line, and the session goes on.
        let Ok(line) = String::from_utf8(bytes) else {
            eprintln!("error: line {}: not UTF-8 text", number + 1);
            prompt();
            continue;
        };
        let command = match Command::parse(line.trim_end_matches('\r')) {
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
            Command::Change(change) => Some(pool.install(|| session.change(&change, &progress)).map(|r| r.to_string())),
            Command::Solve { cold } => Some(pool.install(|| session.resolve(cold, &progress)).map(|r| r.to_string())),
            Command::Write(dir) => {
                match write_session(&mut session, dir, &args.source.inputs(), &settings, &pool, &progress) {
                    Ok((dir, count)) => println!("wrote {count} files to {}", dir.display()),
                    Err(e) => eprintln!("error: write: {}", e.error),
                }
                None
            }
            Command::Show => {
                println!("pose {} (x y z m, roll pitch yaw deg)", PoseText(&session.pose()));
                println!("last {}", session.last());
                None
            }
            Command::Help => {
                println!("{HELP}");
                None
            }
            Command::Quit => break,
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
        recording.finish()?;
    }
    Ok(ExitCode::SUCCESS)
}

/// Retimes the session's solution and writes what `run` writes, plus the
/// job at the current pose as job.toml (whose output directory is `dir`,
/// so that `engrave run DIR/job.toml` makes the same files).
fn write_session(
    session: &mut Session,
    dir: Option<PathBuf>,
    inputs: &[&Path],
    settings: &RunSettings,
    pool: &rayon::ThreadPool,
    progress: &Bars,
) -> Result<(PathBuf, usize), Failure> {
    let start = Instant::now();
    let dir = dir.unwrap_or_else(|| session.job().output.dir.clone());
    let mut job = session.job().clone();
    job.output.dir = dir.clone();
    let out = job_folder(&job, "repose", &dir, inputs)?;
    let solution = session.solution().clone();
    let result = pool.install(|| pipeline::finish(session.plan(), settings, solution, progress))?;
    let threads = pool.current_num_threads();
    let report = Report::new(session.plan(), &settings.solve, &result.solution, threads, session.last().plan_s, start);
    let written =
        pool.install(|| pipeline::write_run(out, &job, session.plan_mut(), settings, &result, report, progress))?;
    Ok((dir, written.len()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_parse_and_bad_ones_name_their_token() {
        assert_eq!(Command::parse("  # a comment"), Ok(None));
        assert_eq!(Command::parse("move 5 0 -1.5"), Ok(Some(Command::Change(Change::Move([5.0, 0.0, -1.5])))));
        assert_eq!(Command::parse("ROTATE Z 2"), Ok(Some(Command::Change(Change::Rotate(Axis::Z, 2.0)))));
        assert_eq!(Command::parse("solve cold"), Ok(Some(Command::Solve { cold: true })));
        assert_eq!(Command::parse("write out/a # here"), Ok(Some(Command::Write(Some("out/a".into())))));
        assert_eq!(
            Command::parse("frobnicate 1").unwrap_err().to_string(),
            "unknown command 'frobnicate' (help lists the commands)"
        );
        assert_eq!(Command::parse("move 1 x 2").unwrap_err().to_string(), "move: 'x' is not a finite number");
        assert_eq!(
            Command::parse("move 1 2").unwrap_err().to_string(),
            "move takes 3 numbers DX DY DZ (mm), got 2 arguments"
        );
        assert_eq!(Command::parse("rotate w 2").unwrap_err(), CommandError::Axis("w".into()));
        assert_eq!(Command::parse("solve hot").unwrap_err(), CommandError::SolveMode("hot".into()));
        assert!(Command::parse("pose 0.5 0 0.25 0 0 inf").is_err());
    }

    #[test]
    fn a_pose_typed_as_show_prints_it_reads_back() {
        let pose = engrave::config::SAMPLE_POSE;
        let text = PoseText(&pose).to_string();
        let Ok(Some(Command::Change(Change::Pose(back)))) = Command::parse(&format!("pose {text}")) else { panic!() };
        assert!((back.roll - pose.roll).abs() < 1e-5 && (back.yaw - pose.yaw).abs() < 1e-9);
        assert_eq!(
            Command::parse("pose 1 2 3").unwrap_err().to_string(),
            "pose takes 6 numbers X Y Z (m) ROLL PITCH YAW (deg), got 3 arguments"
        );
    }
}
