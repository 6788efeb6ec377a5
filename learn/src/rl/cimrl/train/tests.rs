//! Training tests: byte-identical reruns, well-formed episodes, chunked
//! and distributed collection giving the same bytes, resumption.

use super::*;
use crate::bc::BcGenerator;
use crate::bc::model::BcModelConfig;
use crate::encoding::EncoderConfig;
use crate::rl::candidates::PriorKind;
use crate::rl::nn::module_bytes;
use crate::rl::scenes::PreparedScene;
use harness_core::rng::{HarnessRng, derive_rng};
use harness_scenarios::generate_scene;
use sha2::{Digest, Sha256};
use std::sync::Arc;

fn tiny() -> CimrlConfig {
    CimrlConfig {
        scenes: 6,
        eval_scenes: 4,
        priors: PriorKind::BcHeuristic,
        max_candidates: 12,
        encoder: EncoderConfig {
            max_agents: 4,
            max_polylines: 8,
            ..EncoderConfig::default()
        },
        hidden: 16,
        iterations: 3,
        episodes_per_iteration: 6,
        updates_per_iteration: 3,
        batch_episodes: 4,
        buffer_episodes: 40,
        warmup_iterations: 1,
        eval_every: 3,
        checkpoint_every: 100,
        ..CimrlConfig::default()
    }
}

fn priors(cfg: &CimrlConfig) -> Priors {
    let bc = BcModelConfig {
        hidden: 16,
        ..BcModelConfig::default()
    };
    Priors::new(
        cfg.priors,
        BcGenerator::new("bc", bc.init(5, &Device::flex()), bc),
        cfg.lattice.clone(),
        cfg.max_candidates,
    )
}

fn digest(net: &CimrlNet) -> String {
    let bytes = module_bytes(net).unwrap();
    harness_core::fsio::hex(&Sha256::digest(&bytes))
}

#[test]
fn a_short_training_is_byte_identical_twice() {
    let cfg = tiny();
    let a = train(&cfg, &|| priors(&cfg), None, None, None).unwrap();
    let b = train(&cfg, &|| priors(&cfg), None, None, None).unwrap();
    assert_eq!(digest(&a.net), digest(&b.net));
    assert_eq!(a.curve, b.curve);
    assert_eq!(
        a.updates, 9,
        "3 updates per iteration, from the end of the warm-up collection on"
    );
    assert!(a.env_steps > 0);
    // The curve has one row per iteration and an evaluation at the end.
    assert_eq!(a.curve.rows.len(), 3);
    assert!(a.curve.rows[2][11].is_some() && a.curve.rows[1][11].is_none());
    // Different seed, different weights.
    let other = CimrlConfig {
        seed: 12,
        ..cfg.clone()
    };
    let c = train(&other, &|| priors(&other), None, None, None).unwrap();
    assert_ne!(digest(&a.net), digest(&c.net));
}

#[test]
fn collected_episodes_are_whole_and_well_formed() {
    let cfg = tiny();
    let policy = CimrlPolicy::new(cfg.net().init(1, &Device::flex()), cfg.clone(), priors(&cfg));
    let scenes: Vec<Arc<PreparedScene>> = (0..4)
        .map(|i| Arc::new(PreparedScene::new(generate_scene(&cfg.procedural, 3, i))))
        .collect();
    let mut rngs: Vec<HarnessRng> = scenes.iter().map(|p| derive_rng(1, &p.scene.id, 0, "t")).collect();
    let eps = collect(&policy, &scenes, &mut rngs, SimConfig::default(), 0.0).unwrap();
    assert_eq!(eps.len(), 4);
    for e in &eps {
        match e.end {
            // 16 decisions + the bootstrap state.
            EpisodeEnd::TimeLimit => assert_eq!(e.steps.len(), 17),
            EpisodeEnd::Violation => {
                assert!(e.collided || e.offroad);
                assert_eq!(e.steps.last().unwrap().cost, 1.0);
            }
        }
        for s in &e.steps {
            assert!(s.action < s.candidates() && s.candidates() <= cfg.max_candidates);
            assert!(s.features.len() % CAND_DIM == 0);
        }
        let costs = e.steps.iter().filter(|s| s.cost > 0.0).count();
        assert!(costs <= 1, "a violation ends the episode");
    }
}

