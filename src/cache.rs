//! What engrave keeps on disk for the next run (compiled kernels, distance
//! fields): where, under which key, and how a file is written whole.

use std::path::{Path, PathBuf};

/// `$variable`, else `$XDG_CACHE_HOME/engrave/name`, else `~/.cache/engrave/name`.
pub fn cache_dir(variable: &str, name: &str) -> Option<PathBuf> {
    if let Some(dir) = std::env::var_os(variable) {
        return Some(PathBuf::from(dir));
    }
    let base = std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))?;
    Some(base.join("engrave").join(name))
}

/// FNV-1a: a hash that stays the same across builds and Rust versions.
#[derive(Debug, Clone, Copy)]
pub struct StableHash(u64);

impl Default for StableHash {
    fn default() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }
}

impl StableHash {
    /// Takes in `bytes`.
    pub fn bytes(&mut self, bytes: &[u8]) -> &mut Self {
        for &byte in bytes {
            self.0 ^= byte as u64;
            self.0 = self.0.wrapping_mul(0x0100_0000_01b3);
        }
        self
    }

    /// Takes in `bytes` and ends a part (so that parts cannot run into each other).
    pub fn part(&mut self, bytes: &[u8]) -> &mut Self {
        self.bytes(bytes).bytes(&[0xff])
    }

    pub fn finish(&self) -> u64 {
        self.0
    }
}

/// The hash of `parts`, each ended ([`StableHash::part`]).
pub fn stable_hash(parts: &[&[u8]]) -> u64 {
    let mut hash = StableHash::default();
    parts.iter().for_each(|p| _ = hash.part(p));
    hash.finish()
}

/// Writes `bytes` to `file` whole: a temporary file beside it, renamed over it.
pub fn store(file: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = file.parent().expect("cache files live in a directory");
    std::fs::create_dir_all(dir)?;
    let mut tmp = tempfile::NamedTempFile::new_in(dir)?;
    std::io::Write::write_all(&mut tmp, bytes)?;
    tmp.persist(file).map(|_| ()).map_err(|e| e.error)
}
