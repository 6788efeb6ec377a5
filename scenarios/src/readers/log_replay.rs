//! The `kind: log_replay` scenario source: recorded scenes from a folder of
//! log files (WOMD JSON, CommonRoad XML, WOMD Scenario TFRecord or WOMD
//! tf.Example TFRecord, the input Waymax reads). At build
//! time it lists the selected files (sorted relative paths, so the scene
//! order never depends on the file system), reads each once to find its ego
//! candidates under the suite's `ego:` rule, and keeps only that index;
//! `scene(i)` reads the file again (a few recently read files are cached)
//! and makes the scene for its ego. A TFRecord file holds many scenes: the
//! first pass streams its records one at a time and keeps each record's
//! byte offset, and `scene(i)` seeks to that one record, so neither pass
//! holds a whole file. Parameters (strict):
//!
//! ```yaml
//! kind: log_replay
//! count: 20                   # optional, acts as `limit`
//! params:
//!   format: womd_json         # or commonroad, womd_tfrecord, womd_tf_example
//!   data_root: ../../shared/data/womd-json   # relative to the suite file
//!   files: [tfrecord-*]       # optional: names, folders, `*`/`?` patterns
//!   ego: sdc                  # sdc | every_vehicle | {object_id: 17}
//!   min_length: 81            # unbroken valid ego steps from the current index on
//!   object_types: [vehicle]   # ego types for every_vehicle
//!   limit: 100
//! ```
//!
//! A CLI `--data-root` (`SourceContext::data_root`) replaces `data_root`:
//! when the folder has a subfolder named after the format's usual folder
//! (`womd-json`, `commonroad`, `womd-tfrecord`, and WOMD's own `tf_example`
//! for `womd_tf_example`) that subfolder is used, so one flag pointing at a
//! copy of `shared/data`, or at WOMD's `uncompressed/` folder, serves every
//! real-data suite.

use super::{ReadError, Recording, commonroad, womd_json, womd_tf_example, womd_tfrecord};
use crate::source::{ScenarioSource, SourceContext, SourceError, field_of};
use harness_core::{ObjectType, Scene};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// Log file formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LogFormat {
    WomdJson,
    Commonroad,
    /// WOMD `Scenario` protos in TFRecord files, many scenes a file.
    WomdTfrecord,
    /// WOMD `tf.Example` protos in TFRecord files (Waymax's input).
    WomdTfExample,
}

impl LogFormat {
    /// The files of this format, for messages.
    fn file_kind(self) -> &'static str {
        match self {
            LogFormat::WomdJson => ".json",
            LogFormat::Commonroad => ".xml",
            LogFormat::WomdTfrecord | LogFormat::WomdTfExample => ".tfrecord (or .tfrecord-NNNNN-of-NNNNN)",
        }
    }

    /// Whether `path` is a file of this format (by its name).
    fn matches(self, path: &Path) -> bool {
        let has_extension = |ext: &str| path.extension().is_some_and(|e| e.eq_ignore_ascii_case(ext));
        match self {
            LogFormat::WomdJson => has_extension("json"),
            LogFormat::Commonroad => has_extension("xml"),
            LogFormat::WomdTfrecord | LogFormat::WomdTfExample => path
                .file_name()
                .is_some_and(|n| womd_tfrecord::is_tfrecord_name(&n.to_string_lossy())),
        }
    }

    /// The folder name of this format under a shared data root.
    fn usual_folder(self) -> &'static str {
        match self {
            LogFormat::WomdJson => "womd-json",
            LogFormat::Commonroad => "commonroad",
            LogFormat::WomdTfrecord => "womd-tfrecord",
            // WOMD's own layout: uncompressed/tf_example/{training,validation}.
            LogFormat::WomdTfExample => "tf_example",
        }
    }

    /// Prefix of scene ids.
    fn id_prefix(self) -> &'static str {
        match self {
            LogFormat::WomdTfExample => "womd-tf-example",
            other => other.usual_folder(),
        }
    }

    /// Every recording of a file with where it is in the file, streamed
    /// (one record at a time for TFRecord files).
    fn recordings(
        self,
        path: &Path,
        with_map: bool,
    ) -> Box<dyn Iterator<Item = Result<(RecordAt, Recording), ReadError>>> {
        let whole = |r: Result<Recording, ReadError>| Box::new(std::iter::once(r.map(|r| (RecordAt::default(), r))));
        match self {
            LogFormat::WomdJson => whole(womd_json::read_file(path)),
            LogFormat::Commonroad => whole(commonroad::read_file(path, with_map)),
            LogFormat::WomdTfrecord | LogFormat::WomdTfExample => match self.open_records(path, with_map) {
                Ok(reader) => Box::new(reader.map(|r| {
                    r.map(|e| {
                        let at = RecordAt {
                            index: e.index,
                            offset: e.offset,
                        };
                        (at, e.recording)
                    })
                })),
                Err(e) => Box::new(std::iter::once(Err(e))),
            },
        }
    }

    /// The recording at `at` of a file.
    fn read(self, path: &Path, at: RecordAt, with_map: bool) -> Result<Recording, ReadError> {
        match self {
            LogFormat::WomdJson => womd_json::read_file(path),
            LogFormat::Commonroad => commonroad::read_file(path, with_map),
            LogFormat::WomdTfrecord => womd_tfrecord::read_record_at(path, at.offset, at.index, with_map),
            LogFormat::WomdTfExample => womd_tf_example::read_record_at(path, at.offset, at.index, with_map),
        }
    }

    /// The record stream of a TFRecord file of this format.
    fn open_records(
        self,
        path: &Path,
        with_map: bool,
    ) -> Result<womd_tfrecord::ScenarioReader<std::io::BufReader<std::fs::File>>, ReadError> {
        match self {
            LogFormat::WomdTfExample => womd_tf_example::open(path, with_map),
            _ => womd_tfrecord::ScenarioReader::open(path, with_map),
        }
    }

    /// Whether a file holds many recordings.
    fn is_multi_scene(self) -> bool {
        matches!(self, LogFormat::WomdTfrecord | LogFormat::WomdTfExample)
    }
}

