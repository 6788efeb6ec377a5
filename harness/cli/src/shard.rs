//! Sharded runs for batch engines people already operate (Kubernetes
//! Indexed Jobs, Slurm job arrays): a deterministic partition of a suite's
//! (scene, agent, episode) work into N shards, the manifest each shard
//! writes beside its episode Parquet, and the merge that checks the shards
//! belong together and writes the same reports as an unsharded run, byte
//! for byte. A work unit's shard is a hash of (source name, scene index in
//! its source, agent name, episode): stable under reordering the YAML's
//! sources or agents, and a unit's result never depends on its shard
//! because every RNG stream derives from the scene id and episode.

use crate::outdir::{FileDigest, OutputDir, SHARD_MANIFEST, same_dir, verify_files};
use crate::suite::{Overrides, Suite, parse_suite};
use anyhow::{Context, Result, anyhow, bail};
use harness_core::EpisodeRecord;
use harness_core::rng::{mix, stable_hash};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

/// One shard of N: index in 0..count.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: u32,
    pub count: u32,
}

impl std::str::FromStr for Shard {
    type Err = String;

    /// "K/N" with 0 <= K < N.
    fn from_str(s: &str) -> Result<Self, String> {
        let (k, n) = s.split_once('/').ok_or_else(|| format!("shard `{s}` is not K/N"))?;
        let index: u32 = k
            .trim()
            .parse()
            .map_err(|_| format!("shard index `{k}` is not a number"))?;
        let count: u32 = n
            .trim()
            .parse()
            .map_err(|_| format!("shard count `{n}` is not a number"))?;
        Shard::new(index, count)
    }
}

impl Shard {
    pub fn new(index: u32, count: u32) -> Result<Self, String> {
        if count == 0 || index >= count {
            return Err(format!("shard {index}/{count}: need 0 <= K < N"));
        }
        Ok(Self { index, count })
    }

    /// Whether this shard runs the unit (source, scene index, agent, episode).
    pub fn owns(&self, source: &str, index: u64, agent: &str, episode: u32) -> bool {
        owner(source, index, agent, episode, self.count) == self.index
    }
}

/// The shard (of `count`) that runs a work unit.
pub fn owner(source: &str, index: u64, agent: &str, episode: u32, count: u32) -> u32 {
    (mix(&[stable_hash(source), index, stable_hash(agent), episode as u64]) % count as u64) as u32
}

/// The shard from the environment of a batch engine, when the command line
/// gave none: Kubernetes Indexed Jobs set `JOB_COMPLETION_INDEX` (the count
/// is the Job's `completions`, passed as `HARNESS_SHARD_COUNT`); Slurm job
/// arrays set `SLURM_ARRAY_TASK_ID`, `SLURM_ARRAY_TASK_COUNT` and
/// `SLURM_ARRAY_TASK_MIN` (ids may start at 1).
pub fn shard_from_env(get: impl Fn(&str) -> Option<String>) -> Result<Option<Shard>> {
    let num = |name: &str| -> Result<Option<u32>> {
        match get(name) {
            None => Ok(None),
            Some(v) => v
                .trim()
                .parse()
                .map(Some)
                .map_err(|_| anyhow!("{name}={v} is not a whole number")),
        }
    };
    if let Some(index) = num("JOB_COMPLETION_INDEX")? {
        let count = num("HARNESS_SHARD_COUNT")?.ok_or_else(|| {
            anyhow!("JOB_COMPLETION_INDEX is set but HARNESS_SHARD_COUNT (the Job's completions) is not")
        })?;
        return Shard::new(index, count)
            .map(Some)
            .map_err(|e| anyhow!("Kubernetes shard: {e}"));
    }
    if let Some(id) = num("SLURM_ARRAY_TASK_ID")? {
        let count = num("SLURM_ARRAY_TASK_COUNT")?
            .ok_or_else(|| anyhow!("SLURM_ARRAY_TASK_ID is set but SLURM_ARRAY_TASK_COUNT is not"))?;
        let min = num("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
        let index = id
            .checked_sub(min)
            .ok_or_else(|| anyhow!("SLURM_ARRAY_TASK_ID {id} < SLURM_ARRAY_TASK_MIN {min}"))?;
        return Shard::new(index, count)
            .map(Some)
            .map_err(|e| anyhow!("Slurm shard: {e} (use a contiguous --array)"));
    }
    Ok(None)
}

/// The format tag of shard manifests (2: with the digest of every file).
pub const MANIFEST_FORMAT: &str = "harness-shard/2";

/// The code version recorded in manifests: merge refuses to mix versions.
pub fn code_version() -> String {
    format!(
        "{}{}",
        env!("CARGO_PKG_VERSION"),
        option_env!("HARNESS_GIT_SHA")
            .map(|s| format!("+{s}"))
            .unwrap_or_default()
    )
}

/// What a shard writes beside its episodes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShardManifest {
    pub format: String,
    pub suite_name: String,
    /// SHA-256 of the suite text and the run settings that change results.
    pub suite_hash: String,
    pub code_version: String,
    pub shard_index: u32,
    pub shard_count: u32,
    /// Episodes this shard ran.
    pub episodes: u64,
    /// Episodes of the whole suite.
    pub total_episodes: u64,
    pub seed: u64,
    /// Per-step states were exported (steps.parquet).
    pub steps: bool,
    /// The suite file as given on the command line, and its text, so the
    /// merge can rebuild the reports without the original checkout.
    pub suite_file: String,
    pub suite_text: String,
    /// Every file of the shard folder this manifest vouches for
    /// (episodes.parquet, steps.parquet, recordings) with its SHA-256:
    /// merge reads only files that match, so a parquet from another run
    /// (or a re-run killed mid-write) beside this manifest is refused.
    pub files: Vec<FileDigest>,
}

