//! Suites: the declarative YAML a user writes, in two tiers (the ripgrep
//! LowArgs/HiArgs idea). `RawSuite` is exactly the YAML, parsed strictly
//! (unknown keys are errors with file:line:column); `Suite` is the resolved
//! form, with every agent built, every scenario source's parameters checked
//! and every table and gate validated against the agent names, before a
//! single episode runs.
//!
//! Composition (docs/scenarios.md, "Composing suites") happens here too,
//! because it is about suite files rather than scenes: `include:` entries
//! pull the sources of another suite file (cycles are errors), `kind: mix`
//! shares one `count` among weighted components (largest remainder),
//! `sweep:` expands a source over a grid or a seeded random sample of
//! parameter values, and `kind: mined` reads back the selection index that
//! `harness mine` writes and rebuilds exactly those scenes from the
//! recorded source.

use harness_core::rng::derive_rng;
use harness_core::sim::{MetricScope, OtherAgents, SimConfig};
use harness_core::{Agent, DEFAULT_ACTION_REPEAT};
use harness_learn::registry::{self, BuildContext, BuildError, BuildMode};
use harness_reports::{GateSpec, TableSpec};
use harness_scenarios::source::MAX_SOURCE_COUNT;
use harness_scenarios::source::field_of;
use harness_scenarios::{ScenarioSource, SourceContext, SourceError, build_source};
use rand::Rng;
use serde::Deserialize;
use serde_json::Value;
use serde_saphyr::Spanned;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// A position in a suite file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SourcePos {
    pub line: u64,
    pub column: u64,
}

/// Errors of reading and resolving a suite; all name the file, and the
/// line and column where the YAML says where.
#[derive(Debug, thiserror::Error)]
pub enum SuiteError {
    /// The I/O error is in the message, not a `source` (the CLI prints
    /// error chains, which would repeat it).
    #[error("{path}: cannot read: {message}")]
    Io { path: String, message: String },
    #[error("{path}:{line}:{column}: {message}")]
    At {
        path: String,
        line: u64,
        column: u64,
        message: String,
    },
    #[error("{path}: {message}")]
    Invalid { path: String, message: String },
}

/// The most episodes per (scene, agent) (`episodes:`).
pub const MAX_EPISODES: u32 = 1000;
/// The most (scene, agent, episode) units of one suite: its records are
/// held in memory (about 1 KB each) and written as one table.
pub const MAX_TOTAL_EPISODES: u64 = 2_000_000;
/// The deepest chain of `include:`s (a suite including one including ...).
pub const MAX_INCLUDE_DEPTH: usize = 16;
/// The most suite files one suite may read through `include:` in total: a
/// chain of files each including the next twice doubles at every level.
pub const MAX_INCLUDED_FILES: usize = 256;
/// The most scenario sources of one suite, after sweeps and includes.
pub const MAX_SOURCES: usize = 10_000;

/// Checks that `name` can be one path segment of an output path: not
/// empty, not `.` or `..`, no `/`, backslash or `:` (a drive on Windows)
/// and no control character. Suite names become `out/<name>`, source names
/// `mine`'s `<name>.json`; this keeps both inside their folder.
pub fn check_segment(name: &str) -> Result<(), SegmentError> {
    if name.trim().is_empty() {
        return Err(SegmentError::Empty);
    }
    if name == "." || name == ".." {
        return Err(SegmentError::Dots(name.to_string()));
    }
    if let Some(c) = name.chars().find(|c| matches!(c, '/' | '\\' | ':') || c.is_control()) {
        return Err(SegmentError::Separator(c));
    }
    if name.trim() != name {
        return Err(SegmentError::Whitespace);
    }
    Ok(())
}

/// Why a name cannot be one path segment (see `check_segment`); the
/// messages follow the key they are about ("`name` must not be empty").
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SegmentError {
    #[error("must not be empty")]
    Empty,
    #[error("`{0}` is not a file name")]
    Dots(String),
    #[error(
        "must be a single file name, without {} (it names a folder or file of the outputs)",
        separator_name(*.0)
    )]
    Separator(char),
    #[error("must not start or end with white space")]
    Whitespace,
}

fn separator_name(c: char) -> String {
    match c {
        '/' => "`/`".to_string(),
        '\\' => "a backslash".to_string(),
        ':' => "`:`".to_string(),
        other => format!("the control character {other:?}"),
    }
}

mod positions;
mod raw;
mod sweeps;

use positions::*;
pub use raw::*;
pub use sweeps::MAX_SWEEP_POINTS;
use sweeps::*;

pub use harness_scenarios::compose::largest_remainder;
use harness_scenarios::compose::{MinedSource, MixSource};

/// A resolved scenario source.
pub struct Source {
    pub name: String,
    pub kind: String,
    pub scenes: Box<dyn ScenarioSource>,
    /// The name of the entry it came from (a sweep's sources share it).
    pub entry: String,
    /// The swept values of this source, by parameter path (sweeps only).
    pub sweep: Option<BTreeMap<String, Value>>,
    /// How to rebuild it (`{kind, count, seed, params, suite_dir}`), what
    /// `harness mine` records so that `kind: mined` can regenerate scenes;
    /// null for mixes.
    pub spec: Value,
    /// The suite file and position of the entry it came from (for errors
    /// about it, such as a name used twice across included files).
    pub declared_in: String,
    pub declared_at: SourcePos,
}

