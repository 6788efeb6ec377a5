//! Training throughput of the learners (issue 15): CIMRL updates per
//! second at the default batch (12 whole episodes), in one pass and split
//! into two data-parallel groups (`update_shards: 2`), CIMRL env decisions
//! per second while collecting (on training scenes already prepared, and
//! on scenes met for the first time), SAC updates per second at batch 256, BC
//! samples per second. Each is measured on one core (a one-thread rayon
//! pool) and on every core of the machine. `THROUGHPUT_CPU=1` reports
//! rates per CPU second of one thread instead (load hardly moves them),
//! `THROUGHPUT_FIXED_UPDATES=n` times n updates outside criterion, and
//! `THROUGHPUT_SHARDS=k` sets the CIMRL and BC groups for both modes.

use burn::optim::AdamConfig;
use burn::prelude::*;
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use harness_core::rng::{mix, rng_from_seed};
use harness_learn::bc::BcGenerator;
use harness_learn::rl::candidates::{PriorKind, Priors};
use harness_learn::rl::cimrl::CimrlConfig;
use harness_learn::rl::cimrl::train::{StoredEpisode, StoredStep, Trainer};
use rand::Rng;
use std::time::Duration;

/// The waymax row's CIMRL config; `THROUGHPUT_SHARDS=k` sets
/// `update_shards` for the fixed-update and CPU-second modes.
fn cimrl_cfg() -> CimrlConfig {
    CimrlConfig {
        priors: PriorKind::BcHeuristic,
        update_shards: env_usize("THROUGHPUT_SHARDS").unwrap_or(1),
        ..CimrlConfig::default()
    }
}

fn priors(cfg: &CimrlConfig) -> Priors {
    let bc = cfg.bc.train.model.clone();
    Priors::new(
        cfg.priors,
        BcGenerator::new("bc", bc.init(5, &Device::flex()), bc),
        cfg.lattice.clone(),
        cfg.max_candidates,
    )
}

/// SHA-256 of every collected value (states, features, actions, rewards):
/// equal digests mean a collection change kept the same bytes.
fn episodes_digest(eps: &[StoredEpisode]) -> String {
    use sha2::{Digest, Sha256};
    let mut h = Sha256::new();
    for e in eps {
        h.update([e.end as u8, e.collided as u8, e.offroad as u8]);
        h.update(e.progress_m.to_le_bytes());
        for s in &e.steps {
            for x in s.state.flat().iter().chain(&s.features) {
                h.update(x.to_le_bytes());
            }
            h.update((s.action as u64).to_le_bytes());
            h.update(s.reward.to_le_bytes());
            h.update(s.cost.to_le_bytes());
        }
    }
    h.finalize().iter().take(8).map(|b| format!("{b:02x}")).collect()
}

/// SHA-256 of a module's checkpoint bytes: equal digests after the same
/// updates mean an update change kept the same bytes.
fn weights_digest<M: burn::module::Module>(m: &M) -> String {
    use sha2::{Digest, Sha256};
    let bytes = harness_learn::rl::nn::module_bytes(m).expect("weights");
    Sha256::digest(&bytes)
        .iter()
        .take(8)
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Multiply-adds of one CIMRL forward over a batch of whole episodes, as
/// the network runs it: the state encoder once per row (objects and map
/// chunks cut after the batch's last real one, as `BcInput` does), the
/// action encoder, the joint layers and both heads per candidate slot
/// (`n_max` per row, padding included), the joint layer's state half once
/// per row.
fn forward_macs(cfg: &CimrlConfig, eps: &[&StoredEpisode]) -> f64 {
    use harness_learn::rl::candidates::CAND_DIM;
    let e = &cfg.encoder;
    let h = cfg.hidden as f64;
    let rows: Vec<_> = eps.iter().flat_map(|e| e.steps.iter()).collect();
    let used = |m: &dyn Fn(&StoredStep) -> &[f32]| {
        rows.iter()
            .map(|r| m(r).iter().rposition(|v| *v != 0.0).map_or(0, |i| i + 1))
            .max()
            .unwrap_or(0)
            .max(1) as f64
    };
    let k = used(&|r| &r.state.agent_mask);
    let l = used(&|r| &r.state.map_mask);
    let n_max = rows.iter().map(|r| r.candidates()).max().unwrap_or(1) as f64;
    let state = e.ego_dim() as f64 * h
        + h * h
        + k * (e.agent_dim() as f64 * h + h * h)
        + l * (e.map_dim() as f64 * h + h * h)
        + 3.0 * h * h
        + h * h;
    let cand = CAND_DIM as f64 * h + 3.0 * h * h + 4.0 * h;
    rows.len() as f64 * (state + n_max * cand)
}

/// A gradient batch: `n` episodes of `buffer` drawn uniformly with
/// replacement, as the trainer draws them.
fn pick_episodes<'a>(rng: &mut impl Rng, buffer: &'a [StoredEpisode], n: usize) -> Vec<&'a StoredEpisode> {
    (0..n)
        .map(|_| &buffer[(rng.next_u64() % buffer.len() as u64) as usize])
        .collect()
}

