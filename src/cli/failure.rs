//! A command's failure: the error to print and its kind, which gives the
//! documented exit code. Library errors bring their kind (`Kinded`); the
//! command line's own errors (the terminal, its own checks) say theirs.

use std::process::ExitCode;

use engrave::ErrorKind;
use engrave::error::Kinded;

pub struct Failure {
    pub kind: ErrorKind,
    pub error: anyhow::Error,
}

impl Failure {
    pub fn new(kind: ErrorKind, error: impl Into<anyhow::Error>) -> Self {
        Self { kind, error: error.into() }
    }

    pub fn usage(message: String) -> Self {
        Self::new(ErrorKind::Usage, anyhow::Error::msg(message))
    }

    /// `--strict` (tolerance.strict) and a program outside tolerance: exit 4
    /// after its files are written, marked as such.
    pub fn strict(job: &engrave::config::JobFile, verdict: &engrave::pipeline::Verdict) -> Result<(), Self> {
        match verdict.failure() {
            Some(what) if job.tolerance.strict => Err(Self::new(
                ErrorKind::Infeasible,
                anyhow::anyhow!(
                    "the program is outside tolerance (tolerance.strict): {what}; its files are written and report.json's verdict says where"
                ),
            )),
            _ => Ok(()),
        }
    }

    pub fn exit_code(&self) -> ExitCode {
        exit_code(self.kind)
    }
}

/// The documented exit code of each kind of failure.
pub fn exit_code(kind: ErrorKind) -> ExitCode {
    ExitCode::from(match kind {
        ErrorKind::Failure => 1,
        ErrorKind::Usage => 2,
        ErrorKind::Input => 3,
        ErrorKind::Infeasible => 4,
        ErrorKind::Output => 5,
    })
}

/// `?` on a library error keeps its kind.
macro_rules! kinded {
    ($($error:ty),* $(,)?) => {$(
        impl From<$error> for Failure {
            fn from(error: $error) -> Self {
                Self { kind: error.kind(), error: error.into() }
            }
        }
    )*};
}

kinded!(
    engrave::config::JobFileError,
    engrave::pipeline::PlanError,
    engrave::pipeline::JobError,
    engrave::pipeline::RunError,
    engrave::pipeline::ReposeError,
    engrave::pipeline::DeviceError,
    engrave::pipeline::search::SearchError,
    engrave::pipeline::bench::BenchError,
    engrave::problem::WeightError,
    engrave::report::OutputError,
);

impl From<anyhow::Error> for Failure {
    fn from(error: anyhow::Error) -> Self {
        Self { kind: ErrorKind::Failure, error }
    }
}

impl From<std::io::Error> for Failure {
    fn from(error: std::io::Error) -> Self {
        Self { kind: ErrorKind::Failure, error: error.into() }
    }
}