impl Source {
    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn count(&self) -> u64 {
        self.scenes.len()
    }

    /// Scene `index` of this source (deterministic), tagged with the source name.
    pub fn scene(&self, index: u64) -> Result<harness_core::Scene, harness_scenarios::SourceError> {
        let mut s = self.scenes.scene(index)?;
        s.source = self.name.clone();
        Ok(s)
    }
}

/// A resolved agent: one training run of one report row (a row without
/// `replicates` is one agent with replicate 0).
pub struct SuiteAgent {
    /// The row's name (shared by the replicates of a row).
    pub name: String,
    pub kind: String,
    /// Position of the row in the suite's agent list.
    pub row: u32,
    /// Which training run of the row this is, and how many the row has.
    pub replicate: u32,
    pub replicates: u32,
    /// A learned agent's checkpoint (its learning curve sits beside it).
    pub checkpoint: Option<PathBuf>,
    pub agent: Box<dyn Agent>,
}

/// A suite ready to run.
pub struct Suite {
    pub name: String,
    pub description: Option<String>,
    pub path: PathBuf,
    pub seed: u64,
    pub episodes: u32,
    pub sim: SimConfig,
    pub sources: Vec<Source>,
    pub agents: Vec<SuiteAgent>,
    pub tables: Vec<TableSpec>,
    pub gates: Vec<GateSpec>,
    pub export_steps: bool,
    /// The suite file's text, for hashing and error positions.
    pub text: String,
    /// The text of every suite file pulled in by `include:`, in resolution
    /// order (part of the shard hash, so editing an included file between
    /// shards is caught at merge).
    pub included_texts: Vec<String>,
}

impl Suite {
    /// Total scenes over all sources.
    pub fn num_scenes(&self) -> u64 {
        self.sources.iter().map(|s| s.count()).sum()
    }

    /// The report rows' names, in order (one per row, however many
    /// replicates it has).
    pub fn agent_names(&self) -> Vec<String> {
        self.agents
            .iter()
            .filter(|a| a.replicate == 0)
            .map(|a| a.name.clone())
            .collect()
    }

    /// The agent of (row, replicate), by its position in `agents`.
    pub fn agent_position(&self, row: u32, replicate: u32) -> Option<usize> {
        self.agents
            .iter()
            .position(|a| a.row == row && a.replicate == replicate)
    }
}

impl SuiteAgent {
    /// A file-name stem unique within the suite: the row name, with
    /// `-r<k>` for replicate k > 0 (as `trace::record_stem` names records).
    pub fn file_stem(&self) -> String {
        run_stem(&self.name, self.replicate)
    }
}

/// The file-name stem of replicate `replicate` of row `name`: the name,
/// with `-r<k>` for k > 0.
pub fn run_stem(name: &str, replicate: u32) -> String {
    if replicate > 0 {
        format!("{name}-r{replicate}")
    } else {
        name.to_string()
    }
}

/// Options that override the suite file.
#[derive(Clone, Debug, Default)]
pub struct Overrides {
    pub seed: Option<u64>,
    /// Root folder for dataset sources (overrides their `data_root`).
    pub data_root: Option<PathBuf>,
    /// What learned agents do about their checkpoints: `Train` (load, or
    /// train what is missing: `harness run`, `harness train`), `Retrain`,
    /// `Check` (untrained weights for what is missing: `harness check`,
    /// the suite tests) or `Load` (a missing checkpoint is an error).
    pub mode: BuildMode,
}

/// Reads, parses and resolves a suite file.
pub fn load_suite(path: &Path, overrides: &Overrides) -> Result<Suite, SuiteError> {
    let text =
        harness_core::fsio::read_to_string_bounded(path, harness_core::fsio::MAX_TEXT_FILE_BYTES).map_err(|e| {
            SuiteError::Io {
                path: path.display().to_string(),
                message: e.to_string(),
            }
        })?;
    parse_suite(&text, path, overrides)
}

/// Parses and resolves suite text (`path` names it in errors).
pub fn parse_suite(text: &str, path: &Path, overrides: &Overrides) -> Result<Suite, SuiteError> {
    let p = path.display().to_string();
    let raw: RawSuite = serde_saphyr::from_str(text).map_err(|e| yaml_error(&p, &e))?;
    resolve(raw, text, path, overrides)
}

fn params_value(p: &Option<Spanned<serde_json::Value>>) -> serde_json::Value {
    p.as_ref().map_or(serde_json::Value::Null, |s| s.value.clone())
}

/// One agent build: a training run of a suite row.
struct Run<'a> {
    entry: &'a RawAgent,
    name: String,
    row: u32,
    replicate: u32,
    replicates: u32,
    params: Value,
}

/// How many training runs an agent entry asks for, and their named seeds.
struct ReplicatePlan {
    count: u32,
    seeds: Option<Vec<u64>>,
}

impl ReplicatePlan {
    /// True when the entry sets `replicates` or `seeds` (even to one run).
    fn replicated(&self) -> bool {
        self.count > 1 || self.seeds.is_some()
    }
}

