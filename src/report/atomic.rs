//! All-or-nothing output: every file is written to a temporary file and
//! renamed into place only after all of them succeeded, so an error or
//! interrupt never leaves a half-written file behind. A job's outputs go
//! through its [`Folder`]: one writer at a time, and a manifest.

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use tempfile::NamedTempFile;

use super::folder::{Folder, Manifest};

#[derive(Debug, thiserror::Error)]
// The cause is part of the message, not a `source()`: printed once.
#[error("cannot write {path}: {error}")]
pub struct OutputError {
    pub path: PathBuf,
    pub error: std::io::Error,
}

impl crate::error::Kinded for OutputError {
    fn kind(&self) -> crate::error::ErrorKind {
        crate::error::ErrorKind::Output
    }
}

/// Which job and command write a job folder (its manifest's heading).
#[derive(Debug, Clone)]
pub struct Stamp {
    pub command: String,
    /// The job as its job.toml reads, hashed.
    pub job: String,
}

/// Produces one staged file's content.
pub type StageWriter<'a> = Box<dyn FnOnce(&mut dyn Write) -> std::io::Result<()> + Send + 'a>;

/// Files staged in one output directory, committed together.
pub struct OutputSet {
    dir: PathBuf,
    staged: Vec<(NamedTempFile, PathBuf)>,
    /// Seconds each staged file took to write, by name.
    seconds: Vec<(String, f64)>,
    /// A job's folder, and the stamp of its manifest (none: the files join
    /// the folder's job without changing its manifest).
    folder: Option<(Folder, Option<Stamp>)>,
}

impl OutputSet {
    /// Files in `dir` (created with its parents if needed), e.g. a picture or a bench table.
    pub fn new(dir: &Path) -> Result<Self, OutputError> {
        std::fs::create_dir_all(dir).map_err(|error| OutputError { path: dir.to_path_buf(), error })?;
        Ok(Self { dir: dir.to_path_buf(), staged: Vec::new(), seconds: Vec::new(), folder: None })
    }

    /// A job's output folder, held by this process until the set is
    /// committed or dropped; `inputs` are refused as outputs.
    pub fn job(dir: &Path, inputs: &[&Path], stamp: Option<Stamp>) -> Result<Self, OutputError> {
        let folder = Folder::open(dir, inputs)?;
        Ok(Self { dir: dir.to_path_buf(), staged: Vec::new(), seconds: Vec::new(), folder: Some((folder, stamp)) })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// `name` in this set's folder is one of the job's inputs (never written).
    pub fn is_input(&self, name: &str) -> bool {
        self.folder.as_ref().is_some_and(|(f, _)| f.is_input(name))
    }

    pub fn path_of(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// Stages file `name`, its content produced by `write`.
    pub fn stage(
        &mut self,
        name: &str,
        write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
    ) -> Result<(), OutputError> {
        let (temp, path, seconds) = self.write_staged(name, write)?;
        self.staged.push((temp, path));
        self.seconds.push((name.to_string(), seconds));
        Ok(())
    }

    /// Stages several files, their contents produced in parallel (each
    /// writer on its own thread of the current rayon pool); they commit in
    /// the order given.
    pub fn stage_parallel(&mut self, files: Vec<(&str, StageWriter<'_>)>) -> Result<(), OutputError> {
        let staged: Vec<_> = files
            .into_par_iter()
            .map(|(name, write)| Ok((name, self.write_staged(name, write)?)))
            .collect::<Result<_, OutputError>>()?;
        for (name, (temp, path, seconds)) in staged {
            self.staged.push((temp, path));
            self.seconds.push((name.to_string(), seconds));
        }
        Ok(())
    }

    /// Seconds each file staged so far took to write, in the order staged.
    pub fn write_seconds(&self) -> &[(String, f64)] {
        &self.seconds
    }

    fn write_staged(
        &self,
        name: &str,
        write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
    ) -> Result<(NamedTempFile, PathBuf, f64), OutputError> {
        let path = self.path_of(name);
        let fail = |error| OutputError { path: path.clone(), error };
        if let Some((folder, _)) = &self.folder {
            folder.check_not_input(name)?;
        }
        let mut builder = tempfile::Builder::new();
        builder.prefix(".engrave-").suffix(".partial");
        // Temporary files are private by default; outputs are ordinary files.
        #[cfg(unix)]
        builder.permissions(std::os::unix::fs::PermissionsExt::from_mode(0o644));
        let staging = self.folder.as_ref().map_or(self.dir.as_path(), |(f, _)| f.staging());
        let temp = builder.tempfile_in(staging).map_err(fail)?;
        let start = std::time::Instant::now();
        let mut out = BufWriter::with_capacity(1 << 20, temp);
        write(&mut out).map_err(fail)?;
        let temp = out.into_inner().map_err(|e| fail(e.into_error()))?;
        Ok((temp, path, start.elapsed().as_secs_f64()))
    }

    /// Renames every staged file into place; returns the final paths.
    pub fn commit(self) -> Result<Vec<PathBuf>, OutputError> {
        let Some((folder, stamp)) = self.folder else {
            let mut written = Vec::with_capacity(self.staged.len());
            for (temp, path) in self.staged {
                temp.persist(&path).map_err(|e| OutputError { path: path.clone(), error: e.error })?;
                written.push(path);
            }
            return Ok(written);
        };
        // Under their own names in the staging folder, then into place together.
        let mut names = Vec::with_capacity(self.staged.len());
        for (temp, path) in self.staged {
            let name = path.file_name().expect("outputs are named files").to_string_lossy().into_owned();
            let staged = folder.staging().join(&name);
            temp.persist(&staged).map_err(|e| OutputError { path: staged.clone(), error: e.error })?;
            names.push(name);
        }
        let manifest = stamp.map(|s| Manifest {
            engrave: env!("CARGO_PKG_VERSION").to_string(),
            command: s.command,
            job: s.job,
            files: names.clone(),
        });
        folder.commit(manifest.as_ref())?;
        Ok(names.iter().map(|n| self.dir.join(n)).collect())
    }
}
