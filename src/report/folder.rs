//! A job's output folder: one writer at a time (a lock that names its
//! pid), files staged in `.engrave-staging` and renamed into place together,
//! and a manifest (`engrave.json`) saying which job the files belong to, so
//! that the files of an earlier job are removed rather than left beside the
//! new ones. A commit marks its staging folder first, so that the next
//! writer completes a commit that was killed half way; staging folders of
//! killed writers are removed by the next one, and [`abandon_staging`]
//! removes this process's on an interrupt.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use super::OutputError;

pub const MANIFEST: &str = "engrave.json";
const LOCK: &str = ".engrave.lock";
const STAGING: &str = ".engrave-staging";
/// In a staging folder: its files are being renamed into place.
const COMMITTING: &str = "COMMITTING";

/// The staging folders of this process (the interrupt handler removes them);
/// held while a commit renames, so that an interrupt waits for it.
static ACTIVE: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

/// What a folder holds: which job made its files, with which command.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Manifest {
    /// engrave's version.
    pub engrave: String,
    pub command: String,
    /// A hash of the job, as its job.toml reads.
    pub job: String,
    pub files: Vec<String>,
}

/// An output folder held by this process.
pub struct Folder {
    dir: PathBuf,
    staging: PathBuf,
    /// Input files that must not be overwritten, canonical.
    inputs: Vec<PathBuf>,
    _lock: File,
}

fn failed(path: &Path) -> impl Fn(std::io::Error) -> OutputError + '_ {
    move |error| OutputError { path: path.to_path_buf(), error }
}

impl Folder {
    /// Takes `dir` (created if missing) for this process, finishing or
    /// removing what a killed writer left. `inputs` are never overwritten.
    pub fn open(dir: &Path, inputs: &[&Path]) -> Result<Self, OutputError> {
        std::fs::create_dir_all(dir).map_err(failed(dir))?;
        let lock_path = dir.join(LOCK);
        let mut lock = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&lock_path)
            .map_err(failed(&lock_path))?;
        match lock.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                let mut holder = String::new();
                let _ = lock.read_to_string(&mut holder);
                let holder = holder.trim();
                let who = if holder.is_empty() { "another process".to_string() } else { format!("process {holder}") };
                let busy = std::io::Error::other(format!("{who} is writing there; wait for it or use another folder"));
                return Err(OutputError { path: dir.to_path_buf(), error: busy });
            }
            Err(TryLockError::Error(e)) => return Err(failed(&lock_path)(e)),
        }
        lock.set_len(0).and_then(|()| lock.rewind()).map_err(failed(&lock_path))?;
        write!(lock, "{}", std::process::id()).map_err(failed(&lock_path))?;
        let inputs: Vec<PathBuf> = inputs.iter().filter_map(|p| p.canonicalize().ok()).collect();
        recover(dir, &inputs)?;
        let staging = dir.join(STAGING);
        std::fs::create_dir(&staging).map_err(failed(&staging))?;
        ACTIVE.lock().unwrap_or_else(|e| e.into_inner()).push(staging.clone());
        Ok(Self { dir: dir.to_path_buf(), staging, inputs, _lock: lock })
    }

    pub fn staging(&self) -> &Path {
        &self.staging
    }

    /// `name` in this folder is one of the job's inputs.
    pub fn is_input(&self, name: &str) -> bool {
        is_input(&self.dir.join(name), &self.inputs)
    }

    /// Refuses to write `name` where it would replace an input.
    pub fn check_not_input(&self, name: &str) -> Result<(), OutputError> {
        if !self.is_input(name) {
            return Ok(());
        }
        let error = std::io::Error::other("it is an input of this job; write the outputs to another folder");
        Err(OutputError { path: self.dir.join(name), error })
    }

    /// Moves the staged files (already in the staging folder under their
    /// names) into place; with a manifest, removes the files of the
    /// previous manifest that this one does not list, and writes it.
    pub fn commit(&self, manifest: Option<&Manifest>) -> Result<(), OutputError> {
        let _renaming = ACTIVE.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(manifest) = manifest {
            let path = self.staging.join(MANIFEST);
            let text = serde_json::to_string_pretty(manifest).map_err(std::io::Error::other).map_err(failed(&path))?;
            std::fs::write(&path, text + "\n").map_err(failed(&path))?;
        }
        let marker = self.staging.join(COMMITTING);
        File::create(&marker).map_err(failed(&marker))?;
        roll_forward(&self.dir, &self.inputs)
    }
}

impl Drop for Folder {
    fn drop(&mut self) {
        let mut active = ACTIVE.lock().unwrap_or_else(|e| e.into_inner());
        active.retain(|s| s != &self.staging);
        // After a commit the folder is gone; after an error it holds the unfinished files,
        // unless a commit was renaming them: the next writer completes it.
        if !self.staging.join(COMMITTING).exists() {
            let _ = std::fs::remove_dir_all(&self.staging);
        }
    }
}