/// Where a recording is in its file: record index and byte offset (both 0
/// for one-scene formats).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct RecordAt {
    index: u64,
    offset: u64,
}

/// Which recorded object becomes the ego.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum EgoRule {
    /// The recording's own self-driving car (an error for files without one).
    Sdc,
    /// Every object of `object_types` valid at the current index and moving:
    /// one scene each.
    EveryVehicle,
    /// The object with this id, in every file that has it.
    ObjectId(i64),
}

/// One file name, or a list of names, folders and patterns.
#[derive(Clone, Debug, Deserialize)]
#[serde(untagged)]
pub enum FileSelection {
    One(String),
    Many(Vec<String>),
}

impl FileSelection {
    fn patterns(&self) -> Vec<String> {
        match self {
            FileSelection::One(s) => vec![s.clone()],
            FileSelection::Many(v) => v.clone(),
        }
    }
}

/// The `params:` of a `log_replay` source.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LogReplayParams {
    pub format: LogFormat,
    #[serde(default)]
    pub data_root: Option<PathBuf>,
    #[serde(default)]
    pub files: Option<FileSelection>,
    /// Default: `sdc` for WOMD JSON, `every_vehicle` for CommonRoad (whose
    /// recordings have no SDC).
    #[serde(default)]
    pub ego: Option<EgoRule>,
    /// Minimum valid ego steps from the current index on (inclusive); the
    /// ego's valid future must also be unbroken (no hole, no reappearance).
    #[serde(default = "default_min_length")]
    pub min_length: usize,
    #[serde(default = "default_object_types")]
    pub object_types: Vec<ObjectType>,
    #[serde(default)]
    pub limit: Option<u64>,
}

fn default_min_length() -> usize {
    1
}

fn default_object_types() -> Vec<ObjectType> {
    vec![ObjectType::Vehicle]
}

/// An `every_vehicle` ego moves at least this far from its position at the
/// current index over its logged future, m (parked cars only jitter).
pub const MOVING_DISPLACEMENT_M: f64 = 2.0;

/// Recently read recordings kept for `scene(i)`: neighbouring indices are
/// usually egos of the same file.
const CACHE_FILES: usize = 8;

/// One scene of the index: a file, the recording in it and the ego object.
#[derive(Clone, Debug)]
struct Entry {
    file: usize,
    at: RecordAt,
    ego: usize,
    ego_id: i64,
}

/// The `log_replay` source.
pub struct LogReplaySource {
    format: LogFormat,
    root: PathBuf,
    files: Vec<PathBuf>,
    entries: Vec<Entry>,
    /// Files skipped as unsupported (set-based CommonRoad), with the reason.
    skipped: Vec<String>,
    cache: Mutex<Vec<((usize, RecordAt), Arc<Recording>)>>,
}

fn bad(field: Option<&str>, message: impl Into<String>) -> SourceError {
    SourceError::BadParams {
        field: field.map(str::to_string),
        message: message.into(),
    }
}

