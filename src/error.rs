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

/// `text` for an error message: at most 60 characters of it, and its length
/// when it is longer (a user's value is quoted, not a 10 MB token).
pub fn shorten(text: &str) -> String {
    const MOST: usize = 60;
    let count = text.chars().count();
    if count <= MOST {
        return text.to_string();
    }
    let head: String = text.chars().take(MOST).collect();
    format!("{head}... ({count} characters)")
}

#[cfg(test)]
mod tests {
    #[test]
    fn long_values_are_shortened_and_say_their_length() {
        assert_eq!(super::shorten("0.27"), "0.27");
        let long = "x".repeat(10_000);
        let short = super::shorten(&long);
        assert!(short.starts_with("xxxx") && short.ends_with("... (10000 characters)") && short.len() < 100);
    }
}
