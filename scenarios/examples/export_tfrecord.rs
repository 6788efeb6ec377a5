//! Writes the scenes of a scenario source to one WOMD Scenario TFRecord
//! file, then streams the file back and reports its size and read speed:
//! the way to turn procedural (or replayed, or derived) scenes into the
//! format WOMD tools read, and a throughput check of the reader.
//!
//! ```sh
//! cargo run --release -p harness-scenarios --example export_tfrecord -- \
//!     OUT.tfrecord [KIND] [COUNT] [PARAMS_JSON] [SEED]
//! # e.g. 200 procedural scenes:
//! cargo run --release -p harness-scenarios --example export_tfrecord -- /tmp/p.tfrecord procedural 200
//! # the real WOMD JSON samples (relative paths resolve against the current folder):
//! cargo run --release -p harness-scenarios --example export_tfrecord -- /tmp/w.tfrecord log_replay 0 \
//!     '{"format": "womd_json", "data_root": "../shared/data/womd-json"}'
//! ```
//!
//! KIND defaults to `procedural`, COUNT to 100 (0: the source's own
//! length), PARAMS_JSON to none, SEED to 42.

use harness_scenarios::readers::womd_tfrecord::{ScenarioReader, write_file};
use harness_scenarios::{SourceContext, build_source};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("export_tfrecord: {e}");
            ExitCode::from(2)
        }
    }
}

fn run() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(out) = args.first().map(PathBuf::from) else {
        return Err("usage: export_tfrecord OUT.tfrecord [KIND] [COUNT] [PARAMS_JSON] [SEED]".into());
    };
    let kind = args.get(1).map_or("procedural", String::as_str);
    let count: u64 = match args.get(2) {
        Some(c) => c.parse().map_err(|_| format!("COUNT `{c}` is not a number"))?,
        None => 100,
    };
    let params: serde_json::Value = match args.get(3) {
        Some(p) => serde_json::from_str(p).map_err(|e| format!("PARAMS_JSON: {e}"))?,
        None => serde_json::Value::Null,
    };
    let seed: u64 = match args.get(4) {
        Some(s) => s.parse().map_err(|_| format!("SEED `{s}` is not a number"))?,
        None => 42,
    };
    let ctx = SourceContext {
        seed,
        suite_dir: PathBuf::from("."),
        data_root: None,
    };
    let source = build_source(kind, (count > 0).then_some(count), &params, &ctx).map_err(|e| e.to_string())?;
    let scenes = (0..source.len())
        .map(|i| source.scene(i).map_err(|e| e.to_string()))
        .collect::<Result<Vec<_>, _>>()?;
    let start = Instant::now();
    let bytes = write_file(&out, &scenes).map_err(|e| e.to_string())?;
    let write_s = start.elapsed().as_secs_f64();
    let start = Instant::now();
    let mut read = 0usize;
    for entry in ScenarioReader::open(&out, true).map_err(|e| e.to_string())? {
        entry.map_err(|e| e.to_string())?;
        read += 1;
    }
    let read_s = start.elapsed().as_secs_f64();
    println!(
        "{}: {} scenes, {bytes} bytes ({:.0} KB/scene); written in {write_s:.3} s, streamed back in {read_s:.3} s \
         ({:.0} scenes/s, {:.0} MB/s)",
        out.display(),
        scenes.len(),
        bytes as f64 / scenes.len().max(1) as f64 / 1e3,
        read as f64 / read_s,
        bytes as f64 / read_s / 1e6
    );
    Ok(())
}
