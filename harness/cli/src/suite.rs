//! Suites: the declarative YAML a user writes, in two tiers (the ripgrep
//! LowArgs/HiArgs idea). `RawSuite` is exactly the YAML, parsed strictly
//! (unknown keys are errors with file:line:column); `Suite` is the resolved
//! form, with every agent built, every scenario source's parameters checked
//! and every table and gate validated against the agent names, before a
//! single episode runs.

use harness_core::sim::{MetricScope, OtherAgents, SimConfig};
use harness_core::{Agent, DEFAULT_ACTION_REPEAT};
use harness_reports::{GateSpec, TableSpec};
use harness_scenarios::source::field_of;
use harness_scenarios::{ScenarioSource, SourceContext, SourceError, build_source};
use serde::Deserialize;
use serde_saphyr::Spanned;
use std::path::{Path, PathBuf};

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
    #[error("{path}: cannot read: {source}")]
    Io { path: String, source: std::io::Error },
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

fn default_episodes() -> u32 {
    1
}

/// The suite as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSuite {
    /// Suite name (output folder, report titles).
    pub name: String,
    #[serde(default)]
    pub description: Option<String>,
    /// Root seed every RNG stream of the run derives from.
    #[serde(default)]
    pub seed: u64,
    /// Episodes per (scene, agent); more than 1 only matters for stochastic agents.
    #[serde(default = "default_episodes")]
    pub episodes: u32,
    #[serde(default)]
    pub sim: RawSim,
    pub scenarios: Vec<RawSource>,
    pub agents: Vec<RawAgent>,
    #[serde(default)]
    pub tables: Vec<TableSpec>,
    #[serde(default)]
    pub gates: Vec<GateSpec>,
    #[serde(default)]
    pub output: RawOutput,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawSim {
    /// Steps between decisions (5 = 2 Hz decisions).
    pub action_repeat: usize,
    /// `log_playback` (default) or `{idm: {...}}` for reactive objects.
    pub other_agents: OtherAgents,
}

impl Default for RawSim {
    fn default() -> Self {
        Self {
            action_repeat: DEFAULT_ACTION_REPEAT,
            other_agents: OtherAgents::LogPlayback,
        }
    }
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawOutput {
    /// Also write steps.parquet with the ego state of every simulated step.
    pub steps: bool,
}

/// One scenario source as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSource {
    /// Source name (reports break results down by it); defaults to the kind.
    #[serde(default)]
    pub name: Option<String>,
    /// Source kind (`procedural`; see `harness_scenarios::source::SOURCE_KINDS`).
    pub kind: Spanned<String>,
    /// Number of scenes (for dataset kinds: at most this many).
    #[serde(default)]
    pub count: Option<Spanned<u64>>,
    /// Seed of the source; defaults to the suite seed.
    #[serde(default)]
    pub seed: Option<u64>,
    /// Kind-specific parameters.
    #[serde(default)]
    pub params: Option<Spanned<serde_json::Value>>,
    /// A grid sweep: parameter path (dots into `params`, e.g. `initial_gap`
    /// or `base.params.lanes`) -> values. The source expands into one source
    /// per combination, named `name[path=value,...]`, so reports break the
    /// results down per value.
    #[serde(default)]
    pub sweep: Option<Spanned<std::collections::BTreeMap<String, Vec<serde_json::Value>>>>,
}

/// Every combination of a grid sweep, as (label, params with the values set).
fn expand_sweep(
    params: &serde_json::Value,
    grid: &std::collections::BTreeMap<String, Vec<serde_json::Value>>,
) -> Result<Vec<(String, serde_json::Value)>, String> {
    let mut out = vec![(Vec::<String>::new(), params.clone())];
    for (path, values) in grid {
        if values.is_empty() {
            return Err(format!("sweep `{path}` lists no value"));
        }
        let mut next = Vec::with_capacity(out.len() * values.len());
        for (labels, p) in &out {
            for v in values {
                let mut p = if p.is_null() { serde_json::json!({}) } else { p.clone() };
                let mut node = &mut p;
                let keys: Vec<&str> = path.split('.').collect();
                for (i, key) in keys.iter().enumerate() {
                    let map = node
                        .as_object_mut()
                        .ok_or_else(|| format!("sweep `{path}`: `{key}` is not inside a mapping"))?;
                    if i + 1 == keys.len() {
                        map.insert(key.to_string(), v.clone());
                        break;
                    }
                    node = map.entry(key.to_string()).or_insert_with(|| serde_json::json!({}));
                }
                let shown = match v {
                    serde_json::Value::String(s) => s.clone(),
                    other => other.to_string(),
                };
                let mut labels = labels.clone();
                labels.push(format!("{path}={shown}"));
                next.push((labels, p));
            }
        }
        out = next;
    }
    Ok(out.into_iter().map(|(l, p)| (l.join(","), p)).collect())
}