/// Hash of what makes two runs of a suite the same run.
pub fn suite_hash(suite: &Suite) -> String {
    let mut h = Sha256::new();
    h.update(suite.text.as_bytes());
    for t in &suite.included_texts {
        h.update(b"\n--- included suite ---\n");
        h.update(t.as_bytes());
    }
    h.update(
        format!(
            "\nseed={} episodes={} steps={}",
            suite.seed, suite.episodes, suite.export_steps
        )
        .as_bytes(),
    );
    harness_core::fsio::hex(&h.finalize())
}

/// Total (scene, agent, episode) units of a suite.
pub fn total_episodes(suite: &Suite) -> u64 {
    suite.num_scenes() * suite.agents.len() as u64 * suite.episodes as u64
}

/// Writes a shard's episodes (and steps) and its manifest into `out_dir`.
pub fn write_shard(suite: &Suite, shard: Shard, records: &[EpisodeRecord], out_dir: &Path) -> Result<ShardManifest> {
    write_shard_with(suite, shard, records, out_dir, None).map(|(m, _)| m)
}

/// [`write_shard`], with the shard's own recordings when asked. The
/// folder is replaced as a unit (`crate::outdir`): every file is staged;
/// then what an earlier run left is cleared (its manifest first), the
/// files are moved into place, and the manifest with every file's digest
/// comes last: a manifest means the shard is complete, which is what
/// `merge --wait` polls for.
pub fn write_shard_with(
    suite: &Suite,
    shard: Shard,
    records: &[EpisodeRecord],
    out_dir: &Path,
    record: Option<crate::trace::RecordMode>,
) -> Result<(ShardManifest, Option<crate::trace::RecordSummary>)> {
    let mut out = OutputDir::begin(out_dir)?;
    harness_reports::write_parquet(&harness_reports::episodes_frame(records)?, out.add("episodes.parquet")?)?;
    if suite.export_steps {
        harness_reports::write_parquet(&harness_reports::steps_frame(records)?, out.add("steps.parquet")?)?;
    }
    // A shard records its own episodes; thumbnails need the whole run.
    let recordings = match record {
        Some(mode) => {
            let r = crate::trace::record_episodes(suite, records, mode, out.staging())?;
            for rel in &r.paths {
                out.add(rel)?;
            }
            Some(r)
        }
        None => None,
    };
    let mut manifest = ShardManifest {
        format: MANIFEST_FORMAT.into(),
        suite_name: suite.name.clone(),
        suite_hash: suite_hash(suite),
        code_version: code_version(),
        shard_index: shard.index,
        shard_count: shard.count,
        episodes: records.len() as u64,
        total_episodes: total_episodes(suite),
        seed: suite.seed,
        steps: suite.export_steps,
        suite_file: suite.path.display().to_string(),
        suite_text: suite.text.clone(),
        files: Vec::new(),
    };
    let files = out.commit(SHARD_MANIFEST, |files| {
        let m = ShardManifest {
            files: files.to_vec(),
            ..manifest.clone()
        };
        Ok((serde_json::to_string_pretty(&m)? + "\n").into_bytes())
    })?;
    manifest.files = files;
    Ok((manifest, recordings))
}