fn data_error(path: &Path, message: impl Into<String>) -> SourceError {
    SourceError::Data {
        path: path.display().to_string(),
        message: message.into(),
    }
}

fn from_read(e: ReadError) -> SourceError {
    let message = e.to_string();
    let path = e.path().to_string();
    // The message already starts with the path; keep the rest.
    let message = message
        .strip_prefix(&path)
        .map(|m| m.trim_start_matches(':').trim_start().to_string())
        .unwrap_or(message);
    SourceError::Data { path, message }
}

/// Builds the source (called by `build_source` for `kind: log_replay`).
pub fn build(
    count: Option<u64>,
    params: &serde_json::Value,
    ctx: &SourceContext,
) -> Result<LogReplaySource, SourceError> {
    if params.is_null() {
        return Err(bad(
            Some("params"),
            "a log_replay source needs `params` with at least `format` and `data_root`",
        ));
    }
    let params: LogReplayParams = serde_json::from_value(params.clone()).map_err(|e| {
        let message = e.to_string();
        SourceError::BadParams {
            field: field_of(&message),
            message,
        }
    })?;
    if params.min_length == 0 {
        return Err(bad(Some("min_length"), "`min_length` must be at least 1"));
    }
    if params.limit == Some(0) {
        return Err(bad(Some("limit"), "`limit` must be at least 1"));
    }
    if params.object_types.is_empty() {
        return Err(bad(Some("object_types"), "`object_types` lists no type"));
    }
    let root = resolve_root(&params, ctx)?;
    if !root.is_dir() {
        return Err(data_error(
            &root,
            format!(
                "the {} data folder is missing (real logs are not bundled: point `data_root` or --data-root at them, \
                 see shared/data/SOURCES.md)",
                params.format.usual_folder()
            ),
        ));
    }
    let patterns = params.files.as_ref().map(FileSelection::patterns).unwrap_or_default();
    let selected = select_files(&root, &patterns, params.format)?;
    if selected.is_empty() {
        return Err(data_error(
            &root,
            format!("no {} file matches the selection", params.format.file_kind()),
        ));
    }
    let ego_rule = params.ego.unwrap_or(match params.format {
        LogFormat::WomdJson | LogFormat::WomdTfrecord | LogFormat::WomdTfExample => EgoRule::Sdc,
        LogFormat::Commonroad => EgoRule::EveryVehicle,
    });
    let limit = match (params.limit, count) {
        (Some(l), Some(c)) => Some(l.min(c)),
        (l, c) => l.or(c),
    };
    let mut files = Vec::new();
    let mut entries = Vec::new();
    let mut skipped = Vec::new();
    let full = |entries: &Vec<Entry>| limit.is_some_and(|l| entries.len() as u64 >= l);
    'files: for (path, explicit) in selected {
        let file = files.len();
        for item in params.format.recordings(&path, false) {
            let (at, recording) = match item {
                Ok(r) => r,
                Err(e @ ReadError::Unsupported { .. }) if !explicit => {
                    skipped.push(e.to_string());
                    continue 'files;
                }
                Err(e) => return Err(from_read(e)),
            };
            let egos = ego_candidates(&recording, ego_rule, &params).map_err(|m| {
                let place = if params.format.is_multi_scene() {
                    format!(" (record {} at byte {})", at.index, at.offset)
                } else {
                    String::new()
                };
                data_error(&path, format!("{m}{place}"))
            })?;
            entries.extend(egos.into_iter().map(|ego| Entry {
                file,
                at,
                ego,
                ego_id: recording.objects[ego].id,
            }));
            if full(&entries) {
                files.push(path);
                break 'files;
            }
        }
        files.push(path);
    }
    if let Some(l) = limit {
        entries.truncate(l as usize);
    }
    if entries.is_empty() {
        return Err(data_error(&root, no_ego_message(ego_rule, &params)));
    }
    Ok(LogReplaySource {
        format: params.format,
        root,
        files,
        entries,
        skipped,
        cache: Mutex::new(Vec::new()),
    })
}

/// Why no scene was found, stating the whole rule an ego must meet.
fn no_ego_message(rule: EgoRule, params: &LogReplayParams) -> String {
    let who = match rule {
        EgoRule::Sdc => "its SDC".to_string(),
        EgoRule::ObjectId(id) => format!("object {id}"),
        EgoRule::EveryVehicle => {
            let types: Vec<String> = params
                .object_types
                .iter()
                .map(|t| format!("{t:?}").to_lowercase())
                .collect();
            format!(
                "an object of type {} that moves more than {MOVING_DISPLACEMENT_M} m",
                types.join(" or ")
            )
        }
    };
    format!(
        "no scene: for `ego: {}` a file needs {who} with an unbroken logged future: valid at the current index and \
         at every step after it until its last valid step (no gap, no reappearance), at least `min_length: {}` steps; \
         no selected file has one",
        ego_rule_name(rule),
        params.min_length
    )
}

