//! Distributed CIMRL training: actor processes (`harness collect`) collect
//! the episodes of an iteration on many machines while one learner process
//! (`harness learn`) trains, exchanging files in one shared folder:
//!
//! - the learner publishes `weights-it<I>.bpk` (the online weights that
//!   collect iteration I; only the current one is kept),
//! - actor K of N writes `episodes-it<I>-shard<K>-of-<N>.bin` (the
//!   collection chunks `harness_learn::rl::episodes_io::shard_chunks` gives
//!   it, see that module for the format),
//! - the learner ingests all N shards in episode order, updates, publishes
//!   the next weights, and at the end writes the checkpoint where the
//!   suite's `cimrl` agent looks for it, then `done`.
//!
//! Every file appears atomically (temporary name + rename). Because an
//! episode depends only on (weights, scene, RNG stream) and chunks keep the
//! batches of a one-process run, the result is byte-identical to `harness
//! train` on the same suite. This module owns the two loops and reading an
//! agent's CIMRL params out of a suite without resolving it (resolving
//! would train the agent). Both build in the suite's `BuildContext`, so a
//! relative training-data path resolves against the suite file's folder,
//! as in `harness run`.

use crate::shard::Shard;
use crate::suite::RawSuite;
use anyhow::{Context, Result, anyhow, bail};
use harness_learn::CimrlAgentParams;
use harness_learn::registry::{self, BuildContext, BuildMode, Cimrl};
use harness_learn::rl::cimrl::CimrlConfig;
use harness_learn::rl::cimrl::train::{self, Learner, StoredEpisode, collect_chunks};
use harness_learn::rl::episodes_io::{
    EpisodesIoError, Expected, ShardHeader, assemble, read_shard_file, sha256, shard_chunks, shard_episodes,
    shard_file_name, write_shard_file,
};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Written by the learner when training is over: following actors exit.
pub const DONE_FILE: &str = "done";

/// How often the loops look for new files (a stat per file; cheap, and
/// short enough not to add to the iteration time).
const POLL: Duration = Duration::from_millis(100);

/// `weights-it<I>.bpk`
pub fn weights_file_name(iteration: usize) -> String {
    format!("weights-it{iteration}.bpk")
}

fn parse_weights_name(name: &str) -> Option<usize> {
    name.strip_prefix("weights-it")?.strip_suffix(".bpk")?.parse().ok()
}

/// The context the distributed commands build in: the suite file's folder,
/// the `--data-root` override, training what is missing (the BC prior).
pub fn build_context(suite: &Path, data_root: Option<PathBuf>) -> BuildContext {
    let suite_dir = suite.parent().map(Path::to_path_buf).unwrap_or_default();
    BuildContext::new(
        suite_dir,
        data_root,
        BuildMode::Train,
        Arc::new(crate::progress::Stderr::new()),
    )
}

/// The CIMRL params of agent `agent` (its `name:`, or its kind when it has
/// none) in the suite file, read from the YAML alone, validated in `ctx`.
pub fn cimrl_params(suite: &Path, agent: &str, ctx: &BuildContext) -> Result<CimrlAgentParams> {
    let text = harness_core::fsio::read_to_string_bounded(suite, harness_core::fsio::MAX_TEXT_FILE_BYTES)
        .with_context(|| format!("cannot read {}", suite.display()))?;
    let raw: RawSuite = serde_saphyr::from_str(&text).map_err(|e| anyhow!("{}: {e}", suite.display()))?;
    let names: Vec<String> = raw
        .agents
        .value
        .iter()
        .map(|a| {
            a.name
                .as_ref()
                .map_or_else(|| a.kind.value.clone(), |n| n.value.clone())
        })
        .collect();
    let Some(pos) = names.iter().position(|n| n == agent) else {
        bail!("{}: no agent `{agent}` (agents: {})", suite.display(), names.join(", "));
    };
    let a = &raw.agents.value[pos];
    if a.kind.value != "cimrl" {
        bail!(
            "{}: agent `{agent}` is of kind `{}`; distributed collection trains `cimrl` agents",
            suite.display(),
            a.kind.value
        );
    }
    let params: CimrlAgentParams = match &a.params {
        None => CimrlAgentParams::default(),
        Some(p) => serde_json::from_value(p.value.clone())
            .map_err(|e| anyhow!("{}: bad params for agent `{agent}`: {e}", suite.display()))?,
    };
    let params = ctx.bind::<Cimrl>(&params);
    params
        .train
        .check()
        .map_err(|e| anyhow!("{}: agent `{agent}`: {e}", suite.display()))?;
    Ok(params)
}

