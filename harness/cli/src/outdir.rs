//! Output folders written as a unit. A run, a shard or a merge writes
//! every file into a hidden staging folder inside the output folder first;
//! only when all are complete is whatever an earlier run, shard or merge
//! left in the folder cleared (its manifest first, so the folder stops
//! claiming to be complete: the known output files, `sweep-*.png`,
//! `curve-*.png`, `tradeoff-*.png`, recordings and thumbnails), the new files renamed to their final names,
//! and a manifest listing each with its SHA-256 (`run.json` for a run or a
//! merge, the shard manifest for a shard) written last, atomically. So a
//! process killed at any moment leaves the earlier complete run, the new
//! complete run, or no manifest and files of one run only, none truncated;
//! and a folder's manifest always vouches for exactly the bytes beside it.
//! Staging folders and temporary files of killed writers are removed by
//! the next writer of the folder. Nothing else in the folder is touched,
//! so `--out` may point at a folder that holds other things; but a folder
//! holding files of those names without a harness manifest is refused
//! (they are a user's, not an earlier run's), and so is `/`.

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// The manifest of a complete unsharded run or merge.
pub const RUN_MANIFEST: &str = "run.json";
/// The manifest of a complete shard (`crate::shard`).
pub const SHARD_MANIFEST: &str = "manifest.json";
/// The format tag of run manifests.
pub const RUN_MANIFEST_FORMAT: &str = "harness-run/1";

/// Prefix of staging folders (hidden; the process id follows).
const STAGING_PREFIX: &str = ".harness-staging-";

/// Files any earlier run, shard or merge may have written at the top of a
/// folder (besides the plots of `PREVIOUS_PREFIXES`), manifests first.
const PREVIOUS_FILES: &[&str] = &[
    RUN_MANIFEST,
    SHARD_MANIFEST,
    "episodes.parquet",
    "episodes.csv",
    "steps.parquet",
    "summary.json",
    "report.md",
    "report.html",
    "gates.xml",
];

/// Name prefixes of the plots at the top of a folder (`.png`).
const PREVIOUS_PREFIXES: &[&str] = &["sweep-", "curve-", "tradeoff-"];

/// Folders of per-episode files and the extension of what harness puts
/// there (anything else in them is left alone).
const PREVIOUS_DIRS: &[(&str, &str)] = &[("recordings", "mcap"), ("thumbnails", "png")];

/// One file a manifest vouches for.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FileDigest {
    /// Relative to the folder, `/`-separated.
    pub path: String,
    pub bytes: u64,
    /// SHA-256, lowercase hex.
    pub sha256: String,
}

/// SHA-256 of bytes, lowercase hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    harness_core::fsio::hex(&Sha256::digest(bytes))
}

/// The digest of the file at `dir/rel`.
pub fn digest_file(dir: &Path, rel: &str) -> Result<FileDigest> {
    let path = dir.join(rel);
    let bytes = std::fs::read(&path).with_context(|| format!("cannot read {}", path.display()))?;
    Ok(FileDigest {
        path: rel.to_string(),
        bytes: bytes.len() as u64,
        sha256: sha256_hex(&bytes),
    })
}

/// Checks that each listed file under `dir` has the recorded size and
/// SHA-256; the error names the file and says what differs.
pub fn verify_files(dir: &Path, files: &[FileDigest], manifest: &Path) -> Result<()> {
    for f in files {
        let rel = Path::new(&f.path);
        if rel.is_absolute() || rel.components().any(|c| !matches!(c, std::path::Component::Normal(_))) {
            bail!(
                "{}: lists `{}`, which is not a path inside the folder",
                manifest.display(),
                f.path
            );
        }
        let path = dir.join(rel);
        let bytes = std::fs::read(&path).with_context(|| {
            format!(
                "{}: vouches for {}, which cannot be read",
                manifest.display(),
                path.display()
            )
        })?;
        let sha = sha256_hex(&bytes);
        if bytes.len() as u64 != f.bytes || sha != f.sha256 {
            bail!(
                "{}: {} bytes with SHA-256 {sha}, but {} records {} bytes with SHA-256 {}: the file is not the one \
                 this manifest was written with (replaced or damaged since)",
                path.display(),
                bytes.len(),
                manifest.display(),
                f.bytes,
                f.sha256
            );
        }
    }
    Ok(())
}