/// CPU seconds of this process so far (user + system, every thread, from
/// /proc/self/stat at 100 ticks per second; 0 where that is missing). A
/// loaded machine stretches wall time but hardly CPU time, so
/// `THROUGHPUT_CPU=1` reports rates per CPU second of one thread.
fn cpu_secs() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<f64> = rest.split_whitespace().map(|v| v.parse().unwrap_or(0.0)).collect();
    (f.get(11).copied().unwrap_or(0.0) + f.get(12).copied().unwrap_or(0.0)) / 100.0
}

/// A numeric bench setting from the environment.
fn env_usize(name: &str) -> Option<usize> {
    std::env::var(name).ok().and_then(|v| v.parse().ok())
}

fn cpu_mode() -> bool {
    std::env::var("THROUGHPUT_CPU").is_ok_and(|v| v == "1")
}

fn one_thread() -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("thread pool")
}

fn pools() -> Vec<(String, rayon::ThreadPool)> {
    let all = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut v = vec![1];
    if all > 1 {
        v.push(all);
    }
    v.into_iter()
        .map(|n| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .expect("thread pool");
            (format!("{n}core"), pool)
        })
        .collect()
}

fn cimrl(c: &mut Criterion) {
    let cfg = cimrl_cfg();
    let mut tr = Trainer::new(cfg.clone()).expect("trainer");
    // A buffer of two collected iterations (64 episodes) of the untrained
    // policy over the BC + lattice priors (the waymax row's candidates).
    let mut buffer: Vec<StoredEpisode> = Vec::new();
    let single = one_thread();
    let (cpu0, wall0) = (cpu_secs(), std::time::Instant::now());
    for it in 0..2 {
        tr.iteration = it;
        let mut run = || tr.collect_iteration(&|| priors(&cfg)).expect("collect");
        buffer.extend(if cpu_mode() { single.install(run) } else { run() });
    }
    let decisions: u64 = buffer.iter().map(|e| e.steps.len() as u64).sum();
    if cpu_mode() {
        let (cpu, wall) = (cpu_secs() - cpu0, wall0.elapsed().as_secs_f64());
        eprintln!(
            "cpu: cimrl collect (1 thread) {:.0} decisions per CPU second ({:.0} per wall second)",
            decisions as f64 / cpu,
            decisions as f64 / wall
        );
        let mut optim = AdamConfig::new().init();
        let mut rng = rng_from_seed(mix(&[7, 15]));
        let n = 40;
        let (cpu0, wall0) = (cpu_secs(), std::time::Instant::now());
        for _ in 0..n {
            let picks = pick_episodes(&mut rng, &buffer, cfg.batch_episodes);
            single.install(|| tr.update(&picks, &mut optim).expect("update"));
        }
        let (cpu, wall) = (cpu_secs() - cpu0, wall0.elapsed().as_secs_f64());
        eprintln!(
            "cpu: cimrl update (1 thread) {:.1} updates per CPU second ({:.1} per wall second), weights sha256 {}",
            n as f64 / cpu,
            n as f64 / wall,
            weights_digest(&tr.online)
        );
    }
    let rows_per_batch = decisions as f64 / buffer.len() as f64 * cfg.batch_episodes as f64;
    {
        let real = |m: &[f32]| m.iter().filter(|v| **v != 0.0).count() as f64;
        let n = decisions as f64;
        let steps = || buffer.iter().flat_map(|e| e.steps.iter());
        eprintln!(
            "cimrl rows: mean real objects {:.1} of {}, map chunks {:.1} of {}, candidates {:.1} (max {})",
            steps().map(|s| real(&s.state.agent_mask)).sum::<f64>() / n,
            cfg.encoder.max_agents,
            steps().map(|s| real(&s.state.map_mask)).sum::<f64>() / n,
            cfg.encoder.max_polylines,
            steps().map(|s| s.candidates() as f64).sum::<f64>() / n,
            steps().map(|s| s.candidates()).max().unwrap_or(0),
        );
    }
    eprintln!(
        "cimrl: {} episodes, {decisions} stored decisions, ~{rows_per_batch:.0} rows per batch, episodes sha256 {}",
        buffer.len(),
        episodes_digest(&buffer)
    );
    // A fixed number of updates outside criterion, for instruction
    // counts under callgrind (repeatable on a loaded machine).
    if cpu_mode() {
        // As training runs them: an iteration's collection, then its
        // updates, twice (the allocator sees the phases alternate).
        let single = one_thread();
        let mut optim = AdamConfig::new().init();
        let mut rng = rng_from_seed(mix(&[7, 16]));
        let (mut c_cpu, mut u_cpu, mut c_n, mut u_n) = (0.0, 0.0, 0u64, 0usize);
        for it in 2..4 {
            tr.iteration = it;
            let t = cpu_secs();
            let eps = single.install(|| tr.collect_iteration(&|| priors(&cfg)).expect("collect"));
            c_cpu += cpu_secs() - t;
            c_n += eps.iter().map(|e| e.steps.len() as u64).sum::<u64>();
            buffer.extend(eps);
            let t = cpu_secs();
            for _ in 0..cfg.updates_per_iteration {
                let picks = pick_episodes(&mut rng, &buffer, cfg.batch_episodes);
                single.install(|| tr.update(&picks, &mut optim).expect("update"));
                u_n += 1;
            }
            u_cpu += cpu_secs() - t;
        }
        eprintln!(
            "cpu: cimrl loop (1 thread, 2 x (collect {} episodes, {} updates)): {:.0} decisions and {:.1} updates per CPU second",
            cfg.episodes_per_iteration,
            cfg.updates_per_iteration,
            c_n as f64 / c_cpu,
            u_n as f64 / u_cpu
        );
        return;
    }
    if let Some(n) = env_usize("THROUGHPUT_FIXED_UPDATES") {
        let mut optim = AdamConfig::new().init();
        let mut rng = rng_from_seed(mix(&[7, 15]));
        let started = std::time::Instant::now();
        let mut macs = 0.0;
        for _ in 0..n {
            let picks = pick_episodes(&mut rng, &buffer, cfg.batch_episodes);
            macs += forward_macs(&cfg, &picks);
            tr.update(&picks, &mut optim).expect("update");
        }
        let secs = started.elapsed().as_secs_f64();
        // Forward + backward (about twice the forward) of the online net
        // and the target net's forward: four forwards' worth.
        eprintln!(
            "{n} updates in {secs:.3} s, online weights sha256 {}; {:.0} M multiply-adds per forward, \
             ~{:.2} GFLOP per update (4 forwards), {:.1} GFLOP/s achieved",
            weights_digest(&tr.online),
            macs / n as f64 / 1e6,
            8.0 * macs / n as f64 / 1e9,
            8.0 * macs / secs / 1e9
        );
        return;
    }
    let mut g = c.benchmark_group("cimrl");
    g.sample_size(10)
        .measurement_time(Duration::from_secs(8))
        .warm_up_time(Duration::from_secs(2));
    // The same updates with the batch split into two groups of whole
    // episodes (`update_shards: 2`, other float order, so other bytes):
    // what a second core buys the update.
    let mut sharded = Trainer::new(CimrlConfig {
        update_shards: 2,
        ..cfg.clone()
    })
    .expect("trainer");
    for (label, trainer) in [("update_2shards", &mut sharded), ("update", &mut tr)] {
        for (name, pool) in pools() {
            g.throughput(Throughput::Elements(1));
            g.bench_function(format!("{label}/{name}"), |b| {
                let mut optim = AdamConfig::new().init();
                let mut rng = rng_from_seed(mix(&[7, 15]));
                b.iter(|| {
                    let picks = pick_episodes(&mut rng, &buffer, cfg.batch_episodes);
                    pool.install(|| trainer.update(&picks, &mut optim).expect("update"))
                })
            });
        }
    }
    for (name, pool) in pools() {
        // One collection chunk of 8 episodes per iteration of the bench.
        let per_chunk = decisions as f64 / buffer.len() as f64 * 8.0;
        g.throughput(Throughput::Elements(
            (per_chunk * pool.current_num_threads() as f64) as u64,
        ));
        // `collect_chunk`: over training scenes already prepared (generated,
        // geometry built), as a training meets each scene after its first
        // visit; `collect_chunk_first_visit`: every scene met for the first
        // time (generated and prepared in the measurement).
        for (label, first_visit) in [("collect_chunk", false), ("collect_chunk_first_visit", true)] {
            g.bench_function(format!("{label}/{name}"), |b| {
                let policy = harness_learn::rl::cimrl::CimrlPolicy::new(tr.online.valid(), cfg.clone(), priors(&cfg));
                let kept = cfg.scene_set().expect("scenes");
                b.iter(|| {
                    let fresh = first_visit.then(|| cfg.scene_set().expect("scenes"));
                    let scenes = fresh.as_ref().unwrap_or(&kept);
                    let chunks: Vec<usize> = (0..pool.current_num_threads()).collect();
                    pool.install(|| harness_learn::rl::cimrl::train::collect_chunks(&policy, scenes, 3, &chunks))
                        .expect("collect")
                })
            });
        }
    }
    g.finish();
}

