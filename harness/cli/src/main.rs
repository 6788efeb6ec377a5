//! The `harness` command line: run a suite (whole or one shard), merge
//! shards, check a suite without running it, list the agents. Exit codes
//! mean something: 0 ok, 1 a gate failed, 2 an error (bad suite, bad
//! input, I/O).

use anyhow::Result;
use clap::{Args, Parser, Subcommand};
use harness::shard::{Shard, merge_shards, shard_from_env, wait_for_manifests, write_shard};
use harness::{Overrides, RunOptions, RunOutputs, load_suite, run_suite, write_outputs};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

#[derive(Parser)]
#[command(
    name = "harness",
    version,
    about = "Closed-loop benchmark and training harness for driving planners"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Where dataset sources find their files.
#[derive(Args)]
struct DataRoot {
    /// Root folder of dataset sources (overrides their data_root).
    #[arg(long = "data-root", env = "HARNESS_DATA_ROOT")]
    data_root: Option<PathBuf>,
}

impl DataRoot {
    fn overrides(self) -> Overrides {
        Overrides {
            data_root: self.data_root,
            ..Overrides::default()
        }
    }
}

#[derive(Subcommand)]
enum Command {
    /// Run a suite: every agent on every scene, then reports and gates.
    Run {
        /// The suite YAML file.
        suite: PathBuf,
        /// Worker threads (0 = all cores). Results do not depend on it.
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Output folder (default: out/<suite name>, or out/<suite name>/shard-K-of-N).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Override the suite seed.
        #[arg(long)]
        seed: Option<u64>,
        #[command(flatten)]
        data: DataRoot,
        /// Run one shard K/N of the work and write episodes + manifest only
        /// (`harness merge` makes the reports). Without it, the shard comes
        /// from JOB_COMPLETION_INDEX + HARNESS_SHARD_COUNT (Kubernetes) or
        /// SLURM_ARRAY_TASK_ID/COUNT/MIN (Slurm) when those are set.
        #[arg(long)]
        shard: Option<Shard>,
        /// Also export per-step ego states (steps.parquet).
        #[arg(long)]
        steps: bool,
        /// No progress bar.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Merge shard folders into the reports of the whole run.
    Merge {
        /// Output folder of the merged reports.
        out: PathBuf,
        /// Every shard's output folder.
        #[arg(required = true)]
        shards: Vec<PathBuf>,
        #[command(flatten)]
        data: DataRoot,
        /// Wait up to this many seconds for shards still running (polls for
        /// their manifests), instead of failing at once.
        #[arg(long, default_value_t = 0)]
        wait: u64,
    },
    /// Score every scene of a suite's sources by long-tail difficulty (see
    /// docs/scenarios.md) and write the selected index, with each scene's
    /// scores, as <out>/<source>.json.
    Mine {
        suite: PathBuf,
        /// Keep this many scenes per source.
        #[arg(long, conflicts_with = "top_percent")]
        top_k: Option<u64>,
        /// Keep this percentage of each source's scenes.
        #[arg(long)]
        top_percent: Option<f64>,
        /// Output folder (default: out/<suite name>/mined).
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        data: DataRoot,
    },
    /// Parse and resolve a suite without running it.
    Check {
        suite: PathBuf,
        #[command(flatten)]
        data: DataRoot,
    },
    /// List the agent kinds a suite can use.
    Agents,
    /// Train (or load from the checkpoint cache) every learned agent of a
    /// suite and print their validation metrics; `run` does the same first.
    Train {
        suite: PathBuf,
        /// Train even when a cached checkpoint exists.
        #[arg(long)]
        retrain: bool,
        #[command(flatten)]
        data: DataRoot,
    },
}

fn main() -> ExitCode {
    match real_main() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

/// Prints the tables and gates; exit 1 when a gate failed.
fn report(outputs: &RunOutputs) -> ExitCode {
    println!("{}", outputs.terminal);
    for g in &outputs.gates {
        println!("{} {}", if g.passed { "PASS" } else { "FAIL" }, g.message);
    }
    if outputs.gates.iter().all(|g| g.passed) {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    }
}

fn real_main() -> Result<ExitCode> {
    let cli = Cli::parse();
    match cli.command {
        Command::Agents => {
            for k in harness_agents::registry() {
                println!("{:<20} {}", k.kind, k.summary);
            }
            for (kind, summary) in harness_learn::KINDS {
                println!("{kind:<20} {summary}");
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Train { suite, retrain, data } => {
            harness_learn::set_force_retrain(retrain);
            let started = Instant::now();
            let s = load_suite(&suite, &data.overrides())?;
            let learned = s
                .agents
                .iter()
                .filter(|a| harness_learn::KINDS.iter().any(|(k, _)| *k == a.kind))
                .count();
            println!(
                "{}: {learned} learned agent(s) ready in {:.1} s",
                suite.display(),
                started.elapsed().as_secs_f64()
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Check { suite, data } => {
            let s = load_suite(&suite, &data.overrides())?;
            println!(
                "{}: ok ({} scenes from {} source(s), {} agents, {} tables, {} gates)",
                suite.display(),
                s.num_scenes(),
                s.sources.len(),
                s.agents.len(),
                s.tables.len(),
                s.gates.len()
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Mine {
            suite,
            top_k,
            top_percent,
            out,
            data,
        } => {
            let s = load_suite(&suite, &data.overrides())?;
            let config = harness_scenarios::mining::MineConfig {
                top_k,
                top_percent,
                seed: s.seed,
                ..Default::default()
            };
            config.validate()?;
            let out_dir = out.unwrap_or_else(|| PathBuf::from("out").join(&s.name).join("mined"));
            std::fs::create_dir_all(&out_dir)?;
            for src in &s.sources {
                let all = harness_scenarios::mining::score_corpus(src.scenes.as_ref())?;
                if all.is_empty() {
                    println!("{}: no scenes", src.name);
                    continue;
                }
                let mut sorted: Vec<f64> = all.iter().map(|x| x.score).collect();
                sorted.sort_by(f64::total_cmp);
                let q = |p: f64| sorted[((sorted.len() - 1) as f64 * p).round() as usize];
                let selected = harness_scenarios::mining::mine(src.scenes.as_ref(), &config)?;
                let ids = selected
                    .iter()
                    .map(|(i, _)| src.scene(*i).map(|sc| sc.id))
                    .collect::<Result<Vec<_>, _>>()?;
                let doc = serde_json::json!({
                    "suite": s.name,
                    "source": src.name,
                    "candidates": all.len(),
                    "kept": selected.len(),
                    "scene_ids": ids,
                    "selection": harness_scenarios::mining::selection_json(&selected),
                });
                let path = out_dir.join(format!("{}.json", src.name));
                std::fs::write(&path, serde_json::to_string_pretty(&doc)? + "\n")?;
                println!(
                    "{}: {} candidates, score min {:.3} q1 {:.3} median {:.3} q3 {:.3} max {:.3}; kept {} -> {}",
                    src.name,
                    all.len(),
                    q(0.0),
                    q(0.25),
                    q(0.5),
                    q(0.75),
                    q(1.0),
                    selected.len(),
                    path.display()
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Merge {
            out,
            shards,
            data,
            wait,
        } => {
            if wait > 0 {
                wait_for_manifests(&shards, std::time::Duration::from_secs(wait))?;
            }
            let merged = merge_shards(&shards, &data.overrides())?;
            let outputs = write_outputs(&merged.suite, &merged.records, &out)?;
            eprintln!(
                "merged {} shards, {} episodes; outputs in {}",
                shards.len(),
                merged.records.len(),
                out.display()
            );
            Ok(report(&outputs))
        }
        Command::Run {
            suite,
            threads,
            out,
            seed,
            data,
            shard,
            steps,
            quiet,
        } => {
            let mut s = load_suite(
                &suite,
                &Overrides {
                    seed,
                    data_root: data.data_root,
                },
            )?;
            if steps {
                s.export_steps = true;
                s.sim.record_steps = true;
            }
            let shard = match shard {
                Some(sh) => Some(sh),
                None => shard_from_env(|k| std::env::var(k).ok())?,
            };
            let default_out = PathBuf::from("out").join(&s.name);
            let started = Instant::now();
            let records = run_suite(
                &s,
                &RunOptions {
                    threads,
                    progress: !quiet,
                    shard,
                },
            )?;
            let elapsed = started.elapsed();
            let threads = if threads == 0 {
                rayon::current_num_threads()
            } else {
                threads
            };
            if let Some(sh) = shard {
                let out_dir = out.unwrap_or_else(|| default_out.join(format!("shard-{}-of-{}", sh.index, sh.count)));
                let m = write_shard(&s, sh, &records, &out_dir)?;
                eprintln!(
                    "shard {}/{}: {} of {} episodes in {:.2} s ({threads} threads); outputs in {}",
                    sh.index,
                    sh.count,
                    m.episodes,
                    m.total_episodes,
                    elapsed.as_secs_f64(),
                    out_dir.display()
                );
                return Ok(ExitCode::SUCCESS);
            }
            let out_dir = out.unwrap_or(default_out);
            let outputs = write_outputs(&s, &records, &out_dir)?;
            eprintln!(
                "{} episodes in {:.2} s ({threads} threads); outputs in {}",
                records.len(),
                elapsed.as_secs_f64(),
                out_dir.display()
            );
            Ok(report(&outputs))
        }
    }
}
