//! The partial (resumable) checkpoint of a BC training,
//! `<checkpoint>.partial`: magic `HBCPART2`, then three length-prefixed
//! parts (a JSON header with the key, code version, step, curve so far and
//! training seconds; the weights; burn's Adam record), then the SHA-256 of
//! everything before it, so a damaged or edited partial is not resumed
//! from. See `train` for how a run resumes from it.

use super::{config::*, train::*};
use crate::error::LearnError;
use crate::progress::ProgressSink;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The resumable state at a curve point (`<checkpoint>.partial`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct PartialHeader {
    pub(crate) key: String,
    pub(crate) code_version: String,
    /// Optimiser steps done.
    pub(crate) step: usize,
    pub(crate) curve: Vec<CurvePoint>,
    /// Seconds spent in optimiser steps so far (for the throughput figure).
    pub(crate) train_secs: f64,
}

const PARTIAL_MAGIC: &[u8; 8] = b"HBCPART2";

pub(crate) fn encode_partial(header: &PartialHeader, weights: &[u8], optim: &[u8]) -> Result<Vec<u8>, LearnError> {
    let json = serde_json::to_vec(header).map_err(|e| LearnError::Checkpoint(e.to_string()))?;
    let mut out = Vec::with_capacity(8 + 24 + json.len() + weights.len() + optim.len());
    out.extend_from_slice(PARTIAL_MAGIC);
    for part in [json.as_slice(), weights, optim] {
        out.extend_from_slice(&(part.len() as u64).to_le_bytes());
        out.extend_from_slice(part);
    }
    let digest = sha2_digest(&out);
    out.extend_from_slice(&digest);
    Ok(out)
}

fn sha2_digest(bytes: &[u8]) -> [u8; 32] {
    use sha2::{Digest, Sha256};
    Sha256::digest(bytes).into()
}

/// (header, weights, optimiser state) of a partial checkpoint's bytes.
fn decode_partial(bytes: &[u8]) -> Result<(PartialHeader, Vec<u8>, Vec<u8>), String> {
    let (body, digest) = bytes
        .split_at_checked(bytes.len().saturating_sub(32))
        .ok_or("truncated partial checkpoint")?;
    if digest.len() != 32 || sha2_digest(body).as_slice() != digest {
        return Err("does not match its digest (damaged, edited or of an older format)".into());
    }
    let bytes = body;
    let rest = bytes
        .strip_prefix(PARTIAL_MAGIC.as_slice())
        .ok_or("not a partial checkpoint (bad magic)")?;
    let mut parts = Vec::with_capacity(3);
    let mut at = 0usize;
    for _ in 0..3 {
        let len_bytes: [u8; 8] = rest
            .get(at..at + 8)
            .and_then(|b| b.try_into().ok())
            .ok_or("truncated partial checkpoint")?;
        let len = u64::from_le_bytes(len_bytes) as usize;
        at += 8;
        let part = rest
            .get(at..at.saturating_add(len))
            .ok_or("truncated partial checkpoint")?;
        parts.push(part.to_vec());
        at += len;
    }
    if at != rest.len() {
        return Err("trailing bytes after the partial checkpoint".into());
    }
    let optim = parts.pop().unwrap_or_default();
    let weights = parts.pop().unwrap_or_default();
    let header: PartialHeader = serde_json::from_slice(&parts[0]).map_err(|e| e.to_string())?;
    Ok((header, weights, optim))
}

/// The partial checkpoint at `path` when it is readable and of `key`
/// (else a notice on `progress`, and `None`: training starts over).
pub(crate) fn read_partial(
    path: &Path,
    key: &str,
    steps: usize,
    progress: Option<&dyn ProgressSink>,
) -> Option<(PartialHeader, Vec<u8>, Vec<u8>)> {
    let bytes = harness_core::fsio::read_bounded(path, harness_core::fsio::MAX_CHECKPOINT_BYTES).ok()?;
    let notice = match decode_partial(&bytes) {
        Ok((h, w, o)) if h.key == key && h.code_version == CODE_VERSION && h.step < steps => return Some((h, w, o)),
        Ok(_) => format!(
            "notice: {} belongs to another training config: ignored, training from scratch",
            path.display()
        ),
        Err(e) => format!("notice: {}: {e}: ignored, training from scratch", path.display()),
    };
    if let Some(sink) = progress {
        sink.line(&notice);
    }
    None
}
