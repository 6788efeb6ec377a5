//! Files in and out, the two ways every crate of harness touches the file
//! system: reads bounded by an explicit size limit (a suite, a log or an
//! MCAP file that turns out to be `/dev/zero`, or a 40 GB file given by
//! mistake, fails at once with the limit in the message instead of growing
//! until the machine kills the process), and writes that replace a file
//! only once it is complete (temporary name beside it, then a rename), so a
//! process killed mid-write never leaves a truncated file under a final
//! name. It is the one copy of these helpers below every other crate;
//! directories written as a unit (a run's outputs) build on it in the CLI.

use std::fs::File;
use std::io::{BufWriter, Read, Seek, Write};
use std::path::{Path, PathBuf};

/// Largest suite file, included suite, `harness mine` index, shard or run
/// manifest, or gate baseline read (16 MiB: hand-written YAML and JSON).
pub const MAX_TEXT_FILE_BYTES: u64 = 16 << 20;
/// Largest recorded log file (WOMD JSON, CommonRoad XML) read whole
/// (256 MiB; the real files are a few MB).
pub const MAX_LOG_FILE_BYTES: u64 = 256 << 20;
/// Largest MCAP file (recording or scene corpus) read whole (256 MiB).
pub const MAX_MCAP_FILE_BYTES: u64 = 256 << 20;
/// Largest checkpoint, partial (resume) state or episode shard read whole
/// (1 GiB; today's checkpoints are a few MB).
pub const MAX_CHECKPOINT_BYTES: u64 = 1 << 30;

/// `n` bytes for messages: "16 MiB", "1.5 KiB", "7 bytes".
pub fn human_bytes(n: u64) -> String {
    const UNITS: [(&str, u64); 3] = [("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)];
    for (unit, size) in UNITS {
        if n >= size {
            return if n % size == 0 {
                format!("{} {unit}", n / size)
            } else {
                format!("{:.1} {unit}", n as f64 / size as f64)
            };
        }
    }
    format!("{n} bytes")
}

/// The error of a read that went past `limit`.
fn too_large(limit: u64) -> std::io::Error {
    std::io::Error::new(
        std::io::ErrorKind::FileTooLarge,
        format!("larger than the {} limit for this kind of file", human_bytes(limit)),
    )
}

/// Reads at most `limit` bytes of `path`; a longer file (or an endless one,
/// such as a device) is an error naming the limit. Memory stays within the
/// limit plus one chunk whatever the file claims to be.
pub fn read_bounded(path: &Path, limit: u64) -> std::io::Result<Vec<u8>> {
    refuse_unopenable(path)?;
    let file = File::open(path)?;
    // Regular files announce their size: refuse before reading anything.
    let announced = file.metadata().map(|m| m.len()).unwrap_or(0);
    if announced > limit {
        return Err(too_large(limit));
    }
    // Reading one byte past the limit proves it is exceeded. The buffer
    // grows by doubling but never past limit + 1 (a plain read_to_end
    // would double past it), so an endless file costs at most the limit.
    let cap_max = limit.saturating_add(1);
    let mut reader = file;
    let mut cap = announced.saturating_add(1).max(8 << 10).min(cap_max);
    let mut bytes: Vec<u8> = Vec::new();
    loop {
        let before = bytes.len() as u64;
        bytes.reserve_exact((cap - before) as usize);
        (&mut reader).take(cap - before).read_to_end(&mut bytes)?;
        if bytes.len() as u64 > limit {
            return Err(too_large(limit));
        }
        if (bytes.len() as u64) < cap {
            return Ok(bytes);
        }
        cap = cap.saturating_mul(2).min(cap_max);
    }
}

/// Refuses, before opening, what opening would block on or reading could
/// not make sense of: a FIFO (`open` waits for a writer forever), a socket,
/// a directory, a device (`/dev/zero` is endless, `/dev/tty` waits for a
/// user): inputs are regular files only.
fn refuse_unopenable(path: &Path) -> std::io::Result<()> {
    let Ok(meta) = std::fs::metadata(path) else {
        // Missing and unreadable files get open's own error.
        return Ok(());
    };
    let t = meta.file_type();
    let what = if t.is_dir() {
        Some("a directory")
    } else {
        #[cfg(unix)]
        {
            use std::os::unix::fs::FileTypeExt;
            if t.is_fifo() {
                Some("a FIFO (named pipe)")
            } else if t.is_socket() {
                Some("a socket")
            } else if t.is_char_device() || t.is_block_device() {
                Some("a device")
            } else {
                None
            }
        }
        #[cfg(not(unix))]
        None
    };
    match what {
        Some(w) => Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("is {w}, not a regular file"),
        )),
        None => Ok(()),
    }
}