/// What one actor wrote for one iteration.
#[derive(Clone, Debug)]
pub struct Collected {
    pub iteration: usize,
    pub episodes: usize,
    pub path: PathBuf,
    pub bytes: u64,
    pub secs: f64,
    /// The shard file was already there and valid (a restarted actor).
    pub reused: bool,
}

fn io_err(e: EpisodesIoError, path: &Path) -> anyhow::Error {
    anyhow!("{}: {e}", path.display())
}

/// Collects shard `shard` of iteration `iteration` with the weights in
/// `weights` and writes it into `out_dir`.
pub fn collect_shard(
    cfg: &CimrlConfig,
    ctx: &BuildContext,
    iteration: usize,
    weights: &Path,
    shard: Shard,
    out_dir: &Path,
) -> Result<Collected> {
    let bytes = std::fs::read(weights).with_context(|| format!("cannot read weights {}", weights.display()))?;
    collect_with_bytes(&bound(cfg, ctx), ctx, iteration, bytes, shard, out_dir)
}

/// `cfg` with its training data resolving in `ctx`.
fn bound(cfg: &CimrlConfig, ctx: &BuildContext) -> CimrlConfig {
    let mut cfg = cfg.clone();
    cfg.set_data_context(&ctx.data_context());
    cfg
}

fn collect_with_bytes(
    cfg: &CimrlConfig,
    ctx: &BuildContext,
    iteration: usize,
    bytes: Vec<u8>,
    shard: Shard,
    out_dir: &Path,
) -> Result<Collected> {
    if iteration >= cfg.iterations {
        bail!("iteration {iteration}: the config trains {} iterations", cfg.iterations);
    }
    let started = Instant::now();
    let key = train::key(cfg);
    let weights_sha256 = sha256(&bytes);
    let path = out_dir.join(shard_file_name(iteration, shard.index, shard.count));
    let expected = Expected {
        cfg,
        key: &key,
        iteration: iteration as u64,
        shard_index: shard.index,
        shard_count: shard.count,
        weights_sha256,
    };
    if let Ok(eps) = read_shard_file(&path, &expected) {
        return Ok(Collected {
            iteration,
            episodes: eps.len(),
            bytes: std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0),
            path,
            secs: started.elapsed().as_secs_f64(),
            reused: true,
        });
    }
    let priors = registry::cimrl_priors(cfg, ctx)?;
    let policy = train::policy_from_weights(cfg, bytes, priors)
        .map_err(|e| anyhow!("weights of iteration {iteration} do not fit the config: {e}"))?;
    let chunks = shard_chunks(cfg, shard.index, shard.count);
    let scenes = cfg.scene_set()?;
    let episodes = collect_chunks(&policy, &scenes, iteration, &chunks)?;
    let header = ShardHeader {
        key: key.clone(),
        iteration: iteration as u64,
        shard_index: shard.index,
        shard_count: shard.count,
        episodes_per_iteration: cfg.episodes_per_iteration as u64,
        weights_sha256,
        indices: shard_episodes(cfg, shard.index, shard.count),
    };
    let written = write_shard_file(&path, &header, &episodes).map_err(|e| io_err(e, &path))?;
    Ok(Collected {
        iteration,
        episodes: episodes.len(),
        path,
        bytes: written,
        secs: started.elapsed().as_secs_f64(),
        reused: false,
    })
}

/// The newest weights file in `dir`, if any.
fn current_weights(dir: &Path) -> Option<usize> {
    std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok())
        .filter_map(|e| parse_weights_name(&e.file_name().to_string_lossy()))
        .max()
}

/// An actor that follows the learner: whenever `dir` holds weights it has
/// not collected with, it collects its shard of that iteration, until the
/// learner writes `done`. It keys its work by the weights' digest, so a
/// restarted learner or actor just picks up the current iteration. Fails
/// after `idle` without new weights.
pub fn follow(
    cfg: &CimrlConfig,
    ctx: &BuildContext,
    dir: &Path,
    shard: Shard,
    idle: Duration,
    mut log: impl FnMut(&Collected),
) -> Result<Vec<Collected>> {
    let cfg = bound(cfg, ctx);
    let mut done: Vec<(usize, [u8; 32])> = Vec::new();
    let mut out = Vec::new();
    let mut waiting_since = Instant::now();
    loop {
        if dir.join(DONE_FILE).exists() {
            return Ok(out);
        }
        if let Some(it) = current_weights(dir)
            && let Ok(bytes) = std::fs::read(dir.join(weights_file_name(it)))
        {
            let digest = sha256(&bytes);
            if !done.contains(&(it, digest)) {
                let c = collect_with_bytes(&cfg, ctx, it, bytes, shard, dir)?;
                log(&c);
                done.push((it, digest));
                out.push(c);
                waiting_since = Instant::now();
                continue;
            }
        }
        if waiting_since.elapsed() >= idle {
            bail!(
                "no new weights in {} for {} s (is `harness learn` running on this folder?)",
                dir.display(),
                idle.as_secs()
            );
        }
        std::thread::sleep(POLL);
    }
}