/// Reads a shard folder's manifest.
pub fn read_manifest(dir: &Path) -> Result<ShardManifest> {
    let path = dir.join(SHARD_MANIFEST);
    let text = harness_core::fsio::read_to_string_bounded(&path, harness_core::fsio::MAX_TEXT_FILE_BYTES)
        .with_context(|| format!("{}: no shard manifest", path.display()))?;
    // The format first, so an older manifest is named as such rather than
    // as a missing field.
    let format = serde_json::from_str::<serde_json::Value>(&text)
        .ok()
        .and_then(|v| v.get("format").and_then(|f| f.as_str()).map(str::to_string));
    if let Some(f) = format.filter(|f| f != MANIFEST_FORMAT) {
        bail!(
            "{}: manifest format `{f}`, expected `{MANIFEST_FORMAT}` (written by another harness version: rerun the shard)",
            path.display()
        );
    }
    let m: ShardManifest =
        serde_json::from_str(&text).with_context(|| format!("{}: not a shard manifest", path.display()))?;
    Ok(m)
}

/// Waits until every folder holds a shard manifest, polling once a second,
/// for at most `timeout`; then names the folders still missing one.
pub fn wait_for_manifests(dirs: &[PathBuf], timeout: std::time::Duration) -> Result<()> {
    let start = std::time::Instant::now();
    loop {
        let missing: Vec<&PathBuf> = dirs.iter().filter(|d| !d.join(SHARD_MANIFEST).exists()).collect();
        if missing.is_empty() {
            return Ok(());
        }
        if start.elapsed() >= timeout {
            let names: Vec<String> = missing.iter().map(|d| d.display().to_string()).collect();
            bail!(
                "after {} s still no manifest in: {}",
                timeout.as_secs(),
                names.join(", ")
            );
        }
        std::thread::sleep(std::time::Duration::from_secs(1).min(timeout));
    }
}

/// A merged run: the resolved suite and every record, in report order.
pub struct Merged {
    pub suite: Suite,
    pub records: Vec<EpisodeRecord>,
}

/// Refuses a merge whose output folder is one of its shard folders (the
/// merge would replace that shard's files) or holds a shard manifest.
pub fn check_merge_target(out: &Path, dirs: &[PathBuf]) -> Result<()> {
    if let Some(d) = dirs.iter().find(|d| same_dir(out, d)) {
        bail!(
            "the merge output {} is the shard folder {}: merging into it would overwrite that shard; choose another OUT",
            out.display(),
            d.display()
        );
    }
    if out.join(SHARD_MANIFEST).exists() {
        bail!(
            "the merge output {} holds a shard manifest (it is a shard folder): choose another OUT",
            out.display()
        );
    }
    Ok(())
}

