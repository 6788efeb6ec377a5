//! Trains one SAC configuration from a JSON file (or the default) cold,
//! with a progress bar, and prints the learning curve, the wall time and
//! the throughput: the tool behind the SAC budget figures (the default
//! config must fit the waymax suite's time budget).
//!
//! `cargo run --release -p harness-learn --example sac_train -- [config.json]`

use harness_learn::rl::sac::{SacConfig, train};

/// Progress lines to stderr, as the CLI shows them.
struct Stderr;

impl harness_learn::ProgressSink for Stderr {
    fn line(&self, line: &str) {
        eprintln!("{line}");
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let cfg: SacConfig = match std::env::args().nth(1) {
        Some(p) => serde_json::from_str(&std::fs::read_to_string(p)?)?,
        None => SacConfig::default(),
    };
    let t = std::time::Instant::now();
    let trained = train::train(&cfg, None, Some(&Stderr), None)?;
    print!("{}", trained.curve.csv());
    println!(
        "sac: {:.1} s, {} env steps ({:.0}/s collecting), {} updates ({:.1}/s)",
        t.elapsed().as_secs_f64(),
        trained.env_steps,
        trained.env_steps_per_second,
        trained.updates,
        trained.updates_per_second
    );
    Ok(())
}