/// What the learner did.
pub struct Learned {
    pub checkpoint: PathBuf,
    pub trained: train::Trained,
    /// Seconds spent waiting for shards, summed over iterations.
    pub wait_secs: f64,
    pub shard_bytes: u64,
}

/// Waits for the N shard files of an iteration and reads them (shard
/// order). A file from another run (key, iteration or weights differ) is
/// taken for stale and waited on, since its actor will overwrite it;
/// anything else wrong with a file fails at once.
fn gather(dir: &Path, expected: &[Expected], timeout: Duration) -> Result<(Vec<Vec<StoredEpisode>>, u64)> {
    let started = Instant::now();
    let mut got: Vec<Option<Vec<StoredEpisode>>> = expected.iter().map(|_| None).collect();
    let mut why: Vec<Option<String>> = expected.iter().map(|_| None).collect();
    let mut bytes = 0u64;
    loop {
        for (k, x) in expected.iter().enumerate() {
            if got[k].is_some() {
                continue;
            }
            let path = dir.join(shard_file_name(x.iteration as usize, x.shard_index, x.shard_count));
            if !path.exists() {
                continue;
            }
            match read_shard_file(&path, x) {
                Ok(eps) => {
                    bytes += std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
                    got[k] = Some(eps);
                }
                Err(
                    e @ (EpisodesIoError::ForeignKey { .. }
                    | EpisodesIoError::ForeignIteration { .. }
                    | EpisodesIoError::ForeignWeights { .. }),
                ) => why[k] = Some(e.to_string()),
                Err(e) => return Err(io_err(e, &path)),
            }
        }
        if got.iter().all(Option::is_some) {
            return Ok((got.into_iter().flatten().collect(), bytes));
        }
        if started.elapsed() >= timeout {
            let missing: Vec<String> = expected
                .iter()
                .enumerate()
                .filter(|(k, _)| got[*k].is_none())
                .map(|(k, x)| {
                    format!(
                        "{}/{}{}",
                        x.shard_index,
                        x.shard_count,
                        why[k].as_ref().map_or(String::new(), |w| format!(" ({w})"))
                    )
                })
                .collect();
            bail!(
                "iteration {}: after {} s still missing shard(s) {} in {}: run `harness collect --shard K/{}` for them",
                expected[0].iteration,
                timeout.as_secs(),
                missing.join(", "),
                dir.display(),
                expected[0].shard_count
            );
        }
        std::thread::sleep(POLL);
    }
}

/// The learner loop over `dir` with `shards` actors; `timeout` bounds the
/// wait for one iteration's shards. Resumes from a partial checkpoint of
/// the same key like `harness train` does. Shard files are removed once
/// ingested unless `keep_episodes` (they hold every encoded state: about
/// 150 KB per episode at the default encoder).
pub fn learn(
    params: &CimrlAgentParams,
    ctx: &BuildContext,
    dir: &Path,
    shards: u32,
    timeout: Duration,
    keep_episodes: bool,
    log: impl FnMut(&train::IterationReport, f64, u64),
) -> Result<Learned> {
    learn_in_context(
        &ctx.bind::<Cimrl>(params),
        ctx,
        dir,
        shards,
        timeout,
        keep_episodes,
        log,
    )
}

