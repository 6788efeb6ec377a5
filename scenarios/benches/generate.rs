//! Throughput of the procedural corpus: scenes generated per second on one
//! core with the default parameters (the target is >= 1000 scenes/s).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use harness_scenarios::{ProceduralParams, generate_scene};
use std::hint::black_box;

fn bench_generate(c: &mut Criterion) {
    let params = ProceduralParams::default();
    const BATCH: u64 = 100;
    let mut group = c.benchmark_group("procedural");
    group.throughput(Throughput::Elements(BATCH));
    let mut next = 0u64;
    group.bench_function("generate_scene_default_x100", |b| {
        b.iter(|| {
            for _ in 0..BATCH {
                black_box(generate_scene(&params, 7, next));
                next += 1;
            }
        })
    });
    group.finish();
}

criterion_group!(benches, bench_generate);
criterion_main!(benches);
