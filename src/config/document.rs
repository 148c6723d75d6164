//! A job as a TOML document: the built-in sample, a job file merged over it,
//! then flag and `--set` overrides. Each key remembers where it came from,
//! which decides how its relative paths resolve and how its errors read.

use std::path::{Path, PathBuf};

use toml::{Table, Value};

use super::JobFile;
use super::de::{self, Problem, Step};
use crate::error::{ErrorKind, Kinded, shorten};

/// Where a job setting came from.
#[derive(Debug, Clone, PartialEq)]
pub enum Origin {
    /// The built-in sample job.
    Sample,
    /// A job file; its relative paths are relative to the file's directory.
    File(PathBuf),
    /// `--set KEY=VALUE`.
    Set,
    /// A command-line flag, e.g. `--iters`.
    Flag(String),
}

impl Origin {
    /// How an error message starts: `job.toml: `, `--set: `, `--iters: `.
    fn prefix(&self) -> String {
        match self {
            Origin::Sample => String::new(),
            Origin::File(path) => format!("{}: ", path.display()),
            Origin::Set => "--set: ".into(),
            Origin::Flag(flag) => format!("{flag}: "),
        }
    }

    /// The value was typed on the command line (not read from a file).
    pub fn is_command_line(&self) -> bool {
        matches!(self, Origin::Set | Origin::Flag(_))
    }
}

#[derive(Debug, thiserror::Error)]
pub enum JobFileError {
    #[error("cannot read job file {path}: {error}")]
    Read { path: PathBuf, error: std::io::Error },
    #[error("job file {path} is not valid TOML: {message}")]
    Syntax { path: PathBuf, message: String },
    #[error("{}'{text}' is not KEY=VALUE (e.g. part.pose.z=0.27)", .origin.prefix())]
    Assignment { origin: Origin, text: String },
    #[error("{}unknown key {key} (allowed: {})", .origin.prefix(), .allowed.join(", "))]
    UnknownKey { origin: Origin, key: String, allowed: Vec<&'static str> },
    #[error("{}{key} = {value}: {expected}", .origin.prefix())]
    Value { origin: Origin, key: String, value: String, expected: String },
}

impl JobFileError {
    /// Where the offending value came from; `None` for an unreadable or malformed file.
    pub fn origin(&self) -> Option<&Origin> {
        match self {
            Self::Read { .. } | Self::Syntax { .. } => None,
            Self::Assignment { origin, .. } | Self::UnknownKey { origin, .. } | Self::Value { origin, .. } => {
                Some(origin)
            }
        }
    }

    /// The dotted key at fault, e.g. `solver.iterations`.
    pub fn key(&self) -> Option<&str> {
        match self {
            Self::UnknownKey { key, .. } | Self::Value { key, .. } => Some(key),
            _ => None,
        }
    }
}

impl Kinded for JobFileError {
    /// A bad value typed on the command line is a usage error, one in a file invalid input.
    fn kind(&self) -> ErrorKind {
        if self.origin().is_some_and(Origin::is_command_line) { ErrorKind::Usage } else { ErrorKind::Input }
    }
}

/// A job before it is checked: a TOML table with every key's origin.
#[derive(Debug, Clone)]
pub struct JobDocument {
    /// The sample, the file and the overrides, merged.
    table: Table,
    /// The job file and what it holds by itself.
    file: Option<(PathBuf, Table)>,
    /// Keys set after the file, in order.
    overrides: Vec<(String, Origin)>,
}

impl Default for JobDocument {
    fn default() -> Self {
        Self::sample()
    }
}

impl JobDocument {
    /// The built-in sample job.
    pub fn sample() -> Self {
        // Every field is a number, string, boolean, array or table, which TOML holds.
        let table = Table::try_from(JobFile::default()).expect("the sample job is representable in TOML");
        Self { table, file: None, overrides: Vec::new() }
    }

