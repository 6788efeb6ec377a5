//! Scenario sources: what a suite's `scenarios:` entry resolves to. A
//! source is a deterministic, indexable list of scenes (the procedural
//! generator, and later dataset readers, cut-in injection and mined
//! sets). Every kind registers in `build_source`, which checks its
//! parameters before anything runs; `scene(i)` is then pure.

use crate::params::ProceduralParams;
use harness_core::Scene;
use std::path::PathBuf;

/// Why a source could not be built or a scene not produced.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    #[error("unknown scenario kind `{kind}`; known kinds: {known}")]
    UnknownKind { kind: String, known: String },
    /// Bad parameters; `field` names the offending key when known.
    #[error("{message}")]
    BadParams { field: Option<String>, message: String },
    #[error("{path}: {message}")]
    Data { path: String, message: String },
}

/// What a source may need from its suite.
#[derive(Clone, Debug, Default)]
pub struct SourceContext {
    /// The seed of the source (its own `seed:` or the suite seed).
    pub seed: u64,
    /// The folder of the suite file (relative paths resolve against it).
    pub suite_dir: PathBuf,
    /// Override of dataset roots (CLI flag or environment variable).
    pub data_root: Option<PathBuf>,
}

/// A deterministic list of scenes.
pub trait ScenarioSource: Send + Sync {
    /// Number of scenes.
    fn len(&self) -> u64;

    fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Scene `index` (< len), the same every call.
    fn scene(&self, index: u64) -> Result<Scene, SourceError>;

    /// Notices about how the source was built that are not errors (files
    /// skipped as unsupported), one line each; the caller shows them (the
    /// CLI on stderr), libraries never print.
    fn warnings(&self) -> Vec<String> {
        Vec::new()
    }
}

/// The procedural generator as a source.
pub struct ProceduralSource {
    pub params: ProceduralParams,
    pub seed: u64,
    pub count: u64,
}

impl ScenarioSource for ProceduralSource {
    fn len(&self) -> u64 {
        self.count
    }

    fn scene(&self, index: u64) -> Result<Scene, SourceError> {
        Ok(crate::generate_scene(&self.params, self.seed, index))
    }
}

/// The kinds `build_source` knows, in a fixed order.
pub const SOURCE_KINDS: &[&str] = &["procedural", "log_replay", "cut_in", "event", "long_tail", "mcap"];

/// Splits serde's "unknown field `x`" into the field name, for positions.
pub fn field_of(message: &str) -> Option<String> {
    message
        .strip_prefix("unknown field `")
        .and_then(|r| r.split('`').next())
        .map(str::to_string)
}

fn parse<T: serde::de::DeserializeOwned + Default>(params: &serde_json::Value) -> Result<T, SourceError> {
    if params.is_null() {
        return Ok(T::default());
    }
    serde_json::from_value(params.clone()).map_err(|e| {
        let message = e.to_string();
        SourceError::BadParams {
            field: field_of(&message),
            message,
        }
    })
}

/// The most scenes one source may have (`count`, also a family's base):
/// a run holds an index entry per scene and a record per episode.
pub const MAX_SOURCE_COUNT: u64 = 1_000_000;

/// Builds the source of `kind` with its `count` (scenes; for dataset kinds
/// a limit) and kind-specific `params`.
pub fn build_source(
    kind: &str,
    count: Option<u64>,
    params: &serde_json::Value,
    ctx: &SourceContext,
) -> Result<Box<dyn ScenarioSource>, SourceError> {
    if let Some(c) = count
        && c > MAX_SOURCE_COUNT
    {
        return Err(SourceError::BadParams {
            field: Some("count".into()),
            message: format!("`count` {c} is more than the {MAX_SOURCE_COUNT} scenes a source may have"),
        });
    }
    match kind {
        "procedural" => {
            let params: ProceduralParams = parse(params)?;
            params.validate().map_err(|e| SourceError::BadParams {
                field: None,
                message: e.to_string(),
            })?;
            let count = count.ok_or_else(|| SourceError::BadParams {
                field: Some("count".into()),
                message: "a procedural source needs `count`".into(),
            })?;
            Ok(Box::new(ProceduralSource {
                params,
                seed: ctx.seed,
                count,
            }))
        }
        "log_replay" => Ok(Box::new(crate::readers::log_replay::build(count, params, ctx)?)),
        "cut_in" => crate::families::cut_in::build(count, params, ctx),
        "event" => crate::families::event::build(count, params, ctx),
        "long_tail" => crate::mining::build(count, params, ctx),
        "mcap" => crate::mcap_corpus::build(count, params, ctx),
        other => Err(SourceError::UnknownKind {
            kind: other.to_string(),
            known: SOURCE_KINDS.join(", "),
        }),
    }
}