/// BC Adam steps at the suites' batch (64) over the default model, as
/// `bc::train::train` reports them (optimiser steps only, dataset building
/// excluded): one short training per pool size.
fn bc(c: &mut Criterion) {
    let _ = c;
    let shards: usize = env_usize("THROUGHPUT_SHARDS").unwrap_or(1);
    {
        let cfg = harness_learn::bc::train::TrainConfig {
            scenes: 12,
            ..Default::default()
        };
        let (train, _) = harness_learn::bc::data::build_datasets(&cfg);
        let e = &cfg.model.encoder;
        let real = |m: &[f32]| m.iter().filter(|v| **v != 0.0).count() as f64;
        let n = train.examples.len().max(1) as f64;
        eprintln!(
            "bc examples: {} , mean real objects {:.1} of {}, map chunks {:.1} of {}",
            train.examples.len(),
            train.examples.iter().map(|x| real(&x.agent_mask)).sum::<f64>() / n,
            e.max_agents,
            train.examples.iter().map(|x| real(&x.map_mask)).sum::<f64>() / n,
            e.max_polylines,
        );
    }
    for (name, pool) in pools() {
        let cfg = harness_learn::bc::train::TrainConfig {
            scenes: 12,
            steps: 40,
            batch: 64,
            eval_every: 40,
            shards,
            ..Default::default()
        };
        if cpu_mode() && pool.current_num_threads() != 1 {
            continue;
        }
        let cfg = harness_learn::bc::train::TrainConfig {
            steps: if cpu_mode() { 200 } else { cfg.steps },
            eval_every: if cpu_mode() { 200 } else { cfg.eval_every },
            ..cfg
        };
        let cpu0 = cpu_secs();
        let t = pool
            .install(|| harness_learn::bc::train::train(&cfg, None))
            .expect("bc training");
        if cpu_mode() {
            eprintln!(
                "cpu: bc training of {} steps (1 thread, dataset included) {:.1} CPU seconds",
                cfg.steps,
                cpu_secs() - cpu0
            );
        }
        eprintln!(
            "bc/{name} ({shards} shard(s)): {:.0} samples/s ({:.1} Adam steps/s at batch 64), weights sha256 {}",
            t.samples_per_second,
            t.samples_per_second / 64.0,
            weights_digest(&t.model)
        );
    }
}

