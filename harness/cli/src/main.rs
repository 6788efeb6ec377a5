//! The `harness` command line: run a suite (whole or one shard), merge
//! shards, check a suite without running it, list the agents, train CIMRL
//! across processes (`learn` + `collect`). Exit codes mean something: 0
//! ok, 1 a gate failed, 2 an error (bad suite, bad input, I/O).

use anyhow::Result;
use clap::{Args, Parser, Subcommand};
use harness::output::{Visuals, write_run};
use harness::shard::{Shard, check_merge_target, merge_shards, shard_from_env, wait_for_manifests, write_shard_with};
use harness::{BuildMode, Overrides, RunOptions, RunOutputs, load_suite, run_suite, write_outputs};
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
        /// Worker threads (0 = all cores; at most 256). Results do not depend on it.
        #[arg(long, default_value_t = 0, value_parser = parse_threads)]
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
        /// Write an MCAP recording (Foxglove; `harness replay`) of every
        /// episode or of the failed ones (collision, offroad, stuck) under
        /// <out>/recordings/<agent>/.
        #[arg(long, value_enum)]
        record: Option<harness::trace::RecordMode>,
        /// Render each agent's worst episodes as <out>/thumbnails/*.png, add a
        /// "Worst episodes" section to report.md and write report.html.
        #[arg(long)]
        thumbnails: bool,
    },
    /// Re-run an episode from its MCAP recording alone (scene + executed
    /// actions) and check that it reproduces the recorded metrics.
    Replay { recording: PathBuf },
    /// Draw a bird's-eye view PNG of a suite's scene or episode, or of a recording.
    Render {
        /// A suite YAML, or an episode recording (.mcap).
        input: PathBuf,
        /// Scene id or suite-wide index (suites only).
        #[arg(long)]
        scene: Option<String>,
        /// Draw this agent's episode (default: the scene alone, as logged).
        #[arg(long)]
        agent: Option<String>,
        #[arg(long, default_value_t = 0)]
        episode: u32,
        /// Scene step of the boxes (default: the last step, or the current
        /// index for a scene alone).
        #[arg(long)]
        step: Option<usize>,
        /// Picture side in pixels.
        #[arg(long, default_value_t = 800)]
        size: u32,
        /// Centre the view on the ego at the step, this many metres each way
        /// (default: frame the whole ego trail and its log).
        #[arg(long)]
        focus: Option<f64>,
        #[arg(short = 'o', long = "output")]
        output: PathBuf,
        #[command(flatten)]
        data: DataRoot,
    },
    /// Store a suite's scenes as an MCAP corpus (one JSON scene per message
    /// on /harness/scene), readable by the `mcap` scenario source.
    ExportMcap {
        suite: PathBuf,
        out: PathBuf,
        #[command(flatten)]
        data: DataRoot,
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
    /// Actor of a distributed CIMRL training: collect this shard's episodes
    /// of an iteration with published weights (docs/sharding.md).
    Collect {
        suite: PathBuf,
        /// The suite's `cimrl` agent (its name, or `cimrl`).
        #[arg(long)]
        agent: String,
        /// The shared folder: episodes-it<I>-shard<K>-of-<N>.bin go here (and
        /// weights-it<I>.bpk are read from here by default).
        #[arg(long)]
        out: PathBuf,
        /// The iteration to collect (without --follow).
        #[arg(long, required_unless_present = "follow", conflicts_with = "follow")]
        iteration: Option<usize>,
        /// Weights to collect with (default: <out>/weights-it<I>.bpk).
        #[arg(long, conflicts_with = "follow")]
        weights: Option<PathBuf>,
        /// This actor's shard K/N (default: from JOB_COMPLETION_INDEX +
        /// HARNESS_SHARD_COUNT or SLURM_ARRAY_TASK_ID/COUNT/MIN).
        #[arg(long)]
        shard: Option<Shard>,
        /// Keep collecting: every time the learner publishes weights in
        /// <out>, collect that iteration, until it writes <out>/done.
        #[arg(long)]
        follow: bool,
        /// With --follow, give up after this many seconds without new weights.
        #[arg(long, default_value_t = 3600)]
        wait: u64,
        #[command(flatten)]
        data: DataRoot,
    },
    /// Learner of a distributed CIMRL training: publish weights, ingest the
    /// actors' episode shards, update; writes the agent's checkpoint.
    Learn {
        suite: PathBuf,
        /// The suite's `cimrl` agent (its name, or `cimrl`).
        #[arg(long)]
        agent: String,
        /// The folder shared with the actors.
        #[arg(long)]
        dir: PathBuf,
        /// Number of actors N (their shards 0..N-1).
        #[arg(long, env = "HARNESS_SHARD_COUNT")]
        shards: u32,
        /// Seconds to wait for one iteration's shards before failing.
        #[arg(long, default_value_t = 3600)]
        wait: u64,
        /// Keep the episode shard files (default: removed once ingested).
        #[arg(long)]
        keep_episodes: bool,
        #[command(flatten)]
        data: DataRoot,
    },
    /// Train (or load from the checkpoint cache) every learned agent of a
    /// suite and print their validation metrics; `run` trains what is
    /// missing the same way first.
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

/// `--threads N`: a number within `harness::runner::MAX_THREADS`.
fn parse_threads(v: &str) -> Result<usize, String> {
    let max = harness::runner::MAX_THREADS;
    let n: u64 = v
        .trim()
        .parse()
        .map_err(|_| format!("`{v}` is not a whole number of threads"))?;
    if n > max as u64 {
        return Err(format!("{n} threads: at most {max} (0 = all cores)"));
    }
    Ok(n as usize)
}

/// Says what the recordings of a run or shard came to.
fn print_recordings(r: Option<&harness::trace::RecordSummary>, out_dir: &std::path::Path) {
    if let Some(r) = r {
        eprintln!(
            "{} recording(s), {} KB under {}",
            r.files,
            r.bytes / 1024,
            out_dir.join("recordings").display()
        );
    }
}

fn is_mcap(p: &std::path::Path) -> bool {
    p.extension().is_some_and(|e| e.eq_ignore_ascii_case("mcap"))
}

fn real_main() -> Result<ExitCode> {
    let cli = Cli::parse();
    match cli.command {
        Command::Replay { recording } => {
            let rec = harness_viz::read_recording(&recording)?;
            let replayed = rec.replay(&recording)?;
            let m = &replayed.meta.metrics;
            println!(
                "{}: {} on {} episode {}: {} steps, collision {}, offroad {}, log ADE {}, progress ratio {}",
                recording.display(),
                rec.meta.agent,
                rec.meta.scenario_id,
                rec.meta.episode,
                m.num_steps,
                m.collision,
                m.offroad,
                m.log_ade.map_or("-".into(), |x| format!("{x:.4}")),
                m.progress_ratio.map_or("-".into(), |x| format!("{x:.4}")),
            );
            if *m == rec.meta.metrics {
                println!("metrics reproduced exactly");
                Ok(ExitCode::SUCCESS)
            } else {
                println!("MISMATCH: recorded {:?}\nreplayed {:?}", rec.meta.metrics, m);
                Ok(ExitCode::from(1))
            }
        }
        Command::Render {
            input,
            scene,
            agent,
            episode,
            step,
            size,
            focus,
            output,
            data,
        } => {
            let opts = harness_viz::RenderOptions {
                width: size,
                height: size,
                step,
                focus,
            };
            let started = Instant::now();
            if is_mcap(&input) {
                let rec = harness_viz::read_recording(&input)?;
                let trace = rec.replay(&input)?;
                harness_viz::render_png(&trace.scene, Some(&trace), &opts, &output)?;
            } else {
                let s = load_suite(&input, &data.overrides())?;
                let scene_arg = scene.ok_or_else(|| anyhow::anyhow!("render of a suite needs --scene ID_OR_INDEX"))?;
                let k = harness::trace::find_scene(&s, &scene_arg)?;
                match agent {
                    Some(name) => {
                        let a = harness::trace::find_agent(&s, &name)?;
                        let trace = harness::trace::trace_episode(&s, k, a, episode)?;
                        harness_viz::render_png(&trace.scene, Some(&trace), &opts, &output)?;
                    }
                    None => {
                        let sc = harness::trace::suite_scene(&s, k)?;
                        harness_viz::render_png(&sc, None, &opts, &output)?;
                    }
                }
            }
            eprintln!(
                "{} ({} bytes) in {:.3} s",
                output.display(),
                std::fs::metadata(&output).map(|m| m.len()).unwrap_or(0),
                started.elapsed().as_secs_f64()
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::ExportMcap { suite, out, data } => {
            let s = load_suite(&suite, &data.overrides())?;
            let mut scenes = Vec::new();
            for k in 0..s.num_scenes() as u32 {
                scenes.push(harness::trace::suite_scene(&s, k)?);
            }
            let bytes = harness_scenarios::mcap_corpus::write_corpus(&scenes, &out)?;
            println!("{}: {} scenes, {} KB", out.display(), scenes.len(), bytes / 1024);
            Ok(ExitCode::SUCCESS)
        }
        Command::Agents => {
            for k in harness_learn::registry::kinds() {
                println!("{:<20} {}", k.kind, k.summary);
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Collect {
            suite,
            agent,
            out,
            iteration,
            weights,
            shard,
            follow,
            wait,
            data,
        } => {
            let ctx = harness::collect::build_context(&suite, data.data_root);
            let params = harness::collect::cimrl_params(&suite, &agent, &ctx)?;
            let shard = match shard {
                Some(sh) => sh,
                None => shard_from_env(|k| std::env::var(k).ok())?.ok_or_else(|| {
                    anyhow::anyhow!("collect needs --shard K/N (or a batch engine's shard variables)")
                })?,
            };
            let print = |c: &harness::collect::Collected| {
                eprintln!(
                    "collect it {} shard {}/{}: {} episodes, {} KB in {:.2} s{} -> {}",
                    c.iteration,
                    shard.index,
                    shard.count,
                    c.episodes,
                    c.bytes / 1024,
                    c.secs,
                    if c.reused { " (already there)" } else { "" },
                    c.path.display()
                )
            };
            if follow {
                let started = Instant::now();
                let done = harness::collect::follow(
                    &params.train,
                    &ctx,
                    &out,
                    shard,
                    std::time::Duration::from_secs(wait),
                    print,
                )?;
                eprintln!(
                    "collect shard {}/{}: {} iteration(s) in {:.2} s; the learner is done",
                    shard.index,
                    shard.count,
                    done.len(),
                    started.elapsed().as_secs_f64()
                );
            } else {
                let it = iteration.ok_or_else(|| anyhow::anyhow!("collect needs --iteration I or --follow"))?;
                let w = weights.unwrap_or_else(|| out.join(harness::collect::weights_file_name(it)));
                let c = harness::collect::collect_shard(&params.train, &ctx, it, &w, shard, &out)?;
                print(&c);
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Learn {
            suite,
            agent,
            dir,
            shards,
            wait,
            keep_episodes,
            data,
        } => {
            let ctx = harness::collect::build_context(&suite, data.data_root);
            let params = harness::collect::cimrl_params(&suite, &agent, &ctx)?;
            let started = Instant::now();
            let total = params.train.iterations;
            let learned = harness::collect::learn(
                &params,
                &ctx,
                &dir,
                shards,
                std::time::Duration::from_secs(wait),
                keep_episodes,
                |r, waited, bytes| {
                    eprintln!(
                        "learn iteration {}/{total}: {shards} shard(s), {} KB, waited {waited:.2} s; {}",
                        r.iteration,
                        bytes / 1024,
                        harness_learn::rl::cimrl::train::progress_message(r)
                    )
                },
            )?;
            let t = &learned.trained;
            println!(
                "learned {} in {:.1} s ({} env steps, {} updates, {:.1} s waiting for {} KB of shards{})",
                learned.checkpoint.display(),
                started.elapsed().as_secs_f64(),
                t.env_steps,
                t.updates,
                learned.wait_secs,
                learned.shard_bytes / 1024,
                t.resumed_from
                    .map_or(String::new(), |i| format!("; resumed at iteration {i}"))
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Train { suite, retrain, data } => {
            let started = Instant::now();
            let overrides = Overrides {
                mode: if retrain { BuildMode::Retrain } else { BuildMode::Train },
                ..data.overrides()
            };
            let s = load_suite(&suite, &overrides)?;
            let learned = s
                .agents
                .iter()
                .filter(|a| harness_learn::registry::is_learned(&a.kind))
                .count();
            println!(
                "{}: {learned} learned agent(s) ready in {:.1} s",
                suite.display(),
                started.elapsed().as_secs_f64()
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Check { suite, data } => {
            let overrides = Overrides {
                mode: BuildMode::Check,
                ..data.overrides()
            };
            let s = load_suite(&suite, &overrides)?;
            let rows = s.agent_names().len();
            let agents = if rows == s.agents.len() {
                format!("{rows} agents")
            } else {
                format!("{rows} agents, {} runs with replicates", s.agents.len())
            };
            println!(
                "{}: ok ({} scenes from {} source(s), {agents}, {} tables, {} gates)",
                suite.display(),
                s.num_scenes(),
                s.sources.len(),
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
            // Source names become file names: one safe path segment each
            // (a swept value may bring a `/`), before anything is scored.
            for src in &s.sources {
                harness::suite::check_segment(&src.name).map_err(|m| {
                    anyhow::anyhow!(
                        "source name `{}` cannot name the mined index under {}: {m}",
                        src.name,
                        out_dir.display()
                    )
                })?;
            }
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
                    // How to rebuild the mined source: `kind: mined` reads it back.
                    "spec": src.spec,
                });
                let path = out_dir.join(format!("{}.json", src.name));
                harness_core::fsio::write_atomic(&path, (serde_json::to_string_pretty(&doc)? + "\n").as_bytes())
                    .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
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
            check_merge_target(&out, &shards)?;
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
            record,
            thumbnails,
        } => {
            let mut s = load_suite(
                &suite,
                &Overrides {
                    seed,
                    data_root: data.data_root,
                    mode: BuildMode::Train,
                },
            )?;
            if steps {
                s.export_steps = true;
                s.sim.record_steps = true;
            }
            if record.is_some() || thumbnails {
                // Before the run, not after it: colliding file names.
                harness::trace::check_agent_file_names(&s)?;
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
                    cancel: None,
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
                let (m, recordings) = write_shard_with(&s, sh, &records, &out_dir, record)?;
                print_recordings(recordings.as_ref(), &out_dir);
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
            let outputs = write_run(&s, &records, &out_dir, Visuals { record, thumbnails })?;
            eprintln!(
                "{} episodes in {:.2} s ({threads} threads); outputs in {}",
                records.len(),
                elapsed.as_secs_f64(),
                out_dir.display()
            );
            print_recordings(outputs.recordings.as_ref(), &out_dir);
            if thumbnails {
                eprintln!(
                    "worst-episode thumbnails: see {}",
                    out_dir.join("report.html").display()
                );
            }
            Ok(report(&outputs))
        }
    }
}