/// [`read_bounded`] as UTF-8 text.
pub fn read_to_string_bounded(path: &Path, limit: u64) -> std::io::Result<String> {
    String::from_utf8(read_bounded(path, limit)?)
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, format!("not UTF-8 text: {e}")))
}

/// The temporary name a file is written under before it replaces `path`:
/// a hidden name in the same folder (so the rename stays on one file
/// system), tagged with the process id (two writers never share one).
pub fn temp_path_for(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp{}", std::process::id()))
}

/// Whether a file name is one [`temp_path_for`] makes (a leftover of a
/// killed writer when found later).
pub fn is_temp_name(name: &str) -> bool {
    name.starts_with('.')
        && name
            .rsplit_once(".tmp")
            .is_some_and(|(_, pid)| !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()))
}

/// A file being written under its temporary name; [`AtomicFile::commit`]
/// renames it into place. Dropped without a commit (an error on the way),
/// the temporary file is removed and `path` is untouched.
pub struct AtomicFile {
    path: PathBuf,
    tmp: PathBuf,
    out: Option<BufWriter<File>>,
}

impl AtomicFile {
    /// Starts writing `path` (its folder is created). A `path` that exists
    /// and is not a regular file (a FIFO, a device such as /dev/full, a
    /// socket, a folder) is refused: the rename would replace the node
    /// itself, which is never what a user naming it meant.
    pub fn create(path: &Path) -> std::io::Result<Self> {
        if let Ok(m) = std::fs::metadata(path)
            && !m.is_file()
        {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!(
                    "{} exists and is not a regular file ({}); refusing to replace it",
                    path.display(),
                    kind_of(&m)
                ),
            ));
        }
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)?;
        }
        let tmp = temp_path_for(path);
        let out = BufWriter::new(File::create(&tmp)?);
        Ok(Self {
            path: path.to_path_buf(),
            tmp,
            out: Some(out),
        })
    }

    /// The final path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Flushes, syncs and renames the file into place.
    pub fn commit(mut self) -> std::io::Result<()> {
        let out = self.out.take().expect("an AtomicFile is committed once");
        let done = out
            .into_inner()
            .map_err(|e| e.into_error())
            .and_then(|file| file.sync_all())
            .and_then(|()| std::fs::rename(&self.tmp, &self.path));
        if done.is_err() {
            let _ = std::fs::remove_file(&self.tmp);
        }
        done
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.out.as_mut().expect("not committed").write(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.out.as_mut().expect("not committed").flush()
    }
}

/// Seekable, for writers that patch what they wrote (the MCAP writer).
impl Seek for AtomicFile {
    fn seek(&mut self, pos: std::io::SeekFrom) -> std::io::Result<u64> {
        self.out.as_mut().expect("not committed").seek(pos)
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.out.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Lower-case hex of `bytes` (digests in keys, manifests and file names).
pub fn hex(bytes: &[u8]) -> String {
    use std::fmt::Write as _;
    bytes.iter().fold(String::with_capacity(bytes.len() * 2), |mut s, b| {
        let _ = write!(s, "{b:02x}");
        s
    })
}

/// Writes `bytes` to `path` atomically: a reader (or a later run) sees the
/// old file or the whole new one, never a part.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut f = AtomicFile::create(path)?;
    f.write_all(bytes)?;
    f.commit()
}

/// Whether the writer that left `path` (a staging folder, a lock file)
/// may still be running: on Linux, whether process `pid` exists (our own
/// pid is a reused one, so not alive); elsewhere, or without a pid,
/// whether `path` changed within `max_age`. Output folders and training
/// locks both ask, so a live writer's files are never taken over.
pub fn writer_alive(pid: Option<u32>, path: &Path, max_age: std::time::Duration) -> bool {
    match pid {
        Some(pid) if pid == std::process::id() => false,
        Some(pid) if cfg!(target_os = "linux") => Path::new("/proc").join(pid.to_string()).exists(),
        _ => std::fs::metadata(path)
            .and_then(|m| m.modified())
            .ok()
            .and_then(|t| t.elapsed().ok())
            .is_some_and(|age| age < max_age),
    }
}

/// What a non-regular file is, for messages.
fn kind_of(m: &std::fs::Metadata) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        let t = m.file_type();
        if t.is_fifo() {
            return "a FIFO";
        }
        if t.is_char_device() || t.is_block_device() {
            return "a device";
        }
        if t.is_socket() {
            return "a socket";
        }
    }
    if m.is_dir() {
        "a directory"
    } else {
        "not a regular file"
    }
}