/// The manifest of a complete run or merge (`run.json`): a pure function
/// of the outputs, so it is byte-identical across thread counts, runs and
/// merges like they are.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunManifest {
    pub format: String,
    pub suite_name: String,
    pub suite_hash: String,
    pub code_version: String,
    /// Episodes of the run.
    pub episodes: u64,
    /// Every other file of the run, sorted by path.
    pub files: Vec<FileDigest>,
}

/// An output folder being written (see the module doc).
pub struct OutputDir {
    dir: PathBuf,
    staging: PathBuf,
    files: BTreeSet<String>,
    committed: bool,
}

fn remove_file_if_there(path: &Path) -> Result<()> {
    match std::fs::remove_file(path) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(e).with_context(|| format!("cannot remove the earlier {}", path.display())),
    }
}

/// Removes `dir`'s files with extension `ext` (and temporary files), one
/// level of subfolders deep, then the folders left empty.
fn clear_dir_of(dir: &Path, ext: &str, depth: usize) -> Result<()> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(());
    };
    for e in entries {
        let e = e.with_context(|| format!("cannot list {}", dir.display()))?;
        let path = e.path();
        let name = e.file_name().to_string_lossy().into_owned();
        let ft = e
            .file_type()
            .with_context(|| format!("cannot inspect {}", path.display()))?;
        if ft.is_dir() && depth > 0 {
            clear_dir_of(&path, ext, depth - 1)?;
        } else if ft.is_file()
            && (harness_core::fsio::is_temp_name(&name)
                || path.extension().is_some_and(|x| x.eq_ignore_ascii_case(ext)))
        {
            remove_file_if_there(&path)?;
        }
    }
    // Only removes the folder when nothing else is in it.
    let _ = std::fs::remove_dir(dir);
    Ok(())
}

impl OutputDir {
    /// Opens `dir` for new outputs: creates it, removes what killed
    /// writers left (staging folders, temporary files) and makes a fresh
    /// staging folder. An earlier complete run stays until [`commit`](Self::commit).
    pub fn begin(dir: &Path) -> Result<Self> {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        refuse_foreign_folder(dir)?;
        for e in std::fs::read_dir(dir).with_context(|| format!("cannot list {}", dir.display()))? {
            let e = e.with_context(|| format!("cannot list {}", dir.display()))?;
            let name = e.file_name().to_string_lossy().into_owned();
            let path = e.path();
            if name.starts_with(STAGING_PREFIX)
                && e.file_type().is_ok_and(|t| t.is_dir())
                && !staging_writer_alive(&name, &path)
            {
                std::fs::remove_dir_all(&path).with_context(|| format!("cannot remove {}", path.display()))?;
            } else if harness_core::fsio::is_temp_name(&name) {
                remove_file_if_there(&path)?;
            }
        }
        let staging = dir.join(format!("{STAGING_PREFIX}{}", std::process::id()));
        std::fs::create_dir_all(&staging).with_context(|| format!("cannot create {}", staging.display()))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            staging,
            files: BTreeSet::new(),
            committed: false,
        })
    }

    /// The output folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The staging folder: write `rel` at `staging().join(rel)`, then [`add`](Self::add) it.
    pub fn staging(&self) -> &Path {
        &self.staging
    }

    /// Registers the output `rel` (`/`-separated, relative) and returns
    /// where to write it now; two outputs with one name are an error.
    pub fn add(&mut self, rel: &str) -> Result<PathBuf> {
        if rel.is_empty() || rel.split('/').any(|s| s.is_empty() || s == "." || s == "..") {
            bail!("`{rel}` is not a relative output path");
        }
        if !self.files.insert(rel.to_string()) {
            bail!(
                "two outputs would be written to {}: their names collide (after unsafe characters become `_`); \
                 rename one",
                self.dir.join(rel).display()
            );
        }
        let path = self.staging.join(rel);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).with_context(|| format!("cannot create {}", parent.display()))?;
        }
        Ok(path)
    }

    /// Stages the output `rel` with these bytes.
    pub fn write(&mut self, rel: &str, bytes: &[u8]) -> Result<()> {
        let path = self.add(rel)?;
        std::fs::write(&path, bytes).with_context(|| format!("cannot write {}", path.display()))
    }

    /// Moves every staged file to its final name, then writes the manifest
    /// `manifest_name` (made by `manifest` from the files' digests, in path
    /// order) atomically, last; returns the digests.
    pub fn commit(
        mut self,
        manifest_name: &str,
        manifest: impl FnOnce(&[FileDigest]) -> Result<Vec<u8>>,
    ) -> Result<Vec<FileDigest>> {
        let mut digests = Vec::with_capacity(self.files.len());
        for rel in &self.files {
            digests.push(digest_file(&self.staging, rel)?);
        }
        let text = manifest(&digests)?;
        for rel in &self.files {
            refuse_symlinks_on_the_way(&self.dir, rel)?;
        }
        for (sub, _) in PREVIOUS_DIRS {
            refuse_symlink(&self.dir, &self.dir.join(sub))?;
        }
        self.clear_previous()?;
        for rel in &self.files {
            let (from, to) = (self.staging.join(rel), self.dir.join(rel));
            if let Some(parent) = to.parent() {
                std::fs::create_dir_all(parent).with_context(|| format!("cannot create {}", parent.display()))?;
            }
            std::fs::rename(&from, &to).with_context(|| format!("cannot move {} into place", to.display()))?;
        }
        let path = self.dir.join(manifest_name);
        harness_core::fsio::write_atomic(&path, &text).with_context(|| format!("cannot write {}", path.display()))?;
        self.committed = true;
        let _ = std::fs::remove_dir_all(&self.staging);
        Ok(digests)
    }
}