fn ego_rule_name(rule: EgoRule) -> String {
    match rule {
        EgoRule::Sdc => "sdc".into(),
        EgoRule::EveryVehicle => "every_vehicle".into(),
        EgoRule::ObjectId(id) => format!("{{object_id: {id}}}"),
    }
}

fn resolve_root(params: &LogReplayParams, ctx: &SourceContext) -> Result<PathBuf, SourceError> {
    if let Some(root) = &ctx.data_root {
        let sub = root.join(params.format.usual_folder());
        return Ok(if sub.is_dir() { sub } else { root.clone() });
    }
    let Some(rel) = &params.data_root else {
        return Err(bad(
            Some("data_root"),
            "a log_replay source needs `data_root` (or the --data-root flag)",
        ));
    };
    Ok(if rel.is_absolute() {
        rel.clone()
    } else {
        ctx.suite_dir.join(rel)
    })
}

/// The objects of `rec` that become egos under `rule`, in object order.
fn ego_candidates(rec: &Recording, rule: EgoRule, params: &LogReplayParams) -> Result<Vec<usize>, String> {
    // The ego's logged future must be one unbroken run: through a hole the
    // expert (and the log-divergence metric) has nothing to follow.
    // An ego logged at the current step only would get a scene that ends
    // there, with no closed loop (`Scene::validate` refuses it): at least
    // two steps, whatever `min_length` says.
    let long_enough = |i: usize| {
        let run = rec.valid_run_from_current(i);
        run >= params.min_length.max(2) && run == rec.valid_future_steps(i)
    };
    Ok(match rule {
        EgoRule::Sdc => {
            let sdc = rec.sdc.ok_or_else(|| {
                "the file names no SDC (older Nocturne schema or CommonRoad); use `ego: every_vehicle` or \
                 `ego: {object_id: N}`"
                    .to_string()
            })?;
            if long_enough(sdc) { vec![sdc] } else { Vec::new() }
        }
        EgoRule::ObjectId(id) => (0..rec.objects.len())
            .filter(|&i| rec.objects[i].id == id && long_enough(i))
            .collect(),
        EgoRule::EveryVehicle => (0..rec.objects.len())
            .filter(|&i| params.object_types.contains(&rec.objects[i].kind) && long_enough(i) && is_moving(rec, i))
            .collect(),
    })
}

/// Valid at the current index and farther than `MOVING_DISPLACEMENT_M`
/// from there at some later valid step.
fn is_moving(rec: &Recording, i: usize) -> bool {
    let log = &rec.log;
    let t0 = rec.current_index;
    if !log.is_valid(i, t0) {
        return false;
    }
    let k0 = log.idx(i, t0);
    (t0 + 1..log.num_steps).any(|t| {
        let k = log.idx(i, t);
        log.is_valid(i, t) && (log.x[k] - log.x[k0]).hypot(log.y[k] - log.y[k0]) > MOVING_DISPLACEMENT_M
    })
}

/// Files under `root` of `format` selected by `patterns`, sorted,
/// each with whether it was named explicitly (then an unsupported file is
/// an error rather than skipped). A pattern is a file, a folder (all files
/// under it), or a `*`/`?` pattern matched against the relative path (or
/// the file name when the pattern has no `/`).
fn select_files(root: &Path, patterns: &[String], format: LogFormat) -> Result<Vec<(PathBuf, bool)>, SourceError> {
    let mut all = Vec::new();
    walk(root, format, &mut all).map_err(|e| data_error(root, format!("cannot list the folder: {e}")))?;
    all.sort();
    let rel = |p: &Path| p.strip_prefix(root).unwrap_or(p).to_string_lossy().replace('\\', "/");
    if patterns.is_empty() {
        return Ok(all.into_iter().map(|p| (p, false)).collect());
    }
    let mut out: Vec<(PathBuf, bool)> = Vec::new();
    for pattern in patterns {
        if pattern.contains(['*', '?']) {
            let before = out.len();
            for p in &all {
                let r = rel(p);
                let subject = if pattern.contains('/') {
                    r.as_str()
                } else {
                    r.rsplit('/').next().unwrap_or(&r)
                };
                if glob_match(pattern.as_bytes(), subject.as_bytes()) {
                    out.push((p.clone(), false));
                }
            }
            if out.len() == before {
                return Err(bad(
                    Some("files"),
                    format!("`files`: no file under {} matches `{pattern}`", root.display()),
                ));
            }
            continue;
        }
        let target = root.join(pattern);
        if target.is_dir() {
            out.extend(
                all.iter()
                    .filter(|p| p.starts_with(&target))
                    .map(|p| (p.clone(), false)),
            );
        } else if target.is_file() {
            out.push((target, true));
        } else {
            return Err(data_error(
                &target,
                "`files` names a file or folder that does not exist",
            ));
        }
    }
    out.sort();
    // The same file twice (two patterns) counts once; explicit wins.
    out.dedup_by(|b, a| {
        if a.0 == b.0 {
            a.1 |= b.1;
            true
        } else {
            false
        }
    });
    Ok(out)
}