fn learn_in_context(
    params: &CimrlAgentParams,
    ctx: &BuildContext,
    dir: &Path,
    shards: u32,
    timeout: Duration,
    keep_episodes: bool,
    mut log: impl FnMut(&train::IterationReport, f64, u64),
) -> Result<Learned> {
    let cfg = &params.train;
    if shards == 0 {
        bail!("--shards must be at least 1");
    }
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    // Files of an earlier run in this folder would send actors ahead or stop them.
    let _ = std::fs::remove_file(dir.join(DONE_FILE));
    for e in std::fs::read_dir(dir)?.filter_map(|e| e.ok()) {
        if parse_weights_name(&e.file_name().to_string_lossy()).is_some() {
            let _ = std::fs::remove_file(e.path());
        }
    }
    // The BC prior trains (or loads) before any weights appear, so actors
    // sharing the cache load it instead of training it again.
    drop(registry::cimrl_priors(cfg, ctx)?);
    let priors_for = || registry::cimrl_priors(cfg, ctx).expect("BC prior loaded above");
    let checkpoint = registry::checkpoint_path::<Cimrl>(params, ctx);
    let key = train::key(cfg);
    let mut learner = Learner::new(cfg, Some(&checkpoint))?;
    let (mut wait_secs, mut shard_bytes) = (0.0, 0u64);
    while !learner.done() {
        let it = learner.iteration();
        let weights = learner.weights_for_iteration(it)?;
        let wpath = dir.join(weights_file_name(it));
        harness_learn::bc::train::write_atomic(&wpath, &weights)?;
        if it > 0 {
            let _ = std::fs::remove_file(dir.join(weights_file_name(it - 1)));
        }
        let weights_sha256 = sha256(&weights);
        let expected: Vec<Expected> = (0..shards)
            .map(|k| Expected {
                cfg,
                key: &key,
                iteration: it as u64,
                shard_index: k,
                shard_count: shards,
                weights_sha256,
            })
            .collect();
        let started = Instant::now();
        let (per_shard, bytes) = gather(dir, &expected, timeout)?;
        let waited = started.elapsed().as_secs_f64();
        learner.add_collect_secs(waited);
        let eps = assemble(cfg, per_shard).map_err(|e| anyhow!("iteration {it}: {e}"))?;
        let r = learner.ingest_and_update(it, eps, &priors_for)?;
        if !keep_episodes {
            for k in 0..shards {
                let _ = std::fs::remove_file(dir.join(shard_file_name(it, k, shards)));
            }
        }
        wait_secs += waited;
        shard_bytes += bytes;
        log(&r, waited, bytes);
    }
    let trained = learner.finish();
    let sidecars =
        registry::cimrl_calibration_sidecar(cfg, &trained.net, &checkpoint, priors_for(), ctx.progress.as_ref())?;
    registry::write_rl_artifacts(&checkpoint, &trained, &train::CURVE_PLOT, cfg, &key, sidecars)?;
    let last = cfg.iterations.saturating_sub(1);
    let _ = std::fs::remove_file(dir.join(weights_file_name(last)));
    harness_learn::bc::train::write_atomic(&dir.join(DONE_FILE), format!("{}\n", checkpoint.display()).as_bytes())?;
    Ok(Learned {
        checkpoint,
        trained,
        wait_secs,
        shard_bytes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A relative `train.data` root resolves against the suite file's
    /// folder in the distributed commands too, not against the working
    /// directory (the suite here sits in a temporary folder whose `logs`
    /// links to the shared NGSIM data).
    #[test]
    fn relative_training_data_resolves_against_the_suite_folder() {
        let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/commonroad");
        if !data.join("ngsim").is_dir() {
            eprintln!("notice: {} is absent: collect data-path test skipped", data.display());
            return;
        }
        let dir = std::env::temp_dir().join(format!("harness-collect-ctx-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        std::os::unix::fs::symlink(std::fs::canonicalize(&data).unwrap(), dir.join("logs")).unwrap();
        let suite = dir.join("suite.yaml");
        std::fs::write(
            &suite,
            "name: t\nscenarios: [{kind: procedural, count: 1}]\nagents:\n  - kind: cimrl\n    params:\n      train:\n        \
             scenes: 4\n        eval_scenes: 2\n        data:\n          kind: log_replay\n          params: {format: commonroad, \
             data_root: logs, files: [ngsim/USA_US101-1_1_T-1.xml], ego: every_vehicle, min_length: 50, limit: 8}\n",
        )
        .unwrap();
        let ctx = build_context(&suite, None);
        let params = cimrl_params(&suite, "cimrl", &ctx).unwrap();
        let scenes = params.train.scene_set().unwrap();
        assert!(!scenes.is_empty());
        // Outside the suite's context the same config looks for ./logs.
        let mut unbound = params.train.clone();
        unbound.set_data_context(&harness_learn::bc::train::DataContext::default());
        if std::env::var_os("HARNESS_DATA_ROOT").is_none() {
            assert!(unbound.scene_set().is_err());
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