fn episode_bits(e: &StoredEpisode) -> Vec<u64> {
    let mut v = vec![
        e.end as u64,
        e.collided as u64,
        e.offroad as u64,
        e.progress_m.to_bits(),
        e.reward.to_bits(),
    ];
    for s in &e.steps {
        v.extend(s.state.flat().iter().map(|x| x.to_bits() as u64));
        v.extend(s.features.iter().map(|x| x.to_bits() as u64));
        v.extend([
            s.action as u64,
            s.reward.to_bits() as u64,
            s.cost.to_bits() as u64,
            s.acting as u64,
        ]);
    }
    v
}

#[test]
fn a_chunk_collected_alone_matches_the_full_iteration() {
    let cfg = CimrlConfig {
        episodes_per_iteration: 20,
        ..tiny()
    };
    assert_eq!(chunks_per_iteration(&cfg), 3);
    let policy = CimrlPolicy::new(cfg.net().init(3, &Device::flex()), cfg.clone(), priors(&cfg));
    let scenes = cfg.scene_set().unwrap();
    for it in [0, 1] {
        let all = collect_chunks(&policy, &scenes, it, &[0, 1, 2]).unwrap();
        assert_eq!(all.len(), 20);
        let mut alone = collect_chunks(&policy, &scenes, it, &[2]).unwrap();
        let mut first = collect_chunks(&policy, &scenes, it, &[1, 0]).unwrap();
        // [1, 0] comes back in that order: chunk 1 (8..16), then chunk 0.
        let chunk0 = first.split_off(8);
        let pieced: Vec<StoredEpisode> = chunk0.into_iter().chain(first).chain(alone.drain(..)).collect();
        let a: Vec<_> = all.iter().map(episode_bits).collect();
        let b: Vec<_> = pieced.iter().map(episode_bits).collect();
        assert_eq!(a, b, "iteration {it}");
    }
}

#[test]
fn a_distributed_training_is_byte_identical_to_train() {
    use crate::rl::episodes_io::{
        Expected, ShardHeader, assemble, check_shard, decode_shard, encode_shard, sha256, shard_chunks, shard_episodes,
    };
    let cfg = CimrlConfig {
        episodes_per_iteration: 20,
        ..tiny()
    };
    let local = train(&cfg, &|| priors(&cfg), None, None, None).unwrap();
    let key = key(&cfg);
    let mut learner = Learner::new(&cfg, None).unwrap();
    let scenes = cfg.scene_set().unwrap();
    while !learner.done() {
        let it = learner.iteration();
        let weights = learner.weights_for_iteration(it).unwrap();
        assert!(learner.weights_for_iteration(it + 1).is_err());
        let w = sha256(&weights);
        let n = 2;
        let shards: Vec<Vec<StoredEpisode>> = (0..n)
            .map(|k| {
                // What an actor does: weights from bytes, its chunks, a file.
                let policy = policy_from_weights(&cfg, weights.clone(), priors(&cfg)).unwrap();
                let eps = collect_chunks(&policy, &scenes, it, &shard_chunks(&cfg, k, n)).unwrap();
                let header = ShardHeader {
                    key: key.clone(),
                    iteration: it as u64,
                    shard_index: k,
                    shard_count: n,
                    episodes_per_iteration: cfg.episodes_per_iteration as u64,
                    weights_sha256: w,
                    indices: shard_episodes(&cfg, k, n),
                };
                let bytes = encode_shard(&header, &eps).unwrap();
                let (h, back) = decode_shard(&bytes).unwrap();
                let x = Expected {
                    cfg: &cfg,
                    key: &key,
                    iteration: it as u64,
                    shard_index: k,
                    shard_count: n,
                    weights_sha256: w,
                };
                check_shard(&h, &back, &x).unwrap();
                back
            })
            .collect();
        let eps = assemble(&cfg, shards).unwrap();
        learner.ingest_and_update(it, eps, &|| priors(&cfg)).unwrap();
    }
    let dist = learner.finish();
    assert_eq!(digest(&dist.net), digest(&local.net));
    assert_eq!(dist.curve.csv(), local.curve.csv());
    assert_eq!((dist.env_steps, dist.updates), (local.env_steps, local.updates));
}