/// Whether the writer of staging folder `name` (`.harness-staging-<pid>`)
/// may still be running: another run writing into the same `--out` must
/// not lose its staging to this one (two `--record` runs into one folder
/// deleted each other's). On Linux a writer is alive while its process
/// is; elsewhere, and for names without a pid, a folder younger than a day
/// is taken as alive. Our own pid's folder (a reused pid) is not.
fn staging_writer_alive(name: &str, path: &Path) -> bool {
    let pid = name.strip_prefix(STAGING_PREFIX).and_then(|p| p.parse::<u32>().ok());
    harness_core::fsio::writer_alive(pid, path, std::time::Duration::from_secs(24 * 3600))
}

/// A folder harness may clear outputs in: one it wrote before (a manifest,
/// or a staging folder of a writer killed mid-way), or one without any
/// file of the names it would clear. A user's `steps.parquet` or
/// `recordings/` beside their notes is not harness's to delete, and the
/// filesystem root is never an output folder.
fn refuse_foreign_folder(dir: &Path) -> Result<()> {
    let real = dir
        .canonicalize()
        .with_context(|| format!("cannot resolve {}", dir.display()))?;
    if real.parent().is_none() {
        bail!(
            "--out {}: the filesystem root is not an output folder; give a folder of its own",
            dir.display()
        );
    }
    for (sub, _) in PREVIOUS_DIRS {
        refuse_symlink(dir, &dir.join(sub))?;
    }
    let mut owned = [RUN_MANIFEST, SHARD_MANIFEST].iter().any(|m| dir.join(m).is_file());
    let mut theirs = Vec::new();
    for e in std::fs::read_dir(dir).with_context(|| format!("cannot list {}", dir.display()))? {
        let e = e.with_context(|| format!("cannot list {}", dir.display()))?;
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with(STAGING_PREFIX) {
            owned = true;
        } else if PREVIOUS_FILES.contains(&name.as_str())
            || PREVIOUS_DIRS.iter().any(|(d, _)| *d == name)
            || (PREVIOUS_PREFIXES.iter().any(|p| name.starts_with(p)) && name.ends_with(".png"))
        {
            theirs.push(name);
        }
    }
    if !owned && !theirs.is_empty() {
        theirs.sort();
        bail!(
            "--out {} holds {} but no harness manifest ({RUN_MANIFEST}): it is not a harness output folder, and \
             a run would replace those; give an empty or new folder, or move them away",
            dir.display(),
            theirs.join(", ")
        );
    }
    Ok(())
}