/// SAC gradient updates at the default batch (256 transitions) over a
/// replay buffer of the demonstrations (one expert episode per training
/// scene), as the trainer runs them after collection.
fn sac(c: &mut Criterion) {
    use harness_learn::rl::sac::SacConfig;
    use harness_learn::rl::sac::train::Trainer as SacTrainer;
    let cfg = SacConfig::default();
    let mut g = c.benchmark_group("sac");
    g.sample_size(10)
        .measurement_time(Duration::from_secs(8))
        .warm_up_time(Duration::from_secs(2));
    g.throughput(Throughput::Elements(1));
    for (name, pool) in pools() {
        let (mut tr, nets) = SacTrainer::new(cfg.clone()).expect("sac trainer");
        tr.collect_demonstrations(&nets.net).expect("demonstrations");
        let rows = tr.buffer.len() as u64;
        let mut nets = Some(nets);
        let mut optim_critic = AdamConfig::new().init();
        let mut optim_actor = AdamConfig::new().init();
        let mut rng = rng_from_seed(mix(&[13, 256]));
        // One update on a uniform batch of the buffer, as the trainer runs it.
        let mut step = |nets: &mut Option<_>| {
            let picks: Vec<usize> = (0..cfg.batch).map(|_| (rng.next_u64() % rows) as usize).collect();
            let current = nets.take().expect("networks");
            let (next, _) = pool
                .install(|| tr.update(current, &picks, &mut rng, &mut optim_critic, &mut optim_actor))
                .expect("update");
            *nets = Some(next);
        };
        if cpu_mode() {
            if pool.current_num_threads() != 1 {
                continue;
            }
            let n = 300;
            let (cpu0, wall0) = (cpu_secs(), std::time::Instant::now());
            for _ in 0..n {
                step(&mut nets);
            }
            let (cpu, wall) = (cpu_secs() - cpu0, wall0.elapsed().as_secs_f64());
            eprintln!(
                "cpu: sac update (1 thread) {:.1} updates per CPU second ({:.1} per wall second)",
                n as f64 / cpu,
                n as f64 / wall
            );
            continue;
        }
        if let Some(n) = env_usize("THROUGHPUT_FIXED_UPDATES") {
            let started = std::time::Instant::now();
            for _ in 0..n {
                step(&mut nets);
            }
            let n_ = nets.as_ref().expect("networks");
            eprintln!(
                "sac/{name}: {n} updates in {:.3} s, weights sha256 {} {}",
                started.elapsed().as_secs_f64(),
                weights_digest(&n_.net),
                weights_digest(&n_.target)
            );
            continue;
        }
        g.bench_function(format!("update/{name}"), |b| {
            b.iter(|| {
                step(&mut nets);
            })
        });
    }
    g.finish();
}