/// Checks an entry's `replicates` / `seeds` (learned kinds only, 1..=64,
/// distinct seeds, as many seeds as replicates).
fn replicate_plan(a: &RawAgent, p: &str, text: &str) -> Result<ReplicatePlan, SuiteError> {
    let max = registry::MAX_REPLICATES;
    // Where the first of the two keys stands (an entry with neither is one run).
    let (key, line, column) = match (&a.replicates, &a.seeds) {
        (Some(r), _) => ("replicates", r.referenced.line(), r.referenced.column()),
        (None, Some(s)) => ("seeds", s.referenced.line(), s.referenced.column()),
        (None, None) => return Ok(ReplicatePlan { count: 1, seeds: None }),
    };
    if !registry::is_learned(&a.kind.value) {
        return Err(SuiteError::At {
            path: p.to_string(),
            line,
            column,
            message: format!(
                "`{key}` is for learned kinds ({}); `{}` does not train",
                registry::LEARNED_KINDS
                    .iter()
                    .map(|(k, _)| *k)
                    .collect::<Vec<_>>()
                    .join(", "),
                a.kind.value
            ),
        });
    }
    let count = match &a.replicates {
        Some(r) if !(1..=max as i64).contains(&r.value) => {
            return Err(at(
                p,
                text,
                r,
                format!("`replicates` must be in 1..={max}, got {}", r.value),
            ));
        }
        Some(r) => Some(r.value as u32),
        None => None,
    };
    let seeds = match &a.seeds {
        Some(s) => {
            if s.value.is_empty() || s.value.len() > max as usize {
                return Err(at(
                    p,
                    text,
                    s,
                    format!("`seeds` must list 1..={max} seeds, got {}", s.value.len()),
                ));
            }
            for (i, seed) in s.value.iter().enumerate() {
                if s.value[..i].contains(seed) {
                    return Err(at(
                        p,
                        text,
                        s,
                        format!("`seeds` lists {seed} twice: each replicate needs its own seed"),
                    ));
                }
            }
            if let (Some(n), Some(r)) = (count, &a.replicates)
                && n as usize != s.value.len()
            {
                return Err(at(
                    p,
                    text,
                    r,
                    format!("`replicates` is {n} but `seeds` lists {}", s.value.len()),
                ));
            }
            Some(s.value.clone())
        }
        None => None,
    };
    let count = count.unwrap_or_else(|| seeds.as_ref().map_or(1, |s| s.len() as u32));
    Ok(ReplicatePlan { count, seeds })
}

