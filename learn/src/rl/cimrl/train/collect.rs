//! Closed-loop collection: episodes of the combined policy in lock-step
//! batches (`collect`), the fixed chunks of 8 episodes an iteration is cut
//! into and their training scenes, and `collect_chunks`, which any process
//! can run on any chunk and get the same bytes.

use super::{StoredEpisode, StoredStep};
use crate::LearnError;
use crate::rl::cimrl::{CimrlConfig, CimrlPolicy, Scored};
use crate::rl::env::Env;
use crate::rl::scenes::{PreparedScene, SceneSet};
use crate::rl::targets::EpisodeEnd;
use harness_core::SimConfig;
use harness_core::rng::{HarnessRng, derive_rng};
use rand::Rng;
use rayon::prelude::*;
use std::sync::Arc;

fn sample(p: &[f64], rng: &mut HarnessRng) -> usize {
    crate::bc::pick_by_probability(p, harness_core::rng::unit_f64(rng))
}

/// Episodes of the combined policy (sampling) on `scenes`, one per scene,
/// in lock-step batches. With probability `explore_rate` a decision takes
/// a uniform draw over the candidates instead (1 = every decision: the
/// warm-up; `CimrlConfig::explore_rate` after it).
pub fn collect(
    policy: &CimrlPolicy,
    scenes: &[Arc<PreparedScene>],
    rngs: &mut [HarnessRng],
    sim: SimConfig,
    explore_rate: f64,
) -> Result<Vec<StoredEpisode>, LearnError> {
    let cfg = &policy.cfg;
    let mut envs: Vec<Env> = scenes
        .iter()
        .map(|p| Env::new(&p.scene, &p.geometry, sim, cfg.reward.clone()))
        .collect();
    let mut eps: Vec<StoredEpisode> = (0..envs.len())
        .map(|_| StoredEpisode {
            steps: Vec::new(),
            end: EpisodeEnd::TimeLimit,
            collided: false,
            offroad: false,
            progress_m: 0.0,
            reward: 0.0,
        })
        .collect();
    let mut finished = vec![false; envs.len()];
    loop {
        let live: Vec<usize> = (0..envs.len()).filter(|&k| !finished[k]).collect();
        if live.is_empty() {
            break;
        }
        let scored: Vec<Scored> = {
            let obs: Vec<_> = live.iter().map(|&k| envs[k].observation()).collect();
            policy.score(&obs).map_err(|e| LearnError::Config(e.to_string()))?
        };
        for (s, &k) in scored.into_iter().zip(&live) {
            let n = s.candidates.len();
            let (acting, pi) = s.policy(cfg.eps_risk, cfg.recovery);
            let explore =
                explore_rate >= 1.0 || (explore_rate > 0.0 && harness_core::rng::unit_f64(&mut rngs[k]) < explore_rate);
            let a = if n == 0 {
                0
            } else if explore {
                (rngs[k].next_u64() % n as u64) as usize
            } else {
                sample(&pi, &mut rngs[k])
            };
            let label = crate::rl::candidates::nearest_to_log(&envs[k].observation(), &s.candidates);
            let bootstrap = envs[k].done();
            let (reward, cost) = if bootstrap || n == 0 {
                (0.0, 0.0)
            } else {
                let o = envs[k].step(&s.candidates[a].to_action());
                eps[k].collided |= o.collided;
                eps[k].offroad |= o.offroad;
                eps[k].progress_m += o.progress_m;
                eps[k].reward += o.progress;
                if o.violation_end {
                    eps[k].end = EpisodeEnd::Violation;
                }
                (o.progress, o.cost)
            };
            if n > 0 {
                eps[k].steps.push(StoredStep {
                    state: s.state,
                    features: s.features,
                    action: a,
                    reward: reward as f32,
                    cost: cost as f32,
                    acting,
                    label,
                });
            }
            if bootstrap || n == 0 || eps[k].end == EpisodeEnd::Violation {
                finished[k] = true;
            }
        }
    }
    // An episode that ended without a bootstrap row (no candidates at the
    // end) has nothing to bootstrap from: treat its end as terminal.
    for e in &mut eps {
        if e.end == EpisodeEnd::TimeLimit && e.steps.len() < 2 {
            e.end = EpisodeEnd::Violation;
        }
    }
    Ok(eps)
}

pub use crate::rl::env::evaluate;

/// Episodes per collection chunk: one lock-step batch of the policy's
/// forward passes. Chunks are independent (own scenes, own RNG streams),
/// which is what lets any chunk run on any machine.
pub const CHUNK: usize = 8;

/// Collection chunks of one iteration (the last may be short).
pub fn chunks_per_iteration(cfg: &CimrlConfig) -> usize {
    cfg.episodes_per_iteration.div_ceil(CHUNK)
}

/// The episode indices of chunk `c` of an iteration.
pub fn chunk_episodes(cfg: &CimrlConfig, c: usize) -> std::ops::Range<usize> {
    (c * CHUNK).min(cfg.episodes_per_iteration)..((c + 1) * CHUNK).min(cfg.episodes_per_iteration)
}

/// The training scene of an iteration's episode.
pub fn train_scene(cfg: &CimrlConfig, scenes: &SceneSet, iteration: usize, e: usize) -> Arc<PreparedScene> {
    scenes.train_scene((iteration * cfg.episodes_per_iteration + e) as u64)
}

/// The episodes of `chunks` (chunk indices, see `chunk_episodes`) of
/// iteration `iteration`, collected with `policy` (the online weights of
/// that iteration), in the order of `chunks`. Every chunk is one lock-step
/// batch with RNG streams `derive_rng(seed, scene id, iteration,
/// "cimrl-collect")`, so a chunk gives the same episodes, bit for bit,
/// whether it is collected alone, with others or in another process.
pub fn collect_chunks(
    policy: &CimrlPolicy,
    scenes: &SceneSet,
    iteration: usize,
    chunks: &[usize],
) -> Result<Vec<StoredEpisode>, LearnError> {
    let cfg = &policy.cfg;
    let explore_rate = if iteration < cfg.warmup_iterations {
        1.0
    } else {
        cfg.explore_rate
    };
    let seed = cfg.seed;
    let sim = SimConfig::default();
    let per_chunk: Result<Vec<Vec<StoredEpisode>>, LearnError> = chunks
        .par_iter()
        .map(|&c| {
            let scenes: Vec<Arc<PreparedScene>> = chunk_episodes(cfg, c)
                .map(|e| train_scene(cfg, scenes, iteration, e))
                .collect();
            let mut rngs: Vec<HarnessRng> = scenes
                .iter()
                .map(|p| derive_rng(seed, &p.scene.id, iteration as u64, "cimrl-collect"))
                .collect();
            // Each decision encodes every live scene's map twice (the BC
            // prior's encoding and CIMRL's); pinned while the chunk runs,
            // a map is compared with the index cache's copy once.
            let maps: Vec<&[harness_core::MapPolyline]> = scenes.iter().map(|p| p.scene.map.as_slice()).collect();
            crate::encoding::with_pinned_maps(&maps, || collect(policy, &scenes, &mut rngs, sim, explore_rate))
        })
        .collect();
    Ok(per_chunk?.into_iter().flatten().collect())
}
