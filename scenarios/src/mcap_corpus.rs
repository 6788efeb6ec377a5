//! Scene corpora stored as MCAP, and the `mcap` scenario source that reads
//! them back. Each scene is one JSON message (the serde form of
//! `harness_core::Scene`) on the `/harness/scene` channel, so a corpus opens
//! in Foxglove's Raw Messages panel and stays a plain, self-describing file.
//! This lives in the scenarios crate (not harness-viz) because a source kind
//! must register in `build_source`, and the reader needs only the `mcap`
//! crate: layering stays one-way (viz and the CLI call in, nothing calls out).
//!
//! JSON numbers are read back with an exact parser (`parse_json_exact`):
//! serde_json's default float parsing may be one ULP off for 17-digit
//! values, and a corpus or a recording must reproduce scenes bit for bit
//! (replayed metrics equal, corpus round trips equal). Enabling serde_json's
//! `float_roundtrip` feature instead would rebuild polars and burn.

use crate::source::{ScenarioSource, SourceError};
use harness_core::Scene;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The channel every harness scene is written to.
pub const SCENE_TOPIC: &str = "/harness/scene";
/// Schema name of the scene messages (jsonschema encoding).
pub const SCENE_SCHEMA: &str = "harness.Scene";
/// The fixed library string of every MCAP harness writes: no version or
/// time in it, so files are byte-identical across runs and builds.
pub const MCAP_LIBRARY: &str = "harness";

/// Errors of reading or writing a scene corpus; all name the file.
#[derive(Debug, thiserror::Error)]
pub enum CorpusError {
    #[error("{path}: {message}")]
    Io { path: String, message: String },
    #[error("{path}: not a readable MCAP file: {message}")]
    Mcap { path: String, message: String },
    #[error("{path}: message {index} on {topic}: {message}")]
    Message {
        path: String,
        index: usize,
        topic: String,
        message: String,
    },
}

/// MCAP write options shared by every harness writer: zstd chunks, one
/// compression thread (multi-threaded zstd output depends on the thread
/// count) and a fixed library string.
pub fn write_options() -> mcap::WriteOptions {
    mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .compression_threads(0)
        .chunk_size(Some(1024 * 1024))
        .library(MCAP_LIBRARY)
        .profile("")
}

/// The JSON schema of the scene channel (deliberately loose: the Rust type
/// is the authority; the schema makes Foxglove treat messages as objects).
pub fn scene_json_schema() -> &'static [u8] {
    br#"{"title":"harness.Scene","type":"object","description":"harness_core::Scene (serde JSON)"}"#
}

/// Writes `scenes` as a corpus MCAP at `path`; message k has log time k ns
/// (scenes have no common clock), so readers keep the order.
pub fn write_corpus(scenes: &[Scene], path: &Path) -> Result<u64, CorpusError> {
    let p = path.display().to_string();
    let mcap_err = |e: mcap::McapError| CorpusError::Mcap {
        path: p.clone(),
        message: e.to_string(),
    };
    // Written under a temporary name and renamed when complete: a killed
    // export never leaves a truncated corpus under the final name.
    let file = harness_core::fsio::AtomicFile::create(path).map_err(|e| CorpusError::Io {
        path: p.clone(),
        message: format!("cannot create: {e}"),
    })?;
    let mut w = write_options().create(file).map_err(mcap_err)?;
    let schema = w
        .add_schema(SCENE_SCHEMA, "jsonschema", scene_json_schema())
        .map_err(mcap_err)?;
    let channel = w
        .add_channel(schema, SCENE_TOPIC, "json", &BTreeMap::new())
        .map_err(mcap_err)?;
    for (k, scene) in scenes.iter().enumerate() {
        let data = serde_json::to_vec(scene).map_err(|e| CorpusError::Io {
            path: p.clone(),
            message: format!("scene {}: {e}", scene.id),
        })?;
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: k as u32,
            log_time: k as u64,
            publish_time: k as u64,
        };
        w.write_to_known_channel(&header, &data).map_err(mcap_err)?;
    }
    w.finish().map_err(mcap_err)?;
    let file = w.into_inner();
    file.commit().map_err(|e| CorpusError::Io {
        path: p.clone(),
        message: format!("cannot write: {e}"),
    })?;
    Ok(std::fs::metadata(path).map(|m| m.len()).unwrap_or(0))
}

/// Every message of an MCAP buffer as (topic, log time, data), in file
/// order; a malformed file is an error, never a panic or an abort
/// (`mcap_read`: every length checked before it is trusted).
pub fn read_messages(bytes: &[u8], path: &str) -> Result<Vec<(String, u64, Vec<u8>)>, CorpusError> {
    crate::mcap_read::read_messages(bytes).map_err(|message| CorpusError::Mcap {
        path: path.to_string(),
        message,
    })
}

