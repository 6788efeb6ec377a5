//! The runner: every (scene, agent, episode) of a suite, in parallel across
//! scenes with rayon and in lock-step batches within a worker, so that
//! batched agents see many decisions at once. Work is cut into fixed-size
//! scene chunks that do not depend on the thread count, every RNG stream is
//! derived from (seed, scene id, episode), and the records are sorted
//! before anything is reported: output is byte-identical at any thread
//! count.

use crate::suite::Suite;
use harness_core::rng::derive_rng;
use harness_core::sim::run_lockstep;
use harness_core::{EpisodeRecord, SceneGeometry, Simulation};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;

/// Scenes per work chunk (and the largest agent batch).
pub const SCENES_PER_CHUNK: usize = 8;
/// The most worker threads a run starts (`--threads`): far beyond any
/// machine's cores, far below what exhausts a process's threads.
pub const MAX_THREADS: usize = 256;

/// How to run.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Worker threads; 0 = all cores.
    pub threads: usize,
    /// Show a progress bar on stderr.
    pub progress: bool,
    /// Run only this shard's (scene, agent, episode) units.
    pub shard: Option<crate::shard::Shard>,
    /// Set from another thread to stop the run early (Ctrl-C in a Python
    /// host): every chunk checks it between its (agent, episode) batches
    /// and the run ends with `RunError::Cancelled`.
    pub cancel: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
}

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("cannot start {threads} worker threads: {message}")]
    Threads { threads: usize, message: String },
    #[error("{0}")]
    Agent(#[from] harness_core::AgentError),
    #[error("scene {id} is malformed: {message}")]
    Scene { id: String, message: String },
    #[error("the run was cancelled")]
    Cancelled,
}

/// Runs the suite and returns its episode records in report order.
pub fn run_suite(suite: &Suite, opts: &RunOptions) -> Result<Vec<EpisodeRecord>, RunError> {
    if opts.threads > MAX_THREADS {
        return Err(RunError::Threads {
            threads: opts.threads,
            message: format!("at most {MAX_THREADS} (0 = all cores)"),
        });
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(opts.threads)
        .build()
        .map_err(|e| RunError::Threads {
            threads: opts.threads,
            message: e.to_string(),
        })?;
    // (source, index within source, suite-wide scenario index)
    let mut work = Vec::new();
    let mut scenario_index = 0u32;
    for (si, src) in suite.sources.iter().enumerate() {
        for i in 0..src.count() {
            work.push((si, i, scenario_index));
            scenario_index += 1;
        }
    }
    let owned = |si: usize, i: u64, agent: &str, episode: u32| {
        opts.shard
            .is_none_or(|sh| sh.owns(suite.sources[si].name(), i, agent, episode))
    };
    let mut total = 0u64;
    for &(si, i, _) in &work {
        for a in &suite.agents {
            total += (0..suite.episodes).filter(|&e| owned(si, i, &a.name, e)).count() as u64;
        }
    }
    let bar = if opts.progress {
        ProgressBar::new(total)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix} [{elapsed_precise}] {wide_bar} {pos}/{len} episodes ({per_sec}, eta {eta})",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_prefix(suite.name.clone());
    let chunks: Vec<&[(usize, u64, u32)]> = work.chunks(SCENES_PER_CHUNK).collect();
    let results: Result<Vec<Vec<EpisodeRecord>>, RunError> = pool.install(|| {
        chunks
            .par_iter()
            .map(|chunk| run_chunk(suite, chunk, &owned, &bar, opts.cancel.as_deref()))
            .collect()
    });
    bar.finish_and_clear();
    let mut records: Vec<EpisodeRecord> = results?.into_iter().flatten().collect();
    records.sort_by(|a, b| a.sort_key().cmp(&b.sort_key()));
    Ok(records)
}

fn run_chunk(
    suite: &Suite,
    chunk: &[(usize, u64, u32)],
    owned: &(dyn Fn(usize, u64, &str, u32) -> bool + Sync),
    bar: &ProgressBar,
    cancel: Option<&std::sync::atomic::AtomicBool>,
) -> Result<Vec<EpisodeRecord>, RunError> {
    let cancelled = || cancel.is_some_and(|c| c.load(std::sync::atomic::Ordering::Relaxed));
    if cancelled() {
        return Err(RunError::Cancelled);
    }
    // Only scenes with at least one unit of this shard are generated or read.
    let needed: Vec<(usize, u64, u32)> = chunk
        .iter()
        .copied()
        .filter(|&(si, i, _)| {
            suite
                .agents
                .iter()
                .any(|a| (0..suite.episodes).any(|e| owned(si, i, &a.name, e)))
        })
        .collect();
    let mut scenes = Vec::with_capacity(needed.len());
    for &(si, i, _) in &needed {
        let src = &suite.sources[si];
        let s = src.scene(i).map_err(|e| RunError::Scene {
            id: format!("{}[{i}]", src.name),
            message: e.to_string(),
        })?;
        s.validate().map_err(|e| RunError::Scene {
            id: s.id.clone(),
            message: e.to_string(),
        })?;
        scenes.push(s);
    }
    let geos: Vec<SceneGeometry> = scenes.iter().map(SceneGeometry::new).collect();
    let mut out = Vec::with_capacity(scenes.len() * suite.agents.len() * suite.episodes as usize);
    for sa in &suite.agents {
        for episode in 0..suite.episodes {
            if cancelled() {
                return Err(RunError::Cancelled);
            }
            let batch: Vec<usize> = (0..needed.len())
                .filter(|&k| owned(needed[k].0, needed[k].1, &sa.name, episode))
                .collect();
            let mut sims: Vec<Simulation> = batch
                .iter()
                .map(|&k| Simulation::new(&scenes[k], &geos[k], suite.sim))
                .collect();
            let mut rngs: Vec<_> = batch
                .iter()
                .map(|&k| derive_rng(suite.seed, &scenes[k].id, episode as u64, "agent"))
                .collect();
            run_lockstep(sa.agent.as_ref(), &mut sims, &mut rngs, |_, _| Ok(()))?;
            for (sim, &k) in sims.into_iter().zip(&batch) {
                let scene = &scenes[k];
                let (metrics, steps) = sim.finish();
                let mut tags = scene.tags.clone();
                tags.sort();
                out.push(EpisodeRecord {
                    scenario_index: needed[k].2,
                    scenario_id: scene.id.clone(),
                    source: scene.source.clone(),
                    agent: sa.name.clone(),
                    agent_index: sa.row,
                    replicate: sa.replicate,
                    episode,
                    seed: suite.seed,
                    tags,
                    metrics,
                    steps,
                });
            }
            bar.inc(batch.len() as u64);
        }
    }
    Ok(out)
}
