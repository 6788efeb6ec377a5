//! Throughput benchmarks (cargo bench -p harness):
//! - sim/*: the SPEC workload (64 valid vehicles, ~20k road-edge points,
//!   log playback, expert ego, 80 steps). `all_objects` computes overlap,
//!   offroad and kinematic infeasibility for every valid object, as Waymax
//!   does; `ego` only for the ego. Each at 1 and 2 threads; throughput is
//!   reported in agent-steps (group sim_agent_steps) and scenario-steps
//!   (group sim_scenario_steps).
//! - suite/quick: `harness run suites/quick.yaml` end to end (scene
//!   generation, simulation, reports written to a temp folder).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use harness_core::synthetic::benchmark_scene;
use harness_core::{AgentMemory, Decision, MetricScope, SceneGeometry, SimConfig, Simulation};
use rayon::prelude::*;
use std::hint::black_box;
use std::time::Duration;

const EPISODES: usize = 16;
const STEPS: u64 = 80;

fn run_episodes(
    scene: &harness_core::Scene,
    geo: &SceneGeometry,
    agent: &dyn harness_core::Agent,
    scope: MetricScope,
) -> u32 {
    (0..EPISODES)
        .into_par_iter()
        .map(|e| {
            let cfg = SimConfig {
                metric_scope: scope,
                ..SimConfig::default()
            };
            let mut sim = Simulation::new(scene, geo, cfg);
            let mut rng = harness_core::rng::derive_rng(0, &scene.id, e as u64, "agent");
            let mut memory: AgentMemory = None;
            while !sim.done() {
                let a = agent
                    .act(&mut [Decision {
                        obs: sim.observation(),
                        rng: &mut rng,
                        memory: &mut memory,
                    }])
                    .unwrap();
                sim.apply(&a[0]);
            }
            sim.object_counts().overlapping + sim.finish().0.num_steps
        })
        .sum()
}

fn sim_benches(c: &mut Criterion) {
    let scene = benchmark_scene();
    let geo = SceneGeometry::new(&scene);
    let expert = harness_agents::build_agent("expert", "expert", &serde_json::Value::Null).unwrap();
    let objects = scene.num_objects() as u64;
    for (group_name, per_step) in [("sim_agent_steps", objects), ("sim_scenario_steps", 1)] {
        let mut group = c.benchmark_group(group_name);
        group
            .sample_size(10)
            .measurement_time(Duration::from_secs(4))
            .warm_up_time(Duration::from_secs(1));
        group.throughput(Throughput::Elements(EPISODES as u64 * STEPS * per_step));
        for threads in [1usize, 2] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            for (scope_name, scope) in [("all_objects", MetricScope::AllObjects), ("ego", MetricScope::Ego)] {
                group.bench_function(format!("{scope_name}/{threads}t"), |b| {
                    b.iter(|| pool.install(|| black_box(run_episodes(&scene, &geo, expert.as_ref(), scope))))
                });
            }
        }
        group.finish();
    }
}

fn suite_bench(c: &mut Criterion) {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let suite = harness::load_suite(&root.join("suites/quick.yaml"), &harness::Overrides::default()).unwrap();
    let out = std::env::temp_dir().join(format!("harness-bench-quick-{}", std::process::id()));
    let episodes = suite.num_scenes() * suite.agents.len() as u64;
    let mut group = c.benchmark_group("suite");
    group.sample_size(10).measurement_time(Duration::from_secs(5));
    group.throughput(Throughput::Elements(episodes));
    group.bench_function("quick_end_to_end", |b| {
        b.iter(|| {
            let records = harness::run_suite(
                &suite,
                &harness::RunOptions {
                    threads: 0,
                    progress: false,
                    shard: None,
                    cancel: None,
                },
            )
            .unwrap();
            harness::write_outputs(&suite, &records, &out).unwrap();
        })
    });
    group.finish();
    let _ = std::fs::remove_dir_all(&out);
}

criterion_group!(benches, sim_benches, suite_bench);
criterion_main!(benches);