/// Checks that `dirs` hold every shard of one run exactly once (same suite
/// hash, code version and shard count), that every file a shard's manifest
/// vouches for is the one it was written with, and reads their records back.
pub fn merge_shards(dirs: &[PathBuf], overrides: &Overrides) -> Result<Merged> {
    if dirs.is_empty() {
        bail!("merge needs at least one shard folder");
    }
    let manifests: Vec<ShardManifest> = dirs.iter().map(|d| read_manifest(d)).collect::<Result<_>>()?;
    let first = &manifests[0];
    for (d, m) in dirs.iter().zip(&manifests) {
        for (what, a, b) in [
            ("suite hash", &m.suite_hash, &first.suite_hash),
            ("code version", &m.code_version, &first.code_version),
        ] {
            if a != b {
                bail!(
                    "{}: {what} {a} differs from {} ({b}): shards of different runs",
                    d.display(),
                    dirs[0].display()
                );
            }
        }
        if m.shard_count != first.shard_count {
            bail!(
                "{}: shard count {} differs from {}",
                d.display(),
                m.shard_count,
                first.shard_count
            );
        }
    }
    let n = first.shard_count;
    // A manifest's index and count are checked before either indexes or
    // sizes anything (a hand-edited or damaged manifest is bad input).
    // By index, not a slot per shard: the count sizes nothing.
    let mut seen: std::collections::BTreeMap<u32, &Path> = std::collections::BTreeMap::new();
    for (d, m) in dirs.iter().zip(&manifests) {
        if let Err(e) = Shard::new(m.shard_index, m.shard_count) {
            bail!(
                "{}: the manifest names an impossible shard: {e}",
                d.join(SHARD_MANIFEST).display()
            );
        }
        if let Some(prev) = seen.insert(m.shard_index, d) {
            bail!(
                "shard {}/{n} appears twice: {} and {}",
                m.shard_index,
                prev.display(),
                d.display()
            );
        }
    }
    // The first few missing ones (a count of 4 billion lists ten).
    const LISTED: usize = 10;
    let missing: Vec<String> = (0..n)
        .filter(|k| !seen.contains_key(k))
        .take(LISTED)
        .map(|k| format!("{k}/{n}"))
        .collect();
    if !missing.is_empty() {
        let more = (n as usize - seen.len()).saturating_sub(missing.len());
        let more = if more > 0 {
            format!(" and {more} more")
        } else {
            String::new()
        };
        bail!(
            "missing shard(s) {}{more}: rerun them with --shard K/{n}",
            missing.join(", ")
        );
    }
    let mut records = Vec::new();
    for (d, m) in dirs.iter().zip(&manifests) {
        // Only files the manifest vouches for, with matching digests.
        let manifest_path = d.join(SHARD_MANIFEST);
        for needed in ["episodes.parquet"]
            .into_iter()
            .chain(m.steps.then_some("steps.parquet"))
        {
            if !m.files.iter().any(|f| f.path == needed) {
                bail!("{}: does not vouch for {needed}", manifest_path.display());
            }
        }
        verify_files(d, &m.files, &manifest_path)?;
        let steps = m.steps.then(|| d.join("steps.parquet"));
        let mut r = harness_reports::records_from_parquet(&d.join("episodes.parquet"), steps.as_deref())
            .with_context(|| format!("reading shard {}", d.display()))?;
        if r.len() as u64 != m.episodes {
            bail!(
                "{}: manifest says {} episodes, episodes.parquet holds {}",
                d.display(),
                m.episodes,
                r.len()
            );
        }
        records.append(&mut r);
    }
    if records.len() as u64 != first.total_episodes {
        bail!(
            "shards hold {} episodes, the suite has {}",
            records.len(),
            first.total_episodes
        );
    }
    records.sort_by(|a, b| a.sort_key().cmp(&b.sort_key()));
    if let Some(w) = records.windows(2).find(|w| w[0].sort_key() == w[1].sort_key()) {
        bail!(
            "episode {}/{} episode {} appears twice",
            w[0].agent,
            w[0].scenario_id,
            w[0].episode
        );
    }
    let overrides = Overrides {
        seed: Some(first.seed),
        ..overrides.clone()
    };
    let mut suite = parse_suite(&first.suite_text, Path::new(&first.suite_file), &overrides)
        .map_err(|e| anyhow!("rebuilding the suite from the manifest: {e}"))?;
    suite.export_steps = first.steps;
    suite.sim.record_steps = first.steps;
    if suite_hash(&suite) != first.suite_hash {
        bail!("the suite rebuilt from the manifests does not hash as recorded");
    }
    Ok(Merged { suite, records })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_and_env() {
        assert_eq!("2/7".parse::<Shard>().unwrap(), Shard { index: 2, count: 7 });
        assert!("7/7".parse::<Shard>().is_err());
        assert!("a/3".parse::<Shard>().is_err());
        let env = |pairs: &'static [(&'static str, &'static str)]| {
            move |k: &str| pairs.iter().find(|(n, _)| *n == k).map(|(_, v)| v.to_string())
        };
        assert_eq!(shard_from_env(env(&[])).unwrap(), None);
        let k8s = env(&[("JOB_COMPLETION_INDEX", "3"), ("HARNESS_SHARD_COUNT", "5")]);
        assert_eq!(shard_from_env(k8s).unwrap(), Some(Shard { index: 3, count: 5 }));
        assert!(shard_from_env(env(&[("JOB_COMPLETION_INDEX", "3")])).is_err());
        let slurm = env(&[
            ("SLURM_ARRAY_TASK_ID", "4"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
        ]);
        assert_eq!(shard_from_env(slurm).unwrap(), Some(Shard { index: 3, count: 4 }));
        assert!(shard_from_env(env(&[("SLURM_ARRAY_TASK_ID", "x"), ("SLURM_ARRAY_TASK_COUNT", "4")])).is_err());
    }

    #[test]
    fn every_unit_has_exactly_one_owner() {
        for n in [1u32, 3, 7] {
            for i in 0..50u64 {
                let owners: Vec<u32> = (0..n)
                    .filter(|&k| Shard { index: k, count: n }.owns("procedural", i, "idm", 0))
                    .collect();
                assert_eq!(owners.len(), 1);
            }
        }
    }
}