/// A symlink where harness would clear or write (`recordings -> /elsewhere`)
/// would let a run delete and write outside `--out`: refused.
fn refuse_symlink(dir: &Path, path: &Path) -> Result<()> {
    if std::fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_symlink()) {
        bail!(
            "{} is a symbolic link: a run into --out {} would clear and write files where it points; remove the link",
            path.display(),
            dir.display()
        );
    }
    Ok(())
}

/// Refuses `rel` (`/`-separated) under `dir` when any folder on its way
/// is a symlink (see `refuse_symlink`).
fn refuse_symlinks_on_the_way(dir: &Path, rel: &str) -> Result<()> {
    let mut at = dir.to_path_buf();
    let parts: Vec<&str> = rel.split('/').collect();
    for part in &parts[..parts.len().saturating_sub(1)] {
        at.push(part);
        refuse_symlink(dir, &at)?;
    }
    Ok(())
}

impl OutputDir {
    /// Removes what an earlier run, shard or merge wrote (manifests first).
    fn clear_previous(&self) -> Result<()> {
        let dir = &self.dir;
        for f in PREVIOUS_FILES {
            remove_file_if_there(&dir.join(f))?;
        }
        for (sub, ext) in PREVIOUS_DIRS {
            clear_dir_of(&dir.join(sub), ext, 1)?;
        }
        for e in std::fs::read_dir(dir).with_context(|| format!("cannot list {}", dir.display()))? {
            let e = e.with_context(|| format!("cannot list {}", dir.display()))?;
            let name = e.file_name().to_string_lossy().into_owned();
            if PREVIOUS_PREFIXES.iter().any(|p| name.starts_with(p)) && name.ends_with(".png") {
                remove_file_if_there(&e.path())?;
            }
        }
        Ok(())
    }
}

impl Drop for OutputDir {
    /// A failed write removes its staging folder (a killed one is removed
    /// by the next writer of the folder).
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.staging);
        }
    }
}

/// The run manifest's bytes for `files` (pretty JSON, trailing newline).
pub fn run_manifest_json(suite: &crate::Suite, episodes: u64, files: &[FileDigest]) -> Result<Vec<u8>> {
    let m = RunManifest {
        format: RUN_MANIFEST_FORMAT.into(),
        suite_name: suite.name.clone(),
        suite_hash: crate::shard::suite_hash(suite),
        code_version: crate::shard::code_version(),
        episodes,
        files: files.to_vec(),
    };
    Ok((serde_json::to_string_pretty(&m)? + "\n").into_bytes())
}