    /// A job file over the sample: keys it leaves out keep the sample's values.
    pub fn load(path: &Path) -> Result<Self, JobFileError> {
        let text = std::fs::read_to_string(path).map_err(|error| JobFileError::Read { path: path.into(), error })?;
        let file: Table = text
            .parse()
            .map_err(|e: toml::de::Error| JobFileError::Syntax { path: path.into(), message: e.to_string() })?;
        let mut doc = Self::sample();
        merge(&mut doc.table, file.clone());
        doc.file = Some((path.into(), file));
        Ok(doc)
    }

    /// Sets the dotted `key` (e.g. `part.pose.z`, `fixture[0].pose.y`,
    /// `limits.jerk[2]`) to `value`; a table value merges into the table
    /// that is there. An index names an element that exists.
    pub fn set(&mut self, key: &str, value: Value, origin: Origin) -> Result<(), JobFileError> {
        let names: Vec<&str> = key.split('.').map(str::trim).collect();
        if names.iter().any(|n| n.is_empty()) {
            return Err(JobFileError::Assignment { origin, text: shorten(key) });
        }
        let steps = steps(&names.join("."));
        let (last, parents) = steps.split_last().expect("split yields at least one step");
        let mut root = Value::Table(std::mem::take(&mut self.table));
        let result = (|| {
            let mut at = &mut root;
            for (depth, step) in parents.iter().enumerate() {
                let here = dotted_steps(&steps[..=depth]);
                let indexed = matches!(steps[depth + 1], Step::Index(_));
                at = match (step, at) {
                    // An array to index must be there already; a missing table is made.
                    (Step::Key(name), Value::Table(table)) => {
                        if indexed && !table.contains_key(name) {
                            return Err(out_of_range(&origin, &here, 0, 0));
                        }
                        table.entry(name.clone()).or_insert(Value::Table(Table::new()))
                    }
                    (Step::Index(i), Value::Array(items)) => {
                        let len = items.len();
                        items.get_mut(*i).ok_or_else(|| out_of_range(&origin, &here, *i, len))?
                    }
                    (_, other) => return Err(not_a_container(&origin, &here, other, key)),
                };
            }
            match (last, at) {
                (Step::Key(name), Value::Table(table)) => match (table.get_mut(name), value) {
                    (Some(Value::Table(existing)), Value::Table(new)) => merge(existing, new),
                    (_, value) => {
                        table.insert(name.clone(), value);
                    }
                },
                (Step::Index(i), Value::Array(items)) => {
                    let len = items.len();
                    *items.get_mut(*i).ok_or_else(|| out_of_range(&origin, key, *i, len))? = value;
                }
                (_, other) => return Err(not_a_container(&origin, &dotted_steps(parents), other, key)),
            }
            Ok(())
        })();
        if let Value::Table(table) = root {
            self.table = table;
        }
        result?;
        self.overrides.push((names.join("."), origin));
        Ok(())
    }

    /// `KEY=VALUE` as `--set` takes it: VALUE is read as a TOML value
    /// (`0.27`, `true`, `[0, 1]`, `"text"`), anything else as a string.
    pub fn assign(&mut self, assignment: &str, origin: Origin) -> Result<(), JobFileError> {
        let Some((key, text)) = assignment.split_once('=') else {
            return Err(JobFileError::Assignment { origin, text: shorten(assignment) });
        };
        let text = text.trim();
        let value = text.parse::<Value>().unwrap_or_else(|_| Value::String(text.to_string()));
        self.set(key, value, origin)
    }

    /// The checked job. Relative paths from the job file are resolved
    /// against its directory; those from flags and `--set` stay relative to
    /// the working directory.
    pub fn job(&self) -> Result<JobFile, JobFileError> {
        let mut job: JobFile = de::from_table(&self.table).map_err(|e| self.named(e))?;
        let paths = [
            ("robot.urdf", &mut job.robot.urdf),
            ("part.mesh", &mut job.part.mesh),
            ("image.file", &mut job.image.file),
            ("output.dir", &mut job.output.dir),
        ];
        for (key, path) in paths {
            self.resolve(key, path);
        }
        if let Some(path) = &mut job.output.rerun {
            self.resolve("output.rerun", path);
        }
        if let Some(path) = &mut job.collision.srdf {
            self.resolve("collision.srdf", path);
        }
        // The sample's clamp belongs to the sample's cell, not to a job's own part.
        if self.origin("part.mesh") != Origin::Sample && self.origin("fixture") == Origin::Sample {
            job.fixture.clear();
        }
        for (i, fixture) in job.fixture.iter_mut().enumerate() {
            if let Some(path) = &mut fixture.file {
                self.resolve(&format!("fixture[{i}].file"), path);
            }
        }
        job.validate().map_err(|e| match e {
            // The value as written, rather than as read (`0`, not `0.0`).
            JobFileError::Value { key, value, expected, .. } => JobFileError::Value {
                origin: self.origin(&key),
                value: shorten(&lookup(&self.table, &steps(&key)).map_or(value, Value::to_string)),
                key,
                expected,
            },
            other => other,
        })?;
        Ok(job)
    }