/// An MCAP file's bytes, at most `harness_core::fsio::MAX_MCAP_FILE_BYTES`.
pub fn read_mcap_file(path: &Path) -> Result<Vec<u8>, CorpusError> {
    harness_core::fsio::read_bounded(path, harness_core::fsio::MAX_MCAP_FILE_BYTES).map_err(|e| CorpusError::Io {
        path: path.display().to_string(),
        message: format!("cannot read: {e}"),
    })
}

/// Why a JSON message did not decode.
#[derive(Debug, thiserror::Error)]
pub enum JsonError {
    #[error("not UTF-8: {0}")]
    NotUtf8(#[from] std::str::Utf8Error),
    /// Not JSON: what the parser found, at which byte.
    #[error("{what} at byte {at}")]
    Syntax { what: &'static str, at: usize },
    /// A number that does not parse (`bad`) or overflows (`non-finite`).
    #[error("{what} number `{text}` at byte {at}")]
    Number {
        what: &'static str,
        text: String,
        at: usize,
    },
    /// JSON, but not of the expected shape (serde's message).
    #[error("{0}")]
    Shape(#[from] serde_json::Error),
}

/// Decodes one JSON message into `T` with exact float parsing.
pub fn decode_json<T: serde::de::DeserializeOwned>(data: &[u8]) -> Result<T, JsonError> {
    let text = std::str::from_utf8(data)?;
    let value = parse_json_exact(text)?;
    Ok(T::deserialize(value)?)
}

/// Reads every scene on the scene channel of the MCAP file at `path`.
pub fn read_corpus(path: &Path) -> Result<Vec<Scene>, CorpusError> {
    let p = path.display().to_string();
    let bytes = read_mcap_file(path)?;
    let mut scenes = Vec::new();
    for (index, (topic, _, data)) in read_messages(&bytes, &p)?.into_iter().enumerate() {
        if topic != SCENE_TOPIC {
            continue;
        }
        let scene: Scene = decode_json(&data).map_err(|e| CorpusError::Message {
            path: p.clone(),
            index,
            topic: topic.clone(),
            message: e.to_string(),
        })?;
        scene.validate().map_err(|e| CorpusError::Message {
            path: p.clone(),
            index,
            topic: topic.clone(),
            message: format!("scene {} is malformed: {e}", scene.id),
        })?;
        scenes.push(scene);
    }
    Ok(scenes)
}

/// `params` of the `mcap` source.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct McapParams {
    /// The corpus file; relative paths resolve against the data root (when
    /// given) or the suite's folder.
    pub path: Option<PathBuf>,
}

/// A corpus MCAP as a source: every scene is read once, when the suite is
/// resolved (corpora are small; errors surface before anything runs).
pub struct McapSource {
    scenes: Vec<Scene>,
}

impl ScenarioSource for McapSource {
    fn len(&self) -> u64 {
        self.scenes.len() as u64
    }

    fn scene(&self, index: u64) -> Result<Scene, SourceError> {
        self.scenes
            .get(index as usize)
            .cloned()
            .ok_or_else(|| SourceError::BadParams {
                field: None,
                message: format!("scene index {index} out of range ({} scenes)", self.scenes.len()),
            })
    }
}

/// Builds the `mcap` source (`params: {path: corpus.mcap}`; `count` keeps
/// the first scenes).
pub fn build(
    count: Option<u64>,
    params: &serde_json::Value,
    ctx: &crate::SourceContext,
) -> Result<Box<dyn ScenarioSource>, SourceError> {
    let params: McapParams = if params.is_null() {
        McapParams::default()
    } else {
        serde_json::from_value(params.clone()).map_err(|e| {
            let message = e.to_string();
            SourceError::BadParams {
                field: crate::source::field_of(&message),
                message,
            }
        })?
    };
    let rel = params.path.ok_or_else(|| SourceError::BadParams {
        field: Some("path".into()),
        message: "an mcap source needs `params: {path: FILE.mcap}`".into(),
    })?;
    let path = if rel.is_absolute() {
        rel
    } else {
        match &ctx.data_root {
            Some(root) if root.join(&rel).exists() => root.join(&rel),
            _ => ctx.suite_dir.join(&rel),
        }
    };
    let mut scenes = read_corpus(&path).map_err(|e| SourceError::Data {
        path: path.display().to_string(),
        message: match e {
            CorpusError::Io { message, .. } | CorpusError::Mcap { message, .. } => message,
            CorpusError::Message {
                index, topic, message, ..
            } => format!("message {index} on {topic}: {message}"),
        },
    })?;
    if scenes.is_empty() {
        return Err(SourceError::Data {
            path: path.display().to_string(),
            message: format!("no scene on {SCENE_TOPIC}"),
        });
    }
    if let Some(c) = count {
        scenes.truncate(c as usize);
    }
    Ok(Box::new(McapSource { scenes }))
}

/// Parses JSON into a `serde_json::Value` with exact numbers: integers as
/// i64/u64, everything else through `str::parse::<f64>` (correctly
/// rounded), unlike serde_json's default fast path.
pub fn parse_json_exact(text: &str) -> Result<serde_json::Value, JsonError> {
    let mut p = Parser {
        b: text.as_bytes(),
        i: 0,
        depth: 0,
    };
    let v = p.value()?;
    p.ws();
    if p.i != p.b.len() {
        return Err(JsonError::Syntax {
            what: "trailing characters",
            at: p.i,
        });
    }
    Ok(v)
}

struct Parser<'a> {
    b: &'a [u8],
    i: usize,
    depth: usize,
}

impl Parser<'_> {
    fn ws(&mut self) {
        while self.i < self.b.len() && matches!(self.b[self.i], b' ' | b'\n' | b'\r' | b'\t') {
            self.i += 1;
        }
    }

