//! Inference latency of the BC generator per decision at batch 1, 8 and 64
//! (untrained weights of the default shape: latency does not depend on
//! them), and of the observation encoding alone.
//! `cargo run --release -p harness-learn --example bc_latency`.

use burn::prelude::*;
use harness_agents::MotionGenerator;
use harness_core::{Observation, SceneGeometry, SimConfig, Simulation};
use harness_learn::bc::BcGenerator;
use harness_learn::bc::model::BcModelConfig;
use harness_learn::encoding::encode_observation;
use harness_scenarios::{ProceduralParams, generate_scene};
use std::time::Instant;

fn main() {
    let cfg = BcModelConfig::default();
    let generator_cfg = cfg.clone();
    let generator = BcGenerator::new("bc", cfg.init(1, &Device::flex()), cfg);
    let scenes: Vec<_> = (0..64)
        .map(|i| generate_scene(&ProceduralParams::default(), 99, i))
        .collect();
    let geos: Vec<SceneGeometry> = scenes.iter().map(SceneGeometry::new).collect();
    let sims: Vec<Simulation> = scenes
        .iter()
        .zip(&geos)
        .map(|(s, g)| Simulation::new(s, g, SimConfig::default()))
        .collect();
    let obs: Vec<Observation> = sims.iter().map(|s| s.observation()).collect();
    for batch in [1usize, 8, 64] {
        let reps = (256 / batch).max(4);
        let _ = generator.propose(&obs[..batch]);
        let t0 = Instant::now();
        for r in 0..reps {
            let start = (r * batch) % (64 - batch + 1);
            let _ = generator.propose(&obs[start..start + batch]).expect("propose");
        }
        let per_call = t0.elapsed().as_secs_f64() / reps as f64;
        // Forward pass only (encoding and rollouts excluded) for comparison.
        let t1 = Instant::now();
        for r in 0..reps {
            let start = (r * batch) % (64 - batch + 1);
            let _ = generator.raw(&obs[start..start + batch]).expect("raw");
        }
        let raw = t1.elapsed().as_secs_f64() / reps as f64;
        // Encoding only, as `raw` does it (one observation after another).
        let t2 = Instant::now();
        for r in 0..reps {
            let start = (r * batch) % (64 - batch + 1);
            for o in &obs[start..start + batch] {
                std::hint::black_box(encode_observation(&generator_cfg.encoder, o));
            }
        }
        let enc = t2.elapsed().as_secs_f64() / reps as f64;
        println!(
            "batch {batch:>2}: {:.3} ms per call, {:.3} ms per decision (encode + forward: {:.3} ms, encode alone: {:.1} us per decision)",
            per_call * 1e3,
            per_call * 1e3 / batch as f64,
            raw * 1e3 / batch as f64,
            enc * 1e6 / batch as f64
        );
    }
}
