//! Times road-edge queries on the benchmark scene (development aid).
use harness_core::roadgraph::RoadEdgeIndex;
use harness_core::synthetic::benchmark_scene;
use std::time::Instant;
fn main() {
    let s = benchmark_scene();
    let idx = RoadEdgeIndex::new(&s.map);
    let n = 1_000_000;
    let t = Instant::now();
    let mut acc = 0.0;
    for k in 0..n {
        let x = (k % 500) as f64 + 0.37;
        let y = ((k * 7) % 29) as f64 - 1.0;
        acc += idx.signed_distance([x, y]).unwrap();
    }
    let dt = t.elapsed().as_secs_f64();
    println!("{} queries: {:.1} ns/query ({acc})", n, dt / n as f64 * 1e9);
}