    fn err(&self, what: &'static str) -> JsonError {
        JsonError::Syntax { what, at: self.i }
    }

    fn lit(&mut self, word: &[u8], v: serde_json::Value) -> Result<serde_json::Value, JsonError> {
        if self.b[self.i..].starts_with(word) {
            self.i += word.len();
            Ok(v)
        } else {
            Err(self.err("invalid literal"))
        }
    }

    fn value(&mut self) -> Result<serde_json::Value, JsonError> {
        use serde_json::Value;
        self.ws();
        let Some(&c) = self.b.get(self.i) else {
            return Err(self.err("unexpected end"));
        };
        match c {
            b'n' => self.lit(b"null", Value::Null),
            b't' => self.lit(b"true", Value::Bool(true)),
            b'f' => self.lit(b"false", Value::Bool(false)),
            b'"' => Ok(Value::String(self.string()?)),
            b'[' | b'{' => {
                // Bounded nesting: a hostile file must not overflow the stack.
                self.depth += 1;
                if self.depth > 128 {
                    return Err(self.err("nesting too deep"));
                }
                self.i += 1;
                let v = if c == b'[' { self.array()? } else { self.object()? };
                self.depth -= 1;
                Ok(v)
            }
            b'-' | b'0'..=b'9' => self.number(),
            _ => Err(self.err("unexpected character")),
        }
    }

    fn array(&mut self) -> Result<serde_json::Value, JsonError> {
        let mut out = Vec::new();
        self.ws();
        if self.b.get(self.i) == Some(&b']') {
            self.i += 1;
            return Ok(serde_json::Value::Array(out));
        }
        loop {
            out.push(self.value()?);
            self.ws();
            match self.b.get(self.i) {
                Some(b',') => self.i += 1,
                Some(b']') => {
                    self.i += 1;
                    return Ok(serde_json::Value::Array(out));
                }
                _ => return Err(self.err("expected , or ]")),
            }
        }
    }

    fn object(&mut self) -> Result<serde_json::Value, JsonError> {
        let mut out = serde_json::Map::new();
        self.ws();
        if self.b.get(self.i) == Some(&b'}') {
            self.i += 1;
            return Ok(serde_json::Value::Object(out));
        }
        loop {
            self.ws();
            if self.b.get(self.i) != Some(&b'"') {
                return Err(self.err("expected a key"));
            }
            let k = self.string()?;
            self.ws();
            if self.b.get(self.i) != Some(&b':') {
                return Err(self.err("expected :"));
            }
            self.i += 1;
            let v = self.value()?;
            out.insert(k, v);
            self.ws();
            match self.b.get(self.i) {
                Some(b',') => self.i += 1,
                Some(b'}') => {
                    self.i += 1;
                    return Ok(serde_json::Value::Object(out));
                }
                _ => return Err(self.err("expected , or }")),
            }
        }
    }

    fn hex4(&mut self) -> Result<u32, JsonError> {
        let h = self
            .b
            .get(self.i..self.i + 4)
            .ok_or_else(|| self.err("short \\u escape"))?;
        let s = std::str::from_utf8(h).map_err(|_| self.err("bad \\u escape"))?;
        let v = u32::from_str_radix(s, 16).map_err(|_| self.err("bad \\u escape"))?;
        self.i += 4;
        Ok(v)
    }

