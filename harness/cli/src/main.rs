//! The `harness` command line: run a suite, check one without running it,
//! list the agents. Exit codes mean something: 0 ok, 1 a gate failed,
//! 2 an error (bad suite, bad input, I/O).

use anyhow::Result;
use clap::{Parser, Subcommand};
use harness::{Overrides, RunOptions, load_suite, run_suite, write_outputs};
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

#[derive(Subcommand)]
enum Command {
    /// Run a suite: every agent on every scene, then reports and gates.
    Run {
        /// The suite YAML file.
        suite: PathBuf,
        /// Worker threads (0 = all cores). Results do not depend on it.
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Output folder (default: out/<suite name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Override the suite seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Root folder of dataset sources (overrides their data_root).
        #[arg(long, env = "HARNESS_DATA_ROOT")]
        data_root: Option<PathBuf>,
        /// Also export per-step ego states (steps.parquet).
        #[arg(long)]
        steps: bool,
        /// No progress bar.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Parse and resolve a suite without running it.
    Check {
        suite: PathBuf,
        /// Root folder of dataset sources (overrides their data_root).
        #[arg(long, env = "HARNESS_DATA_ROOT")]
        data_root: Option<PathBuf>,
    },
    /// List the agent kinds a suite can use.
    Agents,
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

fn real_main() -> Result<ExitCode> {
    let cli = Cli::parse();
    match cli.command {
        Command::Agents => {
            for k in harness_agents::registry() {
                println!("{:<20} {}", k.kind, k.summary);
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Check { suite, data_root } => {
            let s = load_suite(
                &suite,
                &Overrides {
                    data_root,
                    ..Overrides::default()
                },
            )?;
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
        Command::Run {
            suite,
            threads,
            out,
            seed,
            data_root,
            steps,
            quiet,
        } => {
            let mut s = load_suite(&suite, &Overrides { seed, data_root })?;
            if steps {
                s.export_steps = true;
                s.sim.record_steps = true;
            }
            let out_dir = out.unwrap_or_else(|| PathBuf::from("out").join(&s.name));
            let started = Instant::now();
            let records = run_suite(
                &s,
                &RunOptions {
                    threads,
                    progress: !quiet,
                },
            )?;
            let elapsed = started.elapsed();
            let outputs = write_outputs(&s, &records, &out_dir)?;
            println!("{}", outputs.terminal);
            for g in &outputs.gates {
                println!("{} {}", if g.passed { "PASS" } else { "FAIL" }, g.message);
            }
            eprintln!(
                "{} episodes in {:.2} s ({} threads); outputs in {}",
                records.len(),
                elapsed.as_secs_f64(),
                if threads == 0 {
                    rayon::current_num_threads()
                } else {
                    threads
                },
                out_dir.display()
            );
            if outputs.gates.iter().all(|g| g.passed) {
                Ok(ExitCode::SUCCESS)
            } else {
                Ok(ExitCode::from(1))
            }
        }
    }
}