fn walk(dir: &Path, format: LogFormat, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
    for entry in std::fs::read_dir(dir)? {
        let path = entry?.path();
        if path.is_dir() {
            walk(&path, format, out)?;
        } else if format.matches(&path) {
            out.push(path);
        }
    }
    Ok(())
}

/// `*` matches any run of characters except `/`, `?` one character.
fn glob_match(pattern: &[u8], text: &[u8]) -> bool {
    match (pattern.first(), text.first()) {
        (None, None) => true,
        (Some(b'*'), _) => {
            glob_match(&pattern[1..], text) || (!text.is_empty() && text[0] != b'/' && glob_match(pattern, &text[1..]))
        }
        (Some(b'?'), Some(&c)) => c != b'/' && glob_match(&pattern[1..], &text[1..]),
        (Some(p), Some(c)) => p == c && glob_match(&pattern[1..], &text[1..]),
        _ => false,
    }
}

impl LogReplaySource {
    /// The data folder the files were read from.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Files that contribute scenes, sorted.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }

    /// Unsupported files skipped while indexing (reasons).
    pub fn skipped(&self) -> &[String] {
        &self.skipped
    }

    fn recording(&self, file: usize, at: RecordAt) -> Result<Arc<Recording>, SourceError> {
        let key = (file, at);
        if let Ok(cache) = self.cache.lock()
            && let Some((_, r)) = cache.iter().find(|(k, _)| *k == key)
        {
            return Ok(r.clone());
        }
        let rec = Arc::new(self.format.read(&self.files[file], at, true).map_err(from_read)?);
        if let Ok(mut cache) = self.cache.lock() {
            if cache.len() >= CACHE_FILES {
                cache.remove(0);
            }
            cache.push((key, rec.clone()));
        }
        Ok(rec)
    }
}

impl ScenarioSource for LogReplaySource {
    fn len(&self) -> u64 {
        self.entries.len() as u64
    }

    /// One line when unsupported files were skipped (else the suite would
    /// silently hold fewer scenes than the selection suggests).
    fn warnings(&self) -> Vec<String> {
        match self.skipped.first() {
            None => Vec::new(),
            Some(first) => vec![format!(
                "log_replay: skipped {} unsupported file(s) under {} (first: {first})",
                self.skipped.len(),
                self.root.display(),
            )],
        }
    }

    fn scene(&self, index: u64) -> Result<Scene, SourceError> {
        let entry = self.entries.get(index as usize).ok_or_else(|| {
            data_error(
                &self.root,
                format!("scene {index} out of range ({} scenes)", self.entries.len()),
            )
        })?;
        let path = &self.files[entry.file];
        let rec = self.recording(entry.file, entry.at)?;
        let id = format!("{}/{}/ego{}", self.format.id_prefix(), rec.name, entry.ego_id);
        let mut source = path.strip_prefix(&self.root).unwrap_or(path).display().to_string();
        if self.format.is_multi_scene() {
            source = format!("{source}#{}", entry.at.index);
        }
        rec.into_scene(entry.ego, id, source)
            .map_err(|e| data_error(path, e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::glob_match;

    #[test]
    fn glob_patterns() {
        assert!(glob_match(b"tfrecord-*", b"tfrecord-00000-of-01000_325.json"));
        assert!(glob_match(b"*_T-?.xml", b"USA_US101-1_1_T-1.xml"));
        assert!(!glob_match(b"*_T-?.xml", b"USA_US101-1_1_S-1.xml"));
        assert!(!glob_match(b"*.xml", b"ngsim/a.xml"));
        assert!(glob_match(b"ngsim/*.xml", b"ngsim/a.xml"));
    }
}