/// The achieved f32 matmul rate of the Flex backend on one core and on
/// every core, for a large square product and for the learners' typical
/// shapes (rows x 64 x 64 as in CIMRL, rows x 128 x 128 as in BC): the
/// ceiling the learners' FLOP counts are compared against.
fn matmul_rate(c: &mut Criterion) {
    let _ = c;
    let d = Device::flex();
    for (name, pool) in pools() {
        for (m, k, n) in [(1024, 1024, 1024), (6000, 64, 64), (4096, 128, 128)] {
            let a = Tensor::<2>::from_data(
                TensorData::new((0..m * k).map(|i| (i % 97) as f32 * 0.01).collect::<Vec<f32>>(), [m, k]),
                &d,
            );
            let b = Tensor::<2>::from_data(
                TensorData::new((0..k * n).map(|i| (i % 89) as f32 * 0.01).collect::<Vec<f32>>(), [k, n]),
                &d,
            );
            let reps = (4e9 / (2.0 * (m * k * n) as f64)).ceil() as usize;
            let started = std::time::Instant::now();
            pool.install(|| {
                for _ in 0..reps {
                    let _ = a.clone().matmul(b.clone()).into_data();
                }
            });
            let secs = started.elapsed().as_secs_f64();
            eprintln!(
                "matmul/{name} {m}x{k}x{n}: {:.1} GFLOP/s",
                2.0 * (m * k * n) as f64 * reps as f64 / secs / 1e9
            );
        }
    }
}

criterion_group!(benches, cimrl, sac, bc, matmul_rate);
criterion_main!(benches);