fn resolve(raw: RawSuite, text: &str, path: &Path, overrides: &Overrides) -> Result<Suite, SuiteError> {
    let p = path.display().to_string();
    let here = |span_line: u64, span_col: u64, message: String| SuiteError::At {
        path: p.clone(),
        line: span_line,
        column: span_col,
        message,
    };
    check_segment(&raw.name.value).map_err(|m| at(&p, text, &raw.name, format!("`name` {m}")))?;
    let episodes = raw.episodes.as_ref().map_or(1, |e| e.value);
    if let Some(e) = &raw.episodes
        && !(1..=MAX_EPISODES).contains(&e.value)
    {
        return Err(at(
            &p,
            text,
            e,
            format!("`episodes` must be in 1..={MAX_EPISODES}, got {}", e.value),
        ));
    }
    let action_repeat = raw
        .sim
        .action_repeat
        .as_ref()
        .map_or(DEFAULT_ACTION_REPEAT, |a| a.value);
    if let Some(a) = &raw.sim.action_repeat
        && !(1..=80).contains(&a.value)
    {
        return Err(at(
            &p,
            text,
            a,
            format!("`sim.action_repeat` must be in 1..=80, got {}", a.value),
        ));
    }
    if let OtherAgents::Idm(idm) = &raw.sim.other_agents {
        idm.validate().map_err(|m| {
            let (line, column) = find_key_after(text, "other_agents", 1).unwrap_or((1, 1));
            here(line, column, format!("`sim.other_agents.idm`: {m}"))
        })?;
    }
    let seed = overrides.seed.unwrap_or(raw.seed);
    if raw.scenarios.value.is_empty() {
        return Err(at(&p, text, &raw.scenarios, "`scenarios` lists no source".into()));
    }
    let file = FileCtx {
        path: p.clone(),
        text,
        dir: path.parent().map(Path::to_path_buf).unwrap_or_default(),
        seed,
    };
    let mut resolver = Resolver {
        overrides,
        stack: vec![canonical(path)],
        included: Vec::new(),
    };
    let mut sources = Vec::new();
    resolver.entries(&raw.scenarios.value, &file, &mut sources)?;
    let mut names: BTreeMap<&str, &Source> = BTreeMap::new();
    for src in &sources {
        if let Some(first) = names.insert(src.name(), src) {
            return Err(SuiteError::At {
                path: src.declared_in.clone(),
                line: src.declared_at.line,
                column: src.declared_at.column,
                message: format!(
                    "scenario source name `{}` is used twice (first at {}:{}:{}); set `name:`",
                    src.name, first.declared_in, first.declared_at.line, first.declared_at.column
                ),
            });
        }
    }
    if raw.agents.value.is_empty() {
        return Err(at(&p, text, &raw.agents, "`agents` lists no agent".into()));
    }
    let num_scenes: u64 = sources.iter().map(Source::count).sum();
    // Each agent entry's training runs, checked before anything is built.
    let mut runs = Vec::with_capacity(raw.agents.value.len());
    for a in &raw.agents.value {
        runs.push(replicate_plan(a, &p, text)?);
    }
    let num_runs: u64 = runs.iter().map(|r| r.count as u64).sum();
    let units = num_scenes
        .checked_mul(num_runs)
        .and_then(|u| u.checked_mul(episodes as u64));
    if units.is_none_or(|u| u > MAX_TOTAL_EPISODES) {
        let what = format!(
            "{num_scenes} scenes x {num_runs} agents (replicates counted) x {episodes} episode(s) is more than the {MAX_TOTAL_EPISODES} episodes a suite may run; \
             lower `count`, `episodes` or `replicates`, or split the suite"
        );
        return Err(match &raw.episodes {
            Some(e) if episodes > 1 => at(&p, text, e, what),
            _ => at(&p, text, &raw.scenarios, what),
        });
    }
    // Learned agents' training data paths resolve like sources' paths:
    // against this suite's folder, or the --data-root override.
    let build = BuildContext::new(
        file.dir.clone(),
        overrides.data_root.clone(),
        overrides.mode,
        Arc::new(crate::progress::Stderr::new()),
    );
    // Names first, in file order (their errors point at the file), then
    // every agent builds at once, one thread each: learned agents train or
    // load their checkpoints concurrently (SAC beside BC and then CIMRL;
    // the registry trains a shared checkpoint once), and each result is
    // the same bytes as a build on its own. Errors are reported for the
    // first failing agent in file order.
    let mut named = Vec::new();
    let mut agent_names = std::collections::BTreeSet::new();
    for a in &raw.agents.value {
        let name = a
            .name
            .as_ref()
            .map_or_else(|| a.kind.value.clone(), |n| n.value.clone());
        if let Some(n) = &a.name {
            check_segment(&n.value).map_err(|m| at(&p, text, n, format!("agent `name` {m}")))?;
        }
        if !agent_names.insert(name.clone()) {
            return Err(at(
                &p,
                text,
                &a.kind,
                format!("agent name `{name}` is used twice (set `name:`)"),
            ));
        }
        named.push((a, name));
    }
    // One build per training run: the row's params as written for a row
    // without replicates (the same checkpoint key as ever), else each
    // replicate's (its training seeds replaced, `replicate_params`).
    let mut builds = Vec::new();
    for (row, ((a, name), plan)) in named.iter().zip(&runs).enumerate() {
        for k in 0..plan.count {
            let params = if plan.replicated() {
                let own_seed = plan.seeds.as_ref().map(|s| s[k as usize]);
                registry::replicate_params(&a.kind.value, &params_value(&a.params), k, own_seed)
                    .map_err(|e| at(&p, text, &a.kind, e.to_string()))?
            } else {
                params_value(&a.params)
            };
            builds.push(Run {
                entry: a,
                name: name.clone(),
                row: row as u32,
                replicate: k,
                replicates: plan.count,
                params,
            });
        }
    }
    let build_one = |a: &RawAgent, name: &str, params: &Value| -> Result<Box<dyn Agent>, SuiteError> {
        // One registry for every kind; learned kinds may train or load a
        // checkpoint, as `overrides.mode` says. `kind: onnx` (harness-onnx)
        // sits above learn (it reuses learn's encoding), so it is built here
        // beside the registry rather than inside it.
        if a.kind.value == harness_onnx::KIND {
            return harness_onnx::build_onnx_agent(name, params, &file.dir)
                .map_err(|e| at(&p, text, &a.kind, e.to_string()));
        }
        registry::build_agent(&a.kind.value, name, params, &build).map_err(|e| match (&e, &a.params) {
            (BuildError::BadParams { message, .. }, Some(ps)) => {
                at_key(&p, text, ps, e.to_string(), param_field(message).as_deref())
            }
            (BuildError::Learn { source, .. }, Some(ps)) => {
                at_key(&p, text, ps, e.to_string(), field_of(&source.to_string()).as_deref())
            }
            (BuildError::UnknownKind { .. }, _) => at(&p, text, &a.kind, format!("{e}, {}", harness_onnx::KIND)),
            _ => at(&p, text, &a.kind, e.to_string()),
        })
    };
    // The cores are split between the learned builds, each training in a
    // rayon pool of its own: in one shared pool a trainer's small jobs
    // (SAC's update halves) queue behind another's large ones (CIMRL's
    // collection chunks), and pools of all the cores each oversubscribe
    // them: cold waymax runs took 94-116 s in one shared pool, 106 s with
    // two threads per build, 90-100 s with the cores split.
    let learned = builds
        .iter()
        .filter(|b| registry::is_learned(&b.entry.kind.value))
        .count();
    let threads_per_build = (rayon::current_num_threads() / learned.max(1)).max(1);
    let build_in_pool = |b: &Run| {
        if !registry::is_learned(&b.entry.kind.value) {
            return build_one(b.entry, &b.name, &b.params);
        }
        match rayon::ThreadPoolBuilder::new().num_threads(threads_per_build).build() {
            Ok(pool) => pool.install(|| build_one(b.entry, &b.name, &b.params)),
            Err(_) => build_one(b.entry, &b.name, &b.params),
        }
    };
    let agents = std::thread::scope(|scope| {
        let handles: Vec<_> = builds.iter().map(|b| scope.spawn(|| build_in_pool(b))).collect();
        // Joined in file order, so the first error is the file's first.
        handles
            .into_iter()
            .zip(&builds)
            .map(|(h, b)| {
                let agent = h.join().unwrap_or_else(|_| {
                    Err(at(
                        &p,
                        text,
                        &b.entry.kind,
                        format!(
                            "building agent `{}` failed unexpectedly (a panic); please report it",
                            b.name
                        ),
                    ))
                })?;
                Ok(SuiteAgent {
                    name: b.name.clone(),
                    kind: b.entry.kind.value.clone(),
                    row: b.row,
                    replicate: b.replicate,
                    replicates: b.replicates,
                    checkpoint: registry::agent_checkpoint(&b.entry.kind.value, &b.params, &build),
                    agent,
                })
            })
            .collect::<Result<Vec<_>, SuiteError>>()
    })?;
    let names: Vec<String> = named.iter().map(|(_, n)| n.clone()).collect();
    for t in &raw.tables {
        t.value.validate(&names).map_err(|e| {
            let m = e.to_string();
            at_key(&p, text, t, format!("table: {m}"), spec_field(&m, "metrics"))
        })?;
    }
    for (i, g) in raw.gates.iter().enumerate() {
        g.value.validate(&names).map_err(|e| {
            let m = e.to_string();
            at_key(&p, text, g, format!("gate: {m}"), spec_field(&m, "agent"))
        })?;
        let name = g.value.display_name();
        if raw.gates[..i].iter().any(|h| h.value.display_name() == name) {
            return Err(at(&p, text, g, format!("gate: two gates are named {name:?}")));
        }
        // A baseline that cannot be read is bad input (exit 2) found now,
        // not a failed gate (exit 1) after the whole run.
        if let harness_reports::GateCheck::Baseline { file: baseline, .. } = &g.value.check {
            let path = file.dir.join(baseline);
            harness_reports::load_summary_json(&path).map_err(|e| {
                at_key(
                    &p,
                    text,
                    g,
                    format!("gate {name:?}: `baseline_file`: {e}"),
                    Some("baseline_file"),
                )
            })?;
        }
    }
    Ok(Suite {
        name: raw.name.value,
        description: raw.description,
        path: path.to_path_buf(),
        seed,
        episodes,
        sim: SimConfig {
            action_repeat,
            other_agents: raw.sim.other_agents,
            metric_scope: MetricScope::Ego,
            record_steps: raw.output.steps,
        },
        sources,
        agents,
        tables: raw.tables.into_iter().map(|t| t.value).collect(),
        gates: raw.gates.into_iter().map(|g| g.value).collect(),
        export_steps: raw.output.steps,
        included_texts: resolver.included,
        text: text.to_string(),
    })
}

