//! All-or-nothing output: every file is written to a temporary file in the
//! output directory and renamed into place only after all of them succeeded,
//! so an error or interrupt never leaves a half-written file behind.

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use tempfile::NamedTempFile;

#[derive(Debug, thiserror::Error)]
#[error("cannot write {path}: {source}")]
pub struct OutputError {
    pub path: PathBuf,
    pub source: std::io::Error,
}

impl crate::error::Kinded for OutputError {
    fn kind(&self) -> crate::error::ErrorKind {
        crate::error::ErrorKind::Output
    }
}

/// Files staged in one output directory, committed together.
pub struct OutputSet {
    dir: PathBuf,
    staged: Vec<(NamedTempFile, PathBuf)>,
}

impl OutputSet {
    /// Creates `dir` (and parents) if needed.
    pub fn new(dir: &Path) -> Result<Self, OutputError> {
        std::fs::create_dir_all(dir).map_err(|source| OutputError { path: dir.to_path_buf(), source })?;
        Ok(Self { dir: dir.to_path_buf(), staged: Vec::new() })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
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
        let path = self.path_of(name);
        let fail = |source| OutputError { path: path.clone(), source };
        let mut builder = tempfile::Builder::new();
        builder.prefix(".engrave-").suffix(".partial");
        // Temporary files are private by default; outputs are ordinary files.
        #[cfg(unix)]
        builder.permissions(std::os::unix::fs::PermissionsExt::from_mode(0o644));
        let temp = builder.tempfile_in(&self.dir).map_err(fail)?;
        let mut out = BufWriter::with_capacity(1 << 20, temp);
        write(&mut out).map_err(fail)?;
        let temp = out.into_inner().map_err(|e| fail(e.into_error()))?;
        self.staged.push((temp, path));
        Ok(())
    }

    /// Renames every staged file into place; returns the final paths.
    pub fn commit(self) -> Result<Vec<PathBuf>, OutputError> {
        let mut written = Vec::with_capacity(self.staged.len());
        for (temp, path) in self.staged {
            temp.persist(&path).map_err(|e| OutputError { path: path.clone(), source: e.error })?;
            written.push(path);
        }
        Ok(written)
    }
}
