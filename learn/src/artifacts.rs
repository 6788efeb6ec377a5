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

/// The SHA-256 sidecar of a checkpoint (`<checkpoint>.sha256`): one line,
/// the hex digest of the checkpoint's bytes.
pub fn digest_path(checkpoint: &Path) -> PathBuf {
    let mut p = checkpoint.as_os_str().to_owned();
    p.push(".sha256");
    PathBuf::from(p)
}

fn digest_line(bytes: &[u8]) -> String {
    use sha2::{Digest, Sha256};
    format!("{}\n", harness_core::fsio::hex(&Sha256::digest(bytes)))
}

/// Checks a checkpoint against its digest sidecar before it is loaded: a
/// flipped byte in a cached checkpoint (BC's collision 42% -> 92%, no
/// message) is an error naming the file. A checkpoint without a sidecar
/// (written before digests, or a user's `checkpoint:` file) is loaded as
/// it is; with `adopt` (a checkpoint in the cache) its digest is recorded
/// now, so later damage is caught.
pub fn verify_checkpoint(checkpoint: &Path, adopt: bool) -> Result<(), LearnError> {
    let io = |path: &Path, source| LearnError::Io {
        path: path.to_path_buf(),
        source,
    };
    let bytes = harness_core::fsio::read_bounded(checkpoint, harness_core::fsio::MAX_CHECKPOINT_BYTES)
        .map_err(|e| io(checkpoint, e))?;
    let sidecar = digest_path(checkpoint);
    match harness_core::fsio::read_to_string_bounded(&sidecar, 1024) {
        Ok(want) => {
            if want.trim() != digest_line(&bytes).trim() {
                return Err(LearnError::Checkpoint(format!(
                    "{} does not match the digest recorded when it was written ({}): the file is damaged or \
                     was changed",
                    checkpoint.display(),
                    sidecar.display()
                )));
            }
            Ok(())
        }
        Err(_) if adopt => write_atomic(&sidecar, digest_line(&bytes).as_bytes()),
        Err(_) => Ok(()),
    }
}

/// One trainer per checkpoint: `<checkpoint>.lock`, created exclusively
/// with the owner's pid, removed on drop. Two processes training one cache
/// key at once wrote a checkpoint neither run would reproduce; now the
/// second waits for the first and loads what it wrote.
pub struct TrainLock {
    path: PathBuf,
}

impl TrainLock {
    /// Takes the lock of `checkpoint`, waiting while a live process holds
    /// it (a lock left by a dead one is taken over). Returns the lock and
    /// whether another process held it meanwhile (then the checkpoint may
    /// now exist).
    pub fn acquire(checkpoint: &Path) -> Result<(TrainLock, bool), LearnError> {
        let mut p = checkpoint.as_os_str().to_owned();
        p.push(".lock");
        let path = PathBuf::from(p);
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| LearnError::Io {
                path: dir.to_path_buf(),
                source,
            })?;
        }
        let mut waited = false;
        loop {
            match std::fs::OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(mut f) => {
                    use std::io::Write;
                    let _ = writeln!(f, "{}", std::process::id());
                    return Ok((TrainLock { path }, waited));
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let owner = std::fs::read_to_string(&path)
                        .ok()
                        .and_then(|t| t.trim().parse::<u32>().ok());
                    // A lock being written has no pid yet: it waits unless old.
                    let alive =
                        harness_core::fsio::writer_alive(owner, &path, std::time::Duration::from_secs(6 * 3600));
                    if alive {
                        waited = true;
                        std::thread::sleep(std::time::Duration::from_millis(250));
                    } else {
                        let _ = std::fs::remove_file(&path);
                    }
                }
                Err(source) => return Err(LearnError::Io { path, source }),
            }
        }
    }
}

impl Drop for TrainLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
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
        write_atomic(
            &digest_path(self.checkpoint),
            digest_line(&self.checkpoint_bytes).as_bytes(),
        )?;
        write_atomic(self.checkpoint, &self.checkpoint_bytes)?;
        let _ = std::fs::remove_file(partial_path(self.checkpoint));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reliability item 7: a second trainer of one key waits for the first.
    #[test]
    fn one_trainer_per_checkpoint() {
        let dir = std::env::temp_dir().join(format!("harness-lock-{}", std::process::id()));
        let ckpt = dir.join("x-lock.bpk");
        let (first, waited) = TrainLock::acquire(&ckpt).unwrap();
        assert!(!waited);
        drop(first);
        // A lock held by a live foreign process (pid 1) makes a taker wait;
        // one of a dead process is taken over.
        let lock = {
            let mut p = ckpt.as_os_str().to_owned();
            p.push(".lock");
            PathBuf::from(p)
        };
        std::fs::write(&lock, "4294967295\n").unwrap();
        let (l, waited) = TrainLock::acquire(&ckpt).unwrap();
        assert!(!waited, "a dead owner's lock is taken over");
        drop(l);
        assert!(!lock.exists(), "released on drop");
        if cfg!(target_os = "linux") {
            std::fs::write(&lock, "1\n").unwrap();
            let taker = {
                let ckpt = ckpt.clone();
                std::thread::spawn(move || TrainLock::acquire(&ckpt).map(|(_, w)| w))
            };
            std::thread::sleep(std::time::Duration::from_millis(600));
            assert!(!taker.is_finished(), "waits while pid 1 holds it");
            std::fs::remove_file(&lock).unwrap();
            assert!(taker.join().unwrap().unwrap(), "then takes it, saying it waited");
        }
    }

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
        verify_checkpoint(&ckpt, false).unwrap();
        // Reliability item 5: one flipped byte is caught.
        std::fs::write(&ckpt, b"weighs").unwrap();
        let e = verify_checkpoint(&ckpt, false).unwrap_err().to_string();
        assert!(e.contains("does not match the digest"), "{e}");
        // Without a sidecar: loaded as is, or the digest adopted.
        std::fs::remove_file(digest_path(&ckpt)).unwrap();
        verify_checkpoint(&ckpt, false).unwrap();
        assert!(!digest_path(&ckpt).exists());
        verify_checkpoint(&ckpt, true).unwrap();
        assert!(digest_path(&ckpt).exists());
        assert_eq!(std::fs::read(ckpt.with_extension("json")).unwrap(), b"{}");
        assert!(!partial_path(&ckpt).exists());
        assert_eq!(
            cached_checkpoint(&dir, "bc", "e07969210b3bf19d9c2d"),
            dir.join("bc-e07969210b3bf19d.bpk")
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