/// One suite file being resolved: its name in errors, its text (for key
/// positions), its folder (relative paths) and its seed.
struct FileCtx<'a> {
    path: String,
    text: &'a str,
    dir: PathBuf,
    seed: u64,
}

fn canonical(path: &Path) -> PathBuf {
    std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf())
}

/// Resolves scenario entries, following includes (`stack`: the files
/// being resolved, outermost first, to name cycles).
struct Resolver<'o> {
    overrides: &'o Overrides,
    stack: Vec<PathBuf>,
    included: Vec<String>,
}

fn pos_of<T>(span: &Spanned<T>) -> SourcePos {
    SourcePos {
        line: span.referenced.line(),
        column: span.referenced.column(),
    }
}

fn err_at<T>(file: &FileCtx, span: &Spanned<T>, message: String) -> SuiteError {
    at(&file.path, file.text, span, message)
}

/// `src`, after its build notices (`ScenarioSource::warnings`) went to
/// stderr the way the libraries' progress lines do.
fn shown(src: Box<dyn ScenarioSource>) -> Box<dyn ScenarioSource> {
    for w in src.warnings() {
        harness_learn::ProgressSink::line(&crate::progress::Stderr::new(), &w);
    }
    src
}

/// A build error of `build_source`, at the key or value it concerns.
fn build_error(file: &FileCtx, kind: &Spanned<String>, params: &Option<Spanned<Value>>, e: SourceError) -> SuiteError {
    let (p, text) = (&file.path, file.text);
    match (&e, params) {
        (SourceError::UnknownKind { .. }, _) => at(p, text, kind, format!("{e}, mix, mined")),
        (SourceError::BadParams { field: Some(f), .. }, _) if f == "count" => at(p, text, kind, e.to_string()),
        (SourceError::BadParams { field, .. }, Some(ps)) => at_key(p, text, ps, e.to_string(), field.as_deref()),
        _ => at(p, text, kind, e.to_string()),
    }
}