/// Removes this process's staging folders (for an interrupt), waiting for a
/// commit that is renaming to finish first.
pub fn abandon_staging() {
    let active = ACTIVE.lock().unwrap_or_else(|e| e.into_inner());
    for staging in active.iter() {
        let _ = std::fs::remove_dir_all(staging);
    }
}

/// What a killed writer left: a commit under way is completed, anything
/// else staged is removed.
fn recover(dir: &Path, inputs: &[PathBuf]) -> Result<(), OutputError> {
    let staging = dir.join(STAGING);
    if staging.join(COMMITTING).exists() {
        roll_forward(dir, inputs)?;
    } else if staging.exists() {
        std::fs::remove_dir_all(&staging).map_err(failed(&staging))?;
    }
    // Temporary files of earlier versions, which staged beside the outputs.
    if let Ok(entries) = std::fs::read_dir(dir) {
        for entry in entries.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            if name.starts_with(".engrave-") && name.ends_with(".partial") {
                let _ = std::fs::remove_file(entry.path());
            }
        }
    }
    Ok(())
}

/// `path` is one of `inputs` (canonical paths).
fn is_input(path: &Path, inputs: &[PathBuf]) -> bool {
    path.canonicalize().is_ok_and(|real| inputs.contains(&real))
}

fn read_manifest(path: &Path) -> Option<Manifest> {
    serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()
}

/// Renames every file of the staging folder into `dir`, the manifest last,
/// after removing the previous manifest's files that the new one lacks.
fn roll_forward(dir: &Path, inputs: &[PathBuf]) -> Result<(), OutputError> {
    let staging = dir.join(STAGING);
    let new = read_manifest(&staging.join(MANIFEST));
    let entries = std::fs::read_dir(&staging).map_err(failed(&staging))?;
    for entry in entries {
        let entry = entry.map_err(failed(&staging))?;
        let name = entry.file_name();
        if name == COMMITTING || name == MANIFEST {
            continue;
        }
        let target = dir.join(&name);
        std::fs::rename(entry.path(), &target).map_err(failed(&target))?;
    }
    if let Some(new) = &new {
        if let Some(old) = read_manifest(&dir.join(MANIFEST)) {
            for stale in old.files.iter().filter(|f| !new.files.contains(f)) {
                let path = dir.join(stale);
                // Only plain names: a manifest never points outside its folder.
                if !is_input(&path, inputs) && Path::new(stale).file_name().is_some_and(|n| n == stale.as_str()) {
                    let _ = std::fs::remove_file(&path);
                }
            }
        }
        let target = dir.join(MANIFEST);
        std::fs::rename(staging.join(MANIFEST), &target).map_err(failed(&target))?;
    }
    let _ = std::fs::remove_file(staging.join(COMMITTING));
    std::fs::remove_dir(&staging).map_err(failed(&staging))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn manifest(files: &[&str]) -> Manifest {
        let files = files.iter().map(|f| f.to_string()).collect();
        Manifest { engrave: "0".into(), command: "run".into(), job: "j".into(), files }
    }

    /// A commit killed while renaming is completed by the next writer: its
    /// files move in, the previous manifest's other files go, its manifest
    /// is written; a staging folder that was not committing is dropped.
    #[test]
    fn the_next_writer_completes_a_killed_commit() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        std::fs::write(d.join(MANIFEST), serde_json::to_string(&manifest(&["a.txt", "old.txt"])).unwrap()).unwrap();
        std::fs::write(d.join("old.txt"), "old").unwrap();
        std::fs::write(d.join("a.txt"), "old a").unwrap();
        let staging = d.join(STAGING);
        std::fs::create_dir(&staging).unwrap();
        std::fs::write(staging.join("a.txt"), "new a").unwrap();
        std::fs::write(staging.join(MANIFEST), serde_json::to_string(&manifest(&["a.txt"])).unwrap()).unwrap();
        File::create(staging.join(COMMITTING)).unwrap();
        let folder = Folder::open(d, &[]).unwrap();
        assert_eq!(std::fs::read_to_string(d.join("a.txt")).unwrap(), "new a");
        assert!(!d.join("old.txt").exists());
        assert_eq!(read_manifest(&d.join(MANIFEST)), Some(manifest(&["a.txt"])));
        drop(folder);
        assert!(!staging.exists());
        std::fs::create_dir(&staging).unwrap();
        std::fs::write(staging.join("a.txt"), "unfinished").unwrap();
        drop(Folder::open(d, &[]).unwrap());
        assert_eq!(std::fs::read_to_string(d.join("a.txt")).unwrap(), "new a", "an unfinished set is dropped");
    }
}