/// Whether two paths name the same folder (through `..`, symlinks and
/// relative spellings); a path that does not exist is no existing folder.
pub fn same_dir(a: &Path, b: &Path) -> bool {
    match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("harness-outdir-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_new_run_clears_what_an_earlier_one_left_and_nothing_else() {
        let d = temp("clear");
        for f in [
            "summary.json",
            "steps.parquet",
            "report.html",
            "manifest.json",
            "sweep-gap.png",
            "notes.txt",
        ] {
            std::fs::write(d.join(f), b"old").unwrap();
        }
        std::fs::create_dir_all(d.join("recordings/idm")).unwrap();
        std::fs::write(d.join("recordings/idm/x-e0.mcap"), b"old").unwrap();
        std::fs::create_dir_all(d.join("thumbnails")).unwrap();
        std::fs::write(d.join("thumbnails/idm-1.png"), b"old").unwrap();
        std::fs::write(d.join("thumbnails/keep.txt"), b"mine").unwrap();
        std::fs::create_dir_all(d.join(".harness-staging-4294967295")).unwrap();
        let mut out = OutputDir::begin(&d).unwrap();
        out.write("summary.json", b"new").unwrap();
        assert!(out.write("summary.json", b"again").is_err(), "one name, one output");
        let files = out
            .commit(RUN_MANIFEST, |f| Ok(format!("{}\n", f.len()).into_bytes()))
            .unwrap();
        assert_eq!(files.len(), 1);
        let mut left: Vec<String> = std::fs::read_dir(&d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        assert_eq!(left, ["notes.txt", "run.json", "summary.json", "thumbnails"]);
        assert_eq!(std::fs::read(d.join("summary.json")).unwrap(), b"new");
        assert!(d.join("thumbnails/keep.txt").exists());
        verify_files(&d, &files, &d.join(RUN_MANIFEST)).unwrap();
        std::fs::write(d.join("summary.json"), b"NEW").unwrap();
        let e = verify_files(&d, &files, &d.join(RUN_MANIFEST)).unwrap_err().to_string();
        assert!(e.contains("not the one this manifest was written with"), "{e}");
    }

    /// Reliability item 3: a folder with a user's files of the output names
    /// but no harness manifest is refused, untouched; so is `/`.
    #[test]
    fn a_folder_that_is_not_a_harness_output_is_refused_untouched() {
        let d = temp("foreign");
        std::fs::write(d.join("steps.parquet"), b"mine").unwrap();
        std::fs::write(d.join("notes.txt"), b"mine").unwrap();
        let e = OutputDir::begin(&d).err().unwrap().to_string();
        assert!(
            e.contains("steps.parquet") && e.contains("not a harness output folder"),
            "{e}"
        );
        assert_eq!(std::fs::read(d.join("steps.parquet")).unwrap(), b"mine");
        assert_eq!(std::fs::read_dir(&d).unwrap().count(), 2, "nothing staged");
        // Other files alone are fine, and so is a folder harness wrote.
        let other = temp("others");
        std::fs::write(other.join("notes.txt"), b"mine").unwrap();
        assert!(OutputDir::begin(&other).is_ok());
        std::fs::write(d.join(RUN_MANIFEST), b"{}").unwrap();
        assert!(OutputDir::begin(&d).is_ok());
        let e = OutputDir::begin(Path::new("/")).err().unwrap().to_string();
        assert!(e.contains("filesystem root"), "{e}");
    }

    /// Reliability item 1: a symlink planted inside --out is refused before
    /// anything is cleared or written through it.
    #[cfg(unix)]
    #[test]
    fn a_symlink_inside_the_output_folder_is_refused() {
        let d = temp("link");
        let elsewhere = temp("elsewhere");
        std::fs::write(elsewhere.join("precious.mcap"), b"mine").unwrap();
        std::os::unix::fs::symlink(&elsewhere, d.join("recordings")).unwrap();
        let e = OutputDir::begin(&d).err().unwrap().to_string();
        assert!(e.contains("symbolic link"), "{e}");
        // Planted after begin, under a deeper folder: refused at commit.
        let d2 = temp("link2");
        let mut out = OutputDir::begin(&d2).unwrap();
        out.write("recordings/idm/x.mcap", b"new").unwrap();
        std::fs::create_dir_all(d2.join("recordings")).unwrap();
        std::os::unix::fs::symlink(&elsewhere, d2.join("recordings/idm")).unwrap();
        let e = out
            .commit(RUN_MANIFEST, |_| Ok(b"{}".to_vec()))
            .unwrap_err()
            .to_string();
        assert!(e.contains("symbolic link"), "{e}");
        assert_eq!(std::fs::read(elsewhere.join("precious.mcap")).unwrap(), b"mine");
        assert!(!elsewhere.join("x.mcap").exists());
    }

    /// Reliability item 4: a run does not remove the staging folder of
    /// another live run into the same folder, only those of dead writers.
    #[cfg(target_os = "linux")]
    #[test]
    fn a_live_writers_staging_folder_is_kept() {
        let d = temp("live");
        // pid 1 is always alive; a pid above the kernel's maximum never is.
        std::fs::create_dir_all(d.join(".harness-staging-1")).unwrap();
        std::fs::create_dir_all(d.join(".harness-staging-4294967295")).unwrap();
        let out = OutputDir::begin(&d).unwrap();
        assert!(d.join(".harness-staging-1").is_dir(), "a live writer keeps its staging");
        assert!(
            !d.join(".harness-staging-4294967295").exists(),
            "a dead writer's is removed"
        );
        drop(out);
    }

    #[test]
    fn a_failed_write_leaves_the_earlier_run_and_no_staging_folder() {
        let d = temp("fail");
        std::fs::write(d.join("report.md"), b"earlier").unwrap();
        std::fs::write(d.join("run.json"), b"earlier").unwrap();
        {
            let mut out = OutputDir::begin(&d).unwrap();
            out.write("report.md", b"half").unwrap();
        }
        assert_eq!(std::fs::read_dir(&d).unwrap().count(), 2);
        assert_eq!(std::fs::read(d.join("report.md")).unwrap(), b"earlier");
    }
}
