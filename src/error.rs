//! What kind of failure an error is: every library error says, through a
//! `kind()`, and the binary maps the kind to its documented exit code.

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorKind {
    /// A bug or an environment failure (no more specific kind applies).
    Failure,
    /// A value typed on the command line is out of range or does not fit the job.
    Usage,
    /// An input file (job, robot, mesh, image, weights, candidates) is unreadable or invalid.
    Input,
    /// The inputs are valid but the job cannot be done (rays miss, out of reach, too large).
    Infeasible,
    /// An output could not be written.
    Output,
}

/// An error that knows its kind.
pub trait Kinded {
    fn kind(&self) -> ErrorKind;
}