#[test]
fn a_stopped_training_resumes_from_its_partial_checkpoint() {
    let dir = std::env::temp_dir().join(format!("harness-cimrl-resume-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("cimrl.bpk");
    let cfg = tiny();
    let first = train(&cfg, &|| priors(&cfg), Some(&path), None, Some(2)).unwrap();
    assert_eq!(first.curve.rows.len(), 2);
    assert!(dir.join("cimrl.partial.json").exists());
    // Reliability item 6: a tampered partial is refused, not resumed from.
    let online = dir.join("cimrl.partial.online.bpk");
    let good = std::fs::read(&online).unwrap();
    let mut bad = good.clone();
    let mid = bad.len() / 2;
    bad[mid] ^= 1;
    std::fs::write(&online, &bad).unwrap();
    let e = train(&cfg, &|| priors(&cfg), Some(&path), None, None).err().unwrap();
    assert!(matches!(e, crate::LearnError::DamagedPartial(_)), "{e}");
    assert!(e.to_string().contains("does not match its weight files"), "{e}");
    assert!(
        !dir.join("cimrl.partial.json").exists(),
        "the damaged partial is removed"
    );
    // Stopped again; this time the partial is intact.
    train(&cfg, &|| priors(&cfg), Some(&path), None, Some(2)).unwrap();
    let _ = good;
    let resumed = train(&cfg, &|| priors(&cfg), Some(&path), None, None).unwrap();
    assert_eq!(resumed.resumed_from, Some(2));
    assert_eq!(resumed.curve.rows.len(), 3);
    // (Compared as CSV: the JSON of the partial may round the last bit.)
    let head = |c: &Curve| c.csv().lines().take(3).collect::<Vec<_>>().join("\n");
    assert_eq!(head(&resumed.curve), head(&first.curve));
    assert_eq!(resumed.updates, 9);
    assert!(!dir.join("cimrl.partial.json").exists(), "partials removed when done");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A trainer with a filled buffer (one warm-up collection), for updates.
fn trainer_with_episodes(cfg: &CimrlConfig) -> (Trainer, Vec<StoredEpisode>) {
    let mut tr = Trainer::new(cfg.clone()).unwrap();
    let eps = tr.collect_iteration(&|| priors(cfg)).unwrap();
    assert!(eps.len() >= 4 && eps.iter().all(|e| !e.steps.is_empty()));
    (tr, eps)
}

fn updated(cfg: &CimrlConfig, eps: &[StoredEpisode], threads: usize) -> (String, Vec<f32>, UpdateStats) {
    let (mut tr, _) = trainer_with_episodes(cfg);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    let mut optim = burn::optim::AdamConfig::new().init();
    let picks: Vec<&StoredEpisode> = eps.iter().take(4).collect();
    let stats = pool.install(|| tr.update(&picks, &mut optim)).unwrap();
    struct Flat(Vec<f32>);
    impl burn::module::ModuleVisitor for Flat {
        fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
            self.0.extend(crate::rl::nn::values(param.val()).unwrap());
        }
    }
    let mut flat = Flat(Vec::new());
    tr.online.valid().visit(&mut flat);
    (digest(&tr.online.valid()), flat.0, stats)
}

#[test]
fn a_sharded_update_is_the_same_step_and_independent_of_threads() {
    let single = tiny();
    let sharded = CimrlConfig {
        update_shards: 2,
        ..tiny()
    };
    let (_, eps) = trainer_with_episodes(&single);
    let (d1, w1, s1) = updated(&single, &eps, 1);
    let (d2a, w2, s2) = updated(&sharded, &eps, 1);
    let (d2b, _, _) = updated(&sharded, &eps, 2);
    // The groups are fixed by the batch, not by the pool.
    assert_eq!(d2a, d2b);
    // The same objective: losses equal up to float order, the same Adam
    // step on every weight (Adam's first step moves each weight by about
    // lr whatever the gradient's size, so equal steps mean equal signs).
    for (a, b) in [
        (s1.task, s2.task),
        (s1.risk, s2.risk),
        (s1.pi_task, s2.pi_task),
        (s1.pi_recov, s2.pi_recov),
    ] {
        assert!((a - b).abs() <= 1e-5 * (1.0 + a.abs()), "{a} vs {b}");
    }
    assert!((s1.entropy_task - s2.entropy_task).abs() < 1e-6);
    assert_eq!(w1.len(), w2.len());
    let moved_apart = w1.iter().zip(&w2).filter(|(a, b)| (*a - *b).abs() > 1e-4).count();
    assert!(
        moved_apart * 100 <= w1.len(),
        "{moved_apart} of {} weights differ by more than 1e-4",
        w1.len()
    );
    // One shard is the single pass, byte for byte.
    let (d1b, ..) = updated(
        &CimrlConfig {
            update_shards: 1,
            ..tiny()
        },
        &eps,
        2,
    );
    assert_eq!(d1, d1b);
}

#[test]
fn select_best_keeps_the_evaluated_network_with_the_lowest_validation_score() {
    let cfg = CimrlConfig {
        iterations: 4,
        eval_every: 1,
        ..tiny()
    };
    let mut learner = Learner::new(&cfg, None).unwrap();
    let mut evaluated = Vec::new();
    while !learner.done() {
        let it = learner.iteration();
        let eps = learner.collect_local(&|| priors(&cfg)).unwrap();
        learner.ingest_and_update(it, eps, &|| priors(&cfg)).unwrap();
        evaluated.push(digest(&learner.tr.online.valid()));
    }
    let score_col = CURVE_COLUMNS.iter().position(|c| *c == "eval_score").unwrap();
    let scores: Vec<f64> = learner.tr.curve.rows.iter().map(|r| r[score_col].unwrap()).collect();
    let best = (0..scores.len()).fold(0, |b, i| if scores[i] < scores[b] { i } else { b });
    let (score, iteration) = learner.kept().unwrap();
    assert_eq!((score, iteration), (scores[best], best + 1), "{scores:?}");
    let trained = learner.finish();
    assert_eq!(digest(&trained.net), evaluated[best]);
    // Without select_best the last network is returned.
    let last = train(
        &CimrlConfig {
            select_best: false,
            ..cfg.clone()
        },
        &|| priors(&cfg),
        None,
        None,
        None,
    )
    .unwrap();
    assert_eq!(digest(&last.net), evaluated[3]);
}

#[test]
fn calibration_rolls_out_every_held_out_scene_and_reads_as_probabilities() {
    let cfg = tiny();
    let trained = train(&cfg, &|| priors(&cfg), None, None, None).unwrap();
    let scenes = cfg.scene_set().unwrap().calibration_scenes(4);
    let policy = CimrlPolicy::new(trained.net, cfg.clone(), priors(&cfg));
    let c = crate::rl::cimrl::calibration::calibrate(&policy, &scenes, SimConfig::default()).unwrap();
    assert_eq!(c.scenes, 4);
    assert!(c.decisions >= 4, "{c:?}");
    assert_eq!(c.bins.iter().map(|b| b.decisions).sum::<usize>(), c.decisions);
    assert!((0.0..=1.0).contains(&c.ece) && (0.0..=1.0).contains(&c.mean_predicted));
    assert!(c.filter_removed_share + c.recovery_share <= 1.0);
    let again = crate::rl::cimrl::calibration::calibrate(&policy, &scenes, SimConfig::default()).unwrap();
    assert_eq!(c, again, "deterministic");
}

#[test]
fn the_imitation_term_pulls_the_task_policy_toward_the_labels() {
    let cfg = CimrlConfig {
        imitation_weight: 5.0,
        task_logit_scale: 20.0,
        ..tiny()
    };
    let (mut tr, eps) = trainer_with_episodes(&cfg);
    let rows: Vec<&StoredStep> = eps.iter().flat_map(|e| &e.steps).collect();
    assert!(rows.iter().filter(|s| s.label.is_some()).count() * 2 > rows.len());
    assert!(rows.iter().all(|s| s.label.is_none_or(|l| l < s.candidates())));
    let mut optim = burn::optim::AdamConfig::new().init();
    let picks: Vec<&StoredEpisode> = eps.iter().take(4).collect();
    let first = tr.update(&picks, &mut optim).unwrap().imitation;
    let mut last = first;
    for _ in 0..100 {
        last = tr.update(&picks, &mut optim).unwrap().imitation;
    }
    assert!(first > 0.0 && last < 0.5 * first, "cross-entropy {first} -> {last}");
    // At weight 0 the term is neither computed nor part of the key.
    let (mut plain, _) = trainer_with_episodes(&tiny());
    let mut fresh = burn::optim::AdamConfig::new().init();
    assert_eq!(plain.update(&picks, &mut fresh).unwrap().imitation, 0.0);
    assert!(!serde_json::to_string(&tiny()).unwrap().contains("imitation_weight"));
    assert_ne!(key(&cfg), key(&tiny()));
}
