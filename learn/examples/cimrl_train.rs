//! Trains one CIMRL configuration from a JSON file (or the default) with a
//! progress bar and prints the learning curve and throughput: the tool
//! behind the training figures in the closing notes.
//!
//! `cargo run --release -p harness-learn --example cimrl_train -- [config.json]`

use harness_learn::rl::cimrl::{CimrlConfig, train};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let cfg: CimrlConfig = match std::env::args().nth(1) {
        Some(p) => serde_json::from_str(&std::fs::read_to_string(p)?)?,
        None => CimrlConfig::default(),
    };
    let started = std::time::Instant::now();
    let priors = harness_learn::cimrl_priors(&cfg)?;
    drop(priors);
    eprintln!("bc prior ready after {:.1} s", started.elapsed().as_secs_f64());
    let t = std::time::Instant::now();
    let trained = train::train(
        &cfg,
        &|| harness_learn::cimrl_priors(&cfg).expect("loaded above"),
        None,
        Some(&harness_learn::progress::BarsOnly),
        None,
    )?;
    print!("{}", trained.curve.csv());
    println!(
        "cimrl: {:.1} s, {} env steps ({:.0}/s collecting), {} updates ({:.1}/s)",
        t.elapsed().as_secs_f64(),
        trained.env_steps,
        trained.env_steps_per_second,
        trained.updates,
        trained.updates_per_second
    );
    let scenes = cfg.scene_set()?.eval_scenes();
    let bc = harness_learn::bc_model(&cfg.bc)?;
    let bc_agent = harness_learn::bc::BcAgent::new(
        "bc",
        harness_learn::bc::BcGenerator::new("bc", bc, cfg.bc.train.model.clone()),
        harness_learn::bc::ModeChoice::Highest,
    );
    let e = train::evaluate(
        &bc_agent as &dyn harness_core::Agent,
        &scenes,
        Default::default(),
        cfg.seed,
    )?;
    println!(
        "bc-highest on the same held-out scenes: collision {:.3} offroad {:.3} progress {:.3} log ADE {:.2} m",
        e.collision, e.offroad, e.progress, e.log_ade
    );
    Ok(())
}