    /// Where the value at the dotted `key` came from.
    pub fn origin(&self, key: &str) -> Origin {
        let covers = |set: &str| key == set || key.strip_prefix(set).is_some_and(|rest| rest.starts_with(['.', '[']));
        if let Some((_, origin)) = self.overrides.iter().rev().find(|(set, _)| covers(set)) {
            return origin.clone();
        }
        match &self.file {
            Some((path, file)) if lookup(file, &steps(key)).is_some() => Origin::File(path.clone()),
            _ => Origin::Sample,
        }
    }

    fn resolve(&self, key: &str, path: &mut PathBuf) {
        if let Origin::File(file) = self.origin(key)
            && path.is_relative()
        {
            *path = file.parent().unwrap_or(Path::new("")).join(&*path);
        }
    }

    fn named(&self, e: de::DeError) -> JobFileError {
        let key = de::dotted(&e.path);
        let origin = self.origin(&key);
        match e.problem {
            Problem::UnknownKey(allowed) => JobFileError::UnknownKey { origin, key, allowed: allowed.to_vec() },
            Problem::Expected(expected) => {
                let value = shorten(&lookup(&self.table, &e.path).map_or_else(|| "?".into(), Value::to_string));
                JobFileError::Value { origin, key, value, expected }
            }
        }
    }
}

/// `top`'s keys over `base`'s, tables merged key by key.
fn merge(base: &mut Table, top: Table) {
    for (key, value) in top {
        match (base.get_mut(&key), value) {
            (Some(Value::Table(inner)), Value::Table(new)) => merge(inner, new),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

fn out_of_range(origin: &Origin, key: &str, index: usize, len: usize) -> JobFileError {
    JobFileError::Value {
        origin: origin.clone(),
        key: key.to_string(),
        value: format!("[{index}]"),
        expected: format!("an index below {len} (it has {len} entries; write the whole array to add one)"),
    }
}

fn not_a_container(origin: &Origin, at: &str, found: &Value, key: &str) -> JobFileError {
    JobFileError::Value {
        origin: origin.clone(),
        key: at.to_string(),
        value: shorten(&found.to_string()),
        expected: format!("expected a table or an array (to set {key})"),
    }
}

/// Steps written back as a dotted key.
fn dotted_steps(steps: &[Step]) -> String {
    let mut out = String::new();
    for step in steps {
        match step {
            Step::Key(name) if out.is_empty() => out += name,
            Step::Key(name) => out += &format!(".{name}"),
            Step::Index(i) => out += &format!("[{i}]"),
        }
    }
    out
}

/// `weights.dof_scale[2]` as steps.
fn steps(key: &str) -> Vec<Step> {
    let mut out = Vec::new();
    for part in key.split('.') {
        let mut pieces = part.split('[');
        out.push(Step::Key(pieces.next().unwrap_or_default().to_string()));
        out.extend(pieces.filter_map(|p| p.trim_end_matches(']').parse().ok()).map(Step::Index));
    }
    out
}

fn lookup<'a>(table: &'a Table, path: &[Step]) -> Option<&'a Value> {
    let (first, rest) = path.split_first()?;
    let Step::Key(name) = first else { return None };
    let mut value = table.get(name)?;
    for step in rest {
        value = match step {
            Step::Key(name) => value.as_table()?.get(name)?,
            Step::Index(i) => value.as_array()?.get(*i)?,
        };
    }
    Some(value)
}
