//! The one artifact convention of every learned kind (BC, CIMRL, SAC): a
//! checkpoint `<prefix>-<key16>.bpk` under the cache (or the agent's
//! `checkpoint:`), its sidecars beside it (`.json` with the config and key,
//! `.curve.csv`, `.curve.png`), each written atomically, and the
//! checkpoint written **last**, so its presence marks a complete run and a
//! kill in between leaves only sidecars a later run overwrites. Partial
//! (resumable) state lives beside it as `<checkpoint>.partial`.

use crate::error::LearnError;
use std::path::{Path, PathBuf};

/// The cache directory: `$HARNESS_CACHE` or `target/harness-cache`.
pub fn cache_dir() -> PathBuf {
    std::env::var_os("HARNESS_CACHE")
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("target/harness-cache"))
}

/// The cached checkpoint of a kind's `prefix` and config `key` in `cache`.
pub fn cached_checkpoint(cache: &Path, prefix: &str, key: &str) -> PathBuf {
    cache.join(format!("{prefix}-{}.bpk", &key[..key.len().min(16)]))
}

/// The partial checkpoint beside `checkpoint`.
pub fn partial_path(checkpoint: &Path) -> PathBuf {
    let mut p = checkpoint.as_os_str().to_owned();
    p.push(".partial");
    PathBuf::from(p)
}

/// Writes `bytes` to `path` atomically (harness-core's helper: temporary
/// file in the same folder, then rename), creating the folder.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), LearnError> {
    harness_core::fsio::write_atomic(path, bytes).map_err(|source| LearnError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// A finished training's files: sidecars, each atomically, then the
/// checkpoint; then the partial state is removed (the run is complete).
pub struct Artifacts<'a> {
    pub checkpoint: &'a Path,
    /// `(path, bytes)` written before the checkpoint.
    pub sidecars: Vec<(PathBuf, Vec<u8>)>,
    pub checkpoint_bytes: Vec<u8>,
}

impl Artifacts<'_> {
    pub fn write(self) -> Result<(), LearnError> {
        for (path, bytes) in &self.sidecars {
            write_atomic(path, bytes)?;
        }
        write_atomic(self.checkpoint, &self.checkpoint_bytes)?;
        let _ = std::fs::remove_file(partial_path(self.checkpoint));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sidecars_come_first_and_the_partial_goes() {
        let dir = std::env::temp_dir().join(format!("harness-artifacts-{}", std::process::id()));
        let ckpt = dir.join("x-0123.bpk");
        write_atomic(&partial_path(&ckpt), b"partial").unwrap();
        Artifacts {
            checkpoint: &ckpt,
            sidecars: vec![(ckpt.with_extension("json"), b"{}".to_vec())],
            checkpoint_bytes: b"weights".to_vec(),
        }
        .write()
        .unwrap();
        assert_eq!(std::fs::read(&ckpt).unwrap(), b"weights");
        assert_eq!(std::fs::read(ckpt.with_extension("json")).unwrap(), b"{}");
        assert!(!partial_path(&ckpt).exists());
        assert_eq!(
            cached_checkpoint(&dir, "bc", "e07969210b3bf19d9c2d"),
            dir.join("bc-e07969210b3bf19d.bpk")
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