#[cfg(test)]
mod tests {
    /// Reliability item 2: writing onto a FIFO or a device node (export-mcap
    /// and render -o replaced /dev/full as root) is refused, the node kept.
    #[test]
    fn an_atomic_write_never_replaces_a_fifo_device_or_folder() {
        let dir = std::env::temp_dir().join(format!("harness-fsio-node-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("sub")).unwrap();
        let e = super::write_atomic(&dir.join("sub"), b"x").unwrap_err().to_string();
        assert!(e.contains("a directory"), "{e}");
        let pipe = dir.join("p");
        if std::process::Command::new("mkfifo")
            .arg(&pipe)
            .status()
            .is_ok_and(|s| s.success())
        {
            let e = super::write_atomic(&pipe, b"x").unwrap_err().to_string();
            assert!(e.contains("a FIFO"), "{e}");
            assert!(
                std::fs::metadata(&pipe).is_ok_and(|m| !m.is_file()),
                "the FIFO is still there"
            );
        }
        #[cfg(unix)]
        {
            let e = super::write_atomic(std::path::Path::new("/dev/null"), b"x")
                .unwrap_err()
                .to_string();
            assert!(e.contains("a device"), "{e}");
        }
        super::write_atomic(&dir.join("f"), b"x").unwrap();
        super::write_atomic(&dir.join("f"), b"y").unwrap();
        assert_eq!(std::fs::read(dir.join("f")).unwrap(), b"y");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn fifos_and_directories_are_refused_before_opening() {
        let dir = std::env::temp_dir().join(format!("harness-fsio-fifo-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let e = read_bounded(&dir, 1 << 20).unwrap_err().to_string();
        assert!(e.contains("is a directory"), "{e}");
        let pipe = dir.join("p");
        if std::process::Command::new("mkfifo")
            .arg(&pipe)
            .status()
            .is_ok_and(|s| s.success())
        {
            let e = read_bounded(&pipe, 1 << 20).unwrap_err().to_string();
            assert!(e.contains("FIFO"), "{e}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    use super::*;

    fn dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("harness-fsio-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn bounded_reads_refuse_endless_and_large_files() {
        let d = dir("bounded");
        let p = d.join("f.txt");
        std::fs::write(&p, b"0123456789").unwrap();
        assert_eq!(read_bounded(&p, 10).unwrap(), b"0123456789");
        let e = read_bounded(&p, 9).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::FileTooLarge);
        assert!(e.to_string().contains("9 bytes limit"), "{e}");
        if Path::new("/dev/zero").exists() {
            // A device is refused before anything is read.
            let e = read_bounded(Path::new("/dev/zero"), 1 << 20).unwrap_err();
            assert!(e.to_string().contains("a device, not a regular file"), "{e}");
        }
    }

    #[test]
    fn an_atomic_write_leaves_the_old_file_until_it_is_complete() {
        let d = dir("atomic");
        let p = d.join("a.json");
        write_atomic(&p, b"old").unwrap();
        {
            let mut f = AtomicFile::create(&p).unwrap();
            f.write_all(b"half").unwrap();
            // Dropped without commit: as if the write failed midway.
        }
        assert_eq!(std::fs::read(&p).unwrap(), b"old");
        let left: Vec<_> = std::fs::read_dir(&d).unwrap().collect();
        assert_eq!(left.len(), 1, "the temporary file is removed");
        write_atomic(&p, b"new").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"new");
        assert!(is_temp_name(&temp_path_for(&p).file_name().unwrap().to_string_lossy()));
        assert!(!is_temp_name("a.json"));
    }
}