/// One agent as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawAgent {
    /// Row name in reports; defaults to the kind. Unique within the suite.
    #[serde(default)]
    pub name: Option<String>,
    /// Registry kind (`harness agents` lists them).
    pub kind: Spanned<String>,
    #[serde(default)]
    pub params: Option<Spanned<serde_json::Value>>,
}

/// A resolved scenario source.
pub struct Source {
    pub name: String,
    pub kind: String,
    pub scenes: Box<dyn ScenarioSource>,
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

/// A resolved agent.
pub struct SuiteAgent {
    pub name: String,
    pub kind: String,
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
}

impl Suite {
    /// Total scenes over all sources.
    pub fn num_scenes(&self) -> u64 {
        self.sources.iter().map(|s| s.count()).sum()
    }

    pub fn agent_names(&self) -> Vec<String> {
        self.agents.iter().map(|a| a.name.clone()).collect()
    }
}

/// Options that override the suite file.
#[derive(Clone, Debug, Default)]
pub struct Overrides {
    pub seed: Option<u64>,
    /// Root folder for dataset sources (overrides their `data_root`).
    pub data_root: Option<PathBuf>,
}

/// Reads, parses and resolves a suite file.
pub fn load_suite(path: &Path, overrides: &Overrides) -> Result<Suite, SuiteError> {
    let text = std::fs::read_to_string(path).map_err(|source| SuiteError::Io {
        path: path.display().to_string(),
        source,
    })?;
    parse_suite(&text, path, overrides)
}

/// Parses and resolves suite text (`path` names it in errors).
pub fn parse_suite(text: &str, path: &Path, overrides: &Overrides) -> Result<Suite, SuiteError> {
    let p = path.display().to_string();
    let raw: RawSuite = serde_saphyr::from_str(text).map_err(|e| yaml_error(&p, &e))?;
    resolve(raw, text, path, overrides)
}

fn yaml_error(path: &str, e: &serde_saphyr::Error) -> SuiteError {
    let message = e.without_snippet().to_string();
    // The message may already carry "line N column M"; keep it whole.
    match e.location() {
        Some(loc) => SuiteError::At {
            path: path.to_string(),
            line: loc.line(),
            column: loc.column(),
            message,
        },
        None => SuiteError::Invalid {
            path: path.to_string(),
            message,
        },
    }
}

/// Error at a spanned value; for serde "unknown field `x`" messages inside a
/// params mapping, point at the key itself when it can be found.
fn at<T>(path: &str, text: &str, span: &Spanned<T>, message: String) -> SuiteError {
    let field = field_of(&message);
    at_key(path, text, span, message, field.as_deref())
}

/// Error at a spanned value, moved onto the key `field` when it can be
/// found at or after the value's line.
fn at_key<T>(path: &str, text: &str, span: &Spanned<T>, message: String, field: Option<&str>) -> SuiteError {
    let (line, column) = field
        .and_then(|f| find_key_after(text, f, span.referenced.line()))
        .unwrap_or((span.referenced.line(), span.referenced.column()));
    SuiteError::At {
        path: path.to_string(),
        line,
        column,
        message,
    }
}

fn find_key_after(text: &str, key: &str, from_line: u64) -> Option<(u64, u64)> {
    for (i, l) in text.lines().enumerate().skip(from_line.saturating_sub(1) as usize) {
        for pat in [format!("{key}:"), format!("\"{key}\":")] {
            if let Some(c) = l.find(&pat) {
                let before = &l[..c];
                if before
                    .chars()
                    .last()
                    .is_none_or(|ch| !ch.is_alphanumeric() && ch != '_')
                {
                    return Some((i as u64 + 1, c as u64 + 1));
                }
            }
        }
    }
    None
}

fn params_value(p: &Option<Spanned<serde_json::Value>>) -> serde_json::Value {
    p.as_ref().map_or(serde_json::Value::Null, |s| s.value.clone())
}

fn resolve(raw: RawSuite, text: &str, path: &Path, overrides: &Overrides) -> Result<Suite, SuiteError> {
    let p = path.display().to_string();
    let invalid = |message: String| SuiteError::Invalid {
        path: p.clone(),
        message,
    };
    if raw.name.trim().is_empty() {
        return Err(invalid("`name` must not be empty".into()));
    }
    if raw.episodes == 0 {
        return Err(invalid("`episodes` must be at least 1".into()));
    }
    if raw.sim.action_repeat == 0 || raw.sim.action_repeat > 80 {
        return Err(invalid(format!(
            "`sim.action_repeat` must be in 1..=80, got {}",
            raw.sim.action_repeat
        )));
    }
    let seed = overrides.seed.unwrap_or(raw.seed);
    if raw.scenarios.is_empty() {
        return Err(invalid("`scenarios` lists no source".into()));
    }
    let suite_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let mut sources = Vec::new();
    for s in &raw.scenarios {
        let name = s.name.clone().unwrap_or_else(|| s.kind.value.clone());
        if let Some(c) = &s.count
            && c.value == 0
        {
            return Err(at(&p, text, c, "`count` must be at least 1".into()));
        }
        let ctx = SourceContext {
            seed: s.seed.unwrap_or(seed),
            suite_dir: suite_dir.clone(),
            data_root: overrides.data_root.clone(),
        };
        let variants = match &s.sweep {
            None => vec![(name.clone(), params_value(&s.params))],
            Some(grid) => expand_sweep(&params_value(&s.params), &grid.value)
                .map_err(|m| at(&p, text, grid, m))?
                .into_iter()
                .map(|(label, params)| (format!("{name}[{label}]"), params))
                .collect(),
        };
        for (name, params) in variants {
            let scenes =
                build_source(&s.kind.value, s.count.as_ref().map(|c| c.value), &params, &ctx).map_err(|e| {
                    match (&e, &s.params) {
                        (SourceError::UnknownKind { .. }, _) => at(&p, text, &s.kind, e.to_string()),
                        (SourceError::BadParams { field: Some(f), .. }, _) if f == "count" => {
                            at(&p, text, &s.kind, e.to_string())
                        }
                        (SourceError::BadParams { field, .. }, Some(ps)) => {
                            at_key(&p, text, ps, e.to_string(), field.as_deref())
                        }
                        _ => at(&p, text, &s.kind, e.to_string()),
                    }
                })?;
            sources.push(Source {
                name,
                kind: s.kind.value.clone(),
                scenes,
            });
        }
    }
    let mut names = std::collections::BTreeSet::new();
    if sources.iter().any(|s| !names.insert(s.name().to_string())) {
        return Err(invalid("scenario source names must be unique (set `name:`)".into()));
    }
    if raw.agents.is_empty() {
        return Err(invalid("`agents` lists no agent".into()));
    }
    let mut agents = Vec::new();
    let mut agent_names = std::collections::BTreeSet::new();
    for a in &raw.agents {
        let name = a.name.clone().unwrap_or_else(|| a.kind.value.clone());
        if !agent_names.insert(name.clone()) {
            return Err(at(
                &p,
                text,
                &a.kind,
                format!("agent name `{name}` is used twice (set `name:`)"),
            ));
        }
        // Learned kinds (harness-learn; may train or load a checkpoint) first,
        // then the non-learned registry, whose error lists its kinds.
        let learned =
            harness_learn::build_agent(&a.kind.value, &name, &params_value(&a.params)).map_err(|message| {
                let e = format!("bad params for agent kind `{}`: {message}", a.kind.value);
                match &a.params {
                    Some(ps) => at_key(&p, text, ps, e, field_of(&message).as_deref()),
                    None => at(&p, text, &a.kind, e),
                }
            })?;
        let agent = match learned {
            Some(agent) => agent,
            None => {
                harness_agents::build_agent(&a.kind.value, &name, &params_value(&a.params)).map_err(|e| {
                    match (&e, &a.params) {
                        (harness_agents::RegistryError::BadParams { message, .. }, Some(ps)) => {
                            at_key(&p, text, ps, e.to_string(), field_of(message).as_deref())
                        }
                        // The registry lists its own kinds; add the learned ones.
                        (harness_agents::RegistryError::UnknownKind { .. }, _) => {
                            let learned: Vec<&str> = harness_learn::KINDS.iter().map(|(k, _)| *k).collect();
                            at(&p, text, &a.kind, format!("{e}, {}", learned.join(", ")))
                        }
                        _ => at(&p, text, &a.kind, e.to_string()),
                    }
                })?
            }
        };
        agents.push(SuiteAgent {
            name,
            kind: a.kind.value.clone(),
            agent,
        });
    }
    let names: Vec<String> = agents.iter().map(|a| a.name.clone()).collect();
    for t in &raw.tables {
        t.validate(&names).map_err(|e| invalid(format!("table: {e}")))?;
    }
    for g in &raw.gates {
        g.validate(&names).map_err(|e| invalid(format!("gate: {e}")))?;
    }
    Ok(Suite {
        name: raw.name,
        description: raw.description,
        path: path.to_path_buf(),
        seed,
        episodes: raw.episodes,
        sim: SimConfig {
            action_repeat: raw.sim.action_repeat,
            other_agents: raw.sim.other_agents,
            metric_scope: MetricScope::Ego,
            record_steps: raw.output.steps,
        },
        sources,
        agents,
        tables: raw.tables,
        gates: raw.gates,
        export_steps: raw.output.steps,
        text: text.to_string(),
    })
}