impl Resolver<'_> {
    fn ctx(&self, file: &FileCtx, seed: Option<u64>) -> SourceContext {
        SourceContext {
            seed: seed.unwrap_or(file.seed),
            suite_dir: file.dir.clone(),
            data_root: self.overrides.data_root.clone(),
        }
    }

    fn entries(
        &mut self,
        entries: &[Spanned<RawSource>],
        file: &FileCtx,
        out: &mut Vec<Source>,
    ) -> Result<(), SuiteError> {
        for e in entries {
            let s = &e.value;
            if let Some(inc) = &s.include {
                self.include(e, inc, file, out)?;
                continue;
            }
            let Some(kind) = &s.kind else {
                return Err(err_at(file, e, "a scenario entry needs `kind:` (or `include:`)".into()));
            };
            if let Some(x) = &s.sources {
                return Err(err_at(file, x, "`sources:` only applies to an `include:` entry".into()));
            }
            if let Some(w) = &s.weight {
                return Err(err_at(
                    file,
                    w,
                    "`weight:` only applies to a component in the `mix:` list of a `kind: mix`".into(),
                ));
            }
            if let Some(c) = &s.count
                && !(1..=MAX_SOURCE_COUNT).contains(&c.value)
            {
                return Err(err_at(
                    file,
                    c,
                    format!("`count` must be in 1..={MAX_SOURCE_COUNT}, got {}", c.value),
                ));
            }
            if let Some(n) = &s.name {
                check_segment(&n.value).map_err(|m| err_at(file, n, format!("source `name` {m}")))?;
            }
            match kind.value.as_str() {
                "mix" => out.push(self.mix(s, kind, file)?),
                _ => {
                    if let Some(m) = &s.mix {
                        return Err(err_at(file, m, "`mix:` needs `kind: mix`".into()));
                    }
                    self.source(s, kind, file, out)?;
                }
            }
        }
        Ok(())
    }

    /// A plain (or `mined`) source, expanded over its sweep.
    fn source(
        &mut self,
        s: &RawSource,
        kind: &Spanned<String>,
        file: &FileCtx,
        out: &mut Vec<Source>,
    ) -> Result<(), SuiteError> {
        let name = s.name.as_ref().map_or_else(|| kind.value.clone(), |n| n.value.clone());
        let declared_at = s.name.as_ref().map_or_else(|| pos_of(kind), pos_of);
        let ctx = self.ctx(file, s.seed);
        let params = params_value(&s.params);
        let variants = match &s.sweep {
            None => vec![(name.clone(), params, None)],
            Some(sw) => {
                let spec = parse_sweep(&sw.value).map_err(|m| err_at(file, sw, m))?;
                let points = sweep_points(&spec, ctx.seed, &name).map_err(|m| err_at(file, sw, m))?;
                let mut v = Vec::with_capacity(points.len());
                for point in points {
                    let ps = apply_point(&params, &point).map_err(|m| err_at(file, sw, m))?;
                    v.push((format!("{name}[{}]", point_label(&point)), ps, Some(point)));
                }
                v
            }
        };
        if out.len() + variants.len() > MAX_SOURCES {
            return Err(err_at(
                file,
                kind,
                format!("the suite expands into more than {MAX_SOURCES} scenario sources"),
            ));
        }
        for (vname, ps, point) in variants {
            let count = s.count.as_ref().map(|c| c.value);
            let scenes = if kind.value == "mined" {
                self.mined(count, &ps, &s.params, kind, file)?
            } else {
                shown(build_source(&kind.value, count, &ps, &ctx).map_err(|e| build_error(file, kind, &s.params, e))?)
            };
            let spec = if kind.value == "mined" {
                Value::Null
            } else {
                serde_json::json!({
                    "kind": kind.value,
                    "count": count,
                    "seed": ctx.seed,
                    "params": ps,
                    "suite_dir": canonical(&file.dir).display().to_string(),
                })
            };
            out.push(Source {
                name: vname,
                kind: kind.value.clone(),
                scenes,
                entry: name.clone(),
                sweep: point,
                spec,
                declared_in: file.path.clone(),
                declared_at: declared_at.clone(),
            });
        }
        Ok(())
    }

    /// `kind: mix`: weighted components sharing the mix's `count`.
    fn mix(&mut self, s: &RawSource, kind: &Spanned<String>, file: &FileCtx) -> Result<Source, SuiteError> {
        let name = s.name.as_ref().map_or_else(|| kind.value.clone(), |n| n.value.clone());
        let declared_at = s.name.as_ref().map_or_else(|| pos_of(kind), pos_of);
        let Some(list) = &s.mix else {
            return Err(err_at(
                file,
                kind,
                "a `kind: mix` needs a `mix:` list of weighted sources".into(),
            ));
        };
        let Some(total) = &s.count else {
            return Err(err_at(
                file,
                kind,
                "a `kind: mix` needs `count` (shared by its components)".into(),
            ));
        };
        if let Some(x) = &s.params {
            return Err(err_at(
                file,
                x,
                "a `kind: mix` takes no `params` (its components do)".into(),
            ));
        }
        if let Some(x) = &s.sweep {
            return Err(err_at(file, x, "a `kind: mix` cannot be swept".into()));
        }
        if list.value.is_empty() {
            return Err(err_at(file, list, "`mix:` lists no source".into()));
        }
        let mut weights = Vec::new();
        let mut names = BTreeSet::new();
        for c in &list.value {
            let cs = &c.value;
            let ck = cs
                .kind
                .as_ref()
                .ok_or_else(|| err_at(file, c, "a mix component needs `kind:`".into()))?;
            for (what, bad) in [
                ("include", cs.include.is_some()),
                ("sources", cs.sources.is_some()),
                ("mix", cs.mix.is_some() || ck.value == "mix"),
                ("sweep", cs.sweep.is_some()),
            ] {
                if bad {
                    return Err(err_at(file, ck, format!("a mix component cannot use `{what}`")));
                }
            }
            if let Some(cnt) = &cs.count {
                return Err(err_at(
                    file,
                    cnt,
                    "a mix component takes `weight:`, not `count` (the mix's `count` is shared)".into(),
                ));
            }
            let w = cs
                .weight
                .as_ref()
                .ok_or_else(|| err_at(file, ck, "a mix component needs `weight:`".into()))?;
            if !(w.value.is_finite() && w.value > 0.0) {
                return Err(err_at(file, w, format!("`weight` must be positive, got {}", w.value)));
            }
            if let Some(n) = &cs.name {
                check_segment(&n.value).map_err(|m| err_at(file, n, format!("mix component `name` {m}")))?;
            }
            let cname = cs.name.as_ref().map_or_else(|| ck.value.clone(), |n| n.value.clone());
            if !names.insert(cname.clone()) {
                return Err(err_at(
                    file,
                    ck,
                    format!("mix component name `{cname}` is used twice (set `name:`)"),
                ));
            }
            weights.push(w.value);
        }
        let alloc = largest_remainder(total.value, &weights);
        let mix_seed = s.seed.unwrap_or(file.seed);
        let mut parts = Vec::new();
        for (c, k) in list.value.iter().zip(alloc) {
            let cs = &c.value;
            let Some(ck) = &cs.kind else { continue };
            if k == 0 {
                continue;
            }
            let cname = cs.name.as_ref().map_or_else(|| ck.value.clone(), |n| n.value.clone());
            let ctx = self.ctx(file, Some(cs.seed.unwrap_or(mix_seed)));
            let ps = params_value(&cs.params);
            let src = if ck.value == "mined" {
                self.mined(Some(k), &ps, &cs.params, ck, file)?
            } else {
                shown(build_source(&ck.value, Some(k), &ps, &ctx).map_err(|e| build_error(file, ck, &cs.params, e))?)
            };
            if src.len() != k {
                return Err(err_at(
                    file,
                    ck,
                    format!("mix component `{cname}` has {} scenes, its share is {k}", src.len()),
                ));
            }
            parts.push((cname, src));
        }
        Ok(Source {
            name: name.clone(),
            kind: "mix".into(),
            scenes: Box::new(MixSource::new(parts)),
            entry: name,
            sweep: None,
            spec: Value::Null,
            declared_in: file.path.clone(),
            declared_at,
        })
    }

    /// `kind: mined`: `params: {index: path}` to a `harness mine` file.
    fn mined(
        &mut self,
        count: Option<u64>,
        params: &Value,
        raw_params: &Option<Spanned<Value>>,
        kind: &Spanned<String>,
        file: &FileCtx,
    ) -> Result<Box<dyn ScenarioSource>, SuiteError> {
        let at_params = |m: String, field: Option<&str>| match raw_params {
            Some(ps) => at_key(&file.path, file.text, ps, m, field),
            None => err_at(file, kind, m),
        };
        let map = params
            .as_object()
            .ok_or_else(|| at_params("a `kind: mined` source needs `params: {index: path}`".into(), None))?;
        if let Some(k) = map.keys().find(|k| *k != "index") {
            return Err(at_params(
                format!("unknown field `{k}`, expected `index`"),
                Some(k.as_str()),
            ));
        }
        let index = map.get("index").and_then(Value::as_str).ok_or_else(|| {
            at_params(
                "`index` must be the path of a `harness mine` file".into(),
                Some("index"),
            )
        })?;
        let path = file.dir.join(index);
        let bad = |m: String| at_params(format!("{}: {m}", path.display()), Some("index"));
        let text = harness_core::fsio::read_to_string_bounded(&path, harness_core::fsio::MAX_TEXT_FILE_BYTES)
            .map_err(|e| bad(format!("cannot read: {e}")))?;
        let doc: Value = serde_json::from_str(&text).map_err(|e| bad(format!("not JSON: {e}")))?;
        let spec = doc
            .get("spec")
            .filter(|s| s.is_object())
            .ok_or_else(|| bad("no `spec` to rebuild the mined source from (mined from a `mix` or `mined` source, or by an older `harness mine`)".into()))?;
        let skind = spec.get("kind").and_then(Value::as_str).unwrap_or_default();
        let scount = spec.get("count").and_then(Value::as_u64);
        let sseed = spec.get("seed").and_then(Value::as_u64).unwrap_or(0);
        let sparams = spec.get("params").cloned().unwrap_or(Value::Null);
        // Relative paths in the recorded params resolve where the mined
        // suite lived, when that folder is still there; else here.
        let suite_dir = spec
            .get("suite_dir")
            .and_then(Value::as_str)
            .map(PathBuf::from)
            .filter(|d| d.is_dir())
            .unwrap_or_else(|| file.dir.clone());
        let ctx = SourceContext {
            seed: sseed,
            suite_dir,
            data_root: self.overrides.data_root.clone(),
        };
        let base = shown(
            build_source(skind, scount, &sparams, &ctx)
                .map_err(|e| bad(format!("cannot rebuild the recorded `{skind}` source: {e}")))?,
        );
        let selected = doc
            .pointer("/selection/selected")
            .and_then(Value::as_array)
            .ok_or_else(|| bad("no `selection.selected` list".into()))?;
        let mut picks = Vec::with_capacity(selected.len());
        for (k, item) in selected.iter().enumerate() {
            let i = item
                .get("index")
                .and_then(Value::as_u64)
                .filter(|i| *i < base.len())
                .ok_or_else(|| {
                    bad(format!(
                        "selected entry {k} has no index within the {} scenes",
                        base.len()
                    ))
                })?;
            if let Some(first) = picks.iter().position(|(j, _)| *j == i) {
                return Err(bad(format!(
                    "selected entries {first} and {k} are both scene {i}: a mined index selects each scene once"
                )));
            }
            picks.push((i, item.get("score").and_then(Value::as_f64)));
        }
        if picks.is_empty() {
            return Err(bad("`selection.selected` is empty: the index selects no scene".into()));
        }
        if let Some(c) = count {
            picks.truncate(c as usize);
        }
        // The recorded ids prove the rebuilt scenes are the mined ones.
        if let Some(ids) = doc.get("scene_ids").and_then(Value::as_array) {
            for (k, (i, _)) in picks.iter().enumerate() {
                let want = ids.get(k).and_then(Value::as_str).unwrap_or_default();
                let got = base.scene(*i).map_err(|e| bad(e.to_string()))?.id;
                if got != want {
                    return Err(bad(format!(
                        "scene {k} was `{want}` when mined but the source now gives `{got}` (generator or data changed): mine again"
                    )));
                }
            }
        }
        Ok(Box::new(MinedSource::new(base, picks)))
    }

    /// `include:` another suite file's sources (optionally only `sources:`).
    fn include(
        &mut self,
        e: &Spanned<RawSource>,
        inc: &Spanned<String>,
        file: &FileCtx,
        out: &mut Vec<Source>,
    ) -> Result<(), SuiteError> {
        let s = &e.value;
        let extra = [
            ("kind", s.kind.is_some()),
            ("name", s.name.is_some()),
            ("count", s.count.is_some()),
            ("seed", s.seed.is_some()),
            ("params", s.params.is_some()),
            ("sweep", s.sweep.is_some()),
            ("mix", s.mix.is_some()),
            ("weight", s.weight.is_some()),
        ];
        if let Some((k, _)) = extra.iter().find(|x| x.1) {
            return Err(at_key(
                &file.path,
                file.text,
                e,
                format!("an `include:` entry takes only `sources:`, not `{k}`"),
                Some(k),
            ));
        }
        let target = file.dir.join(&inc.value);
        let canon = canonical(&target);
        if let Some(first) = self.stack.iter().position(|p| *p == canon) {
            let chain: Vec<String> = self.stack[first..]
                .iter()
                .chain(std::iter::once(&canon))
                .map(|p| p.display().to_string())
                .collect();
            return Err(err_at(file, inc, format!("include cycle: {}", chain.join(" -> "))));
        }
        // Bounded work from a small input: a chain of files each including
        // the next twice reads 2^depth files without these limits.
        if self.stack.len() > MAX_INCLUDE_DEPTH {
            return Err(err_at(
                file,
                inc,
                format!("includes nest more than {MAX_INCLUDE_DEPTH} files deep"),
            ));
        }
        if self.included.len() >= MAX_INCLUDED_FILES {
            return Err(err_at(
                file,
                inc,
                format!("the suite reads more than {MAX_INCLUDED_FILES} included suite files"),
            ));
        }
        let text = harness_core::fsio::read_to_string_bounded(&target, harness_core::fsio::MAX_TEXT_FILE_BYTES)
            .map_err(|err| {
                err_at(
                    file,
                    inc,
                    format!("cannot read included suite {}: {err}", target.display()),
                )
            })?;
        let tp = target.display().to_string();
        let raw: RawSourceFile = serde_saphyr::from_str(&text).map_err(|err| yaml_error(&tp, &err))?;
        self.included.push(text.clone());
        let inner = FileCtx {
            path: tp,
            text: &text,
            dir: target.parent().map(Path::to_path_buf).unwrap_or_default(),
            seed: self.overrides.seed.unwrap_or(raw.seed),
        };
        self.stack.push(canon);
        let mut got = Vec::new();
        let r = self.entries(&raw.scenarios, &inner, &mut got);
        self.stack.pop();
        r?;
        match &s.sources {
            None => out.extend(got),
            Some(want) => {
                let have: BTreeSet<&str> = got.iter().map(|x| x.entry.as_str()).collect();
                if let Some(missing) = want.value.iter().find(|w| !have.contains(w.as_str())) {
                    let have: Vec<&str> = have.into_iter().collect();
                    return Err(err_at(
                        file,
                        want,
                        format!("{} has no source `{missing}` (it has: {})", inc.value, have.join(", ")),
                    ));
                }
                out.extend(got.into_iter().filter(|x| want.value.contains(&x.entry)));
            }
        }
        Ok(())
    }
}
