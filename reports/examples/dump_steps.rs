//! Prints the per-step records of one episode of a run's output folder
//! (development aid): `cargo run --release -p harness-reports --example
//! dump_steps -- OUT_DIR SCENARIO_ID`.
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let dir = std::path::Path::new(&args[1]);
    let recs =
        harness_reports::records_from_parquet(&dir.join("episodes.parquet"), Some(&dir.join("steps.parquet"))).unwrap();
    for r in recs.iter().filter(|r| r.scenario_id == args[2]) {
        println!("{} {}", r.agent, r.scenario_id);
        for s in &r.steps {
            let v = s.vx.hypot(s.vy);
            println!(
                "{:3} v={v:5.2} a={:6.2} k={:7.4} div={:6.2} edge={:6.2} off={}",
                s.step,
                s.accel,
                s.curvature,
                s.log_divergence.unwrap_or(f64::NAN),
                s.edge_distance.unwrap_or(f64::NAN),
                s.offroad
            );
        }
    }
}