    fn string(&mut self) -> Result<String, JsonError> {
        self.i += 1; // opening quote
        let mut out = String::new();
        loop {
            let start = self.i;
            while self.i < self.b.len() && self.b[self.i] != b'"' && self.b[self.i] != b'\\' {
                self.i += 1;
            }
            // The input is a &str and we stop only at ASCII bytes: a valid slice.
            out.push_str(std::str::from_utf8(&self.b[start..self.i]).map_err(|_| self.err("bad UTF-8"))?);
            match self.b.get(self.i) {
                None => return Err(self.err("unterminated string")),
                Some(b'"') => {
                    self.i += 1;
                    return Ok(out);
                }
                _ => {
                    self.i += 1;
                    let e = *self.b.get(self.i).ok_or_else(|| self.err("bad escape"))?;
                    self.i += 1;
                    match e {
                        b'"' => out.push('"'),
                        b'\\' => out.push('\\'),
                        b'/' => out.push('/'),
                        b'b' => out.push('\u{8}'),
                        b'f' => out.push('\u{c}'),
                        b'n' => out.push('\n'),
                        b'r' => out.push('\r'),
                        b't' => out.push('\t'),
                        b'u' => {
                            let mut cp = self.hex4()?;
                            if (0xD800..0xDC00).contains(&cp) && self.b[self.i..].starts_with(b"\\u") {
                                self.i += 2;
                                let lo = self.hex4()?;
                                cp = 0x10000 + ((cp - 0xD800) << 10) + (lo.wrapping_sub(0xDC00) & 0x3FF);
                            }
                            out.push(char::from_u32(cp).unwrap_or('\u{FFFD}'));
                        }
                        _ => return Err(self.err("bad escape")),
                    }
                }
            }
        }
    }

    fn number(&mut self) -> Result<serde_json::Value, JsonError> {
        let start = self.i;
        let mut float = false;
        while let Some(&c) = self.b.get(self.i) {
            match c {
                b'0'..=b'9' | b'-' | b'+' => {}
                b'.' | b'e' | b'E' => float = true,
                _ => break,
            }
            self.i += 1;
        }
        let s = std::str::from_utf8(&self.b[start..self.i]).map_err(|_| self.err("bad number"))?;
        if !float {
            if let Ok(v) = s.parse::<i64>() {
                return Ok(v.into());
            }
            if let Ok(v) = s.parse::<u64>() {
                return Ok(v.into());
            }
        }
        let number = |what| JsonError::Number {
            what,
            text: s.to_string(),
            at: start,
        };
        let f: f64 = s.parse().map_err(|_| number("bad"))?;
        serde_json::Number::from_f64(f)
            .map(serde_json::Value::Number)
            .ok_or_else(|| number("non-finite"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_parser_round_trips_awkward_floats() {
        let xs: [f64; 6] = [
            0.1 + 0.2,
            1.0 / 3.0,
            123456.78901234567,
            -2.2250738585072014e-308,
            5e-324,
            1e300,
        ];
        let text = serde_json::to_string(&xs.to_vec()).unwrap();
        let back: Vec<f64> = decode_json(text.as_bytes()).unwrap();
        for (a, b) in xs.iter().zip(&back) {
            assert_eq!(a.to_bits(), b.to_bits());
        }
        let v = parse_json_exact(r#"{"a":"x\u00e9\"\n","b":[true,false,null,-3,18446744073709551615]}"#).unwrap();
        assert_eq!(v["a"], "xé\"\n");
        assert_eq!(v["b"][4], serde_json::json!(u64::MAX));
        assert!(parse_json_exact("[1,").is_err());
        assert!(parse_json_exact(&"[".repeat(1000)).is_err());
    }

    #[test]
    fn corpus_round_trips_scenes_exactly() {
        let params = crate::ProceduralParams::default();
        let scenes: Vec<Scene> = (0..4).map(|i| crate::generate_scene(&params, 7, i)).collect();
        let dir = std::env::temp_dir().join(format!("harness-corpus-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("c.mcap");
        write_corpus(&scenes, &path).unwrap();
        let first = std::fs::read(&path).unwrap();
        assert_eq!(read_corpus(&path).unwrap(), scenes);
        write_corpus(&scenes, &path).unwrap();
        assert_eq!(
            std::fs::read(&path).unwrap(),
            first,
            "corpus bytes differ across writes"
        );
        std::fs::write(&path, &first[..first.len() / 2]).unwrap();
        assert!(read_corpus(&path).is_err());
        std::fs::write(&path, b"not an mcap").unwrap();
        assert!(read_corpus(&path).is_err());
    }

    /// Reliability item 16: a corpus scene with a coordinate of 1e308 was
    /// read and produced inf metrics; it is now refused when read, naming
    /// the scene and the bound.
    #[test]
    fn a_corpus_scene_with_absurd_coordinates_is_refused() {
        let params = crate::ProceduralParams::default();
        let mut scene = crate::generate_scene(&params, 7, 0);
        let at = scene.log.idx(scene.sdc, scene.current_index);
        scene.log.x[at] = 1e308;
        let dir = std::env::temp_dir().join(format!("harness-corpus-far-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("far.mcap");
        write_corpus(&[scene], &path).unwrap();
        let e = read_corpus(&path).unwrap_err().to_string();
        assert!(e.contains("is malformed") && e.contains("beyond +-1e8 m"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
