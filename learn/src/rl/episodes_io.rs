//! Episode shard files: how CIMRL actor processes (`harness collect`) hand
//! the episodes of one iteration back to the learner (`harness learn`).
//! This module owns the partition of an iteration's episodes into shards
//! (whole collection chunks, chunk `c` to shard `c mod N`, so the lock-step
//! batches and therefore every float are the same as in a one-process
//! run), the binary file format, its exact read-back (every f32 and f64 by
//! its bits), and the checks that a file belongs to the run asking for it.
//!
//! Format (all integers and floats little-endian):
//!
//! ```text
//! magic  b"HCEPISOD"          8 bytes
//! version u32                 (FORMAT_VERSION)
//! length u64                  of the whole file, digest included
//! key    u32 length + UTF-8   the CIMRL config key (train::key)
//! iteration u64
//! shard_index u32, shard_count u32
//! episodes_per_iteration u64
//! weights_sha256 [u8; 32]     of the weights file the episodes were collected with
//! n u32, then n x u64         episode indices, ascending
//! n episodes:
//!   end u8 (0 violation, 1 time limit), collided u8, offroad u8,
//!   progress_m f64, reward f64, steps u32, then per step:
//!     ego, agents, agent_mask, map, map_mask: each u32 length + f32s
//!     cv 2 x f32, features u32 length + f32s,
//!     action u32, reward f32, cost f32, acting u8 (0 task, 1 recovery),
//!     label u32 (the imitation label; u32::MAX for none)
//! sha256 [u8; 32]             of every byte before it
//! ```
//!
//! The recorded length tells a cut-off file (`Truncated`) from a damaged
//! one; the trailing digest turns any damage into `Corrupt` instead of
//! plausible-looking wrong episodes; item counts are checked against the bytes
//! left before anything is allocated, so a damaged length cannot exhaust
//! memory, and nothing here panics on bad input.

use super::candidates::CAND_DIM;
use super::cimrl::CimrlConfig;
use super::cimrl::train::{StoredEpisode, StoredStep, chunk_episodes, chunks_per_iteration};
use super::targets::{Acting, EpisodeEnd};
use crate::encoding::Encoded;
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

pub const MAGIC: &[u8; 8] = b"HCEPISOD";
pub const FORMAT_VERSION: u32 = 2;

/// Why an episode shard file was refused.
#[derive(Debug, thiserror::Error)]
pub enum EpisodesIoError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("not an episode shard file (bad magic)")]
    BadMagic,
    #[error("episode shard format version {found}, this harness reads {FORMAT_VERSION}")]
    Version { found: u32 },
    #[error("truncated: needed {needed} more byte(s) at offset {at}")]
    Truncated { at: usize, needed: usize },
    #[error("corrupt: {0}")]
    Corrupt(String),
    #[error("from another training config: key {found}, expected {expected}")]
    ForeignKey { expected: String, found: String },
    #[error("holds iteration {found}, expected {expected}")]
    ForeignIteration { expected: u64, found: u64 },
    #[error("holds shard {found_index}/{found_count}, expected {expected_index}/{expected_count}")]
    ForeignShard {
        expected_index: u32,
        expected_count: u32,
        found_index: u32,
        found_count: u32,
    },
    #[error(
        "collected with other weights (sha256 {found}, the learner published {expected}): \
         a stale file, delete it and rerun that actor"
    )]
    ForeignWeights { expected: String, found: String },
    #[error("episodes do not fit the config: {0}")]
    Mismatch(String),
}

/// What a shard file says about itself.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ShardHeader {
    pub key: String,
    pub iteration: u64,
    pub shard_index: u32,
    pub shard_count: u32,
    pub episodes_per_iteration: u64,
    pub weights_sha256: [u8; 32],
    /// Episode indices of the iteration, ascending, one per stored episode.
    pub indices: Vec<u64>,
}

/// The collection chunks shard `index` of `count` owns: chunk `c` goes to
/// shard `c mod count`. A shard may own none (more shards than chunks).
pub fn shard_chunks(cfg: &CimrlConfig, index: u32, count: u32) -> Vec<usize> {
    (0..chunks_per_iteration(cfg))
        .filter(|c| count > 0 && (*c as u64 % count as u64) == index as u64)
        .collect()
}

/// The episode indices of a shard, ascending (the order `collect_chunks`
/// returns its episodes in).
pub fn shard_episodes(cfg: &CimrlConfig, index: u32, count: u32) -> Vec<u64> {
    shard_chunks(cfg, index, count)
        .into_iter()
        .flat_map(|c| chunk_episodes(cfg, c))
        .map(|e| e as u64)
        .collect()
}

/// `episodes-it<I>-shard<K>-of-<N>.bin`
pub fn shard_file_name(iteration: usize, index: u32, count: u32) -> String {
    format!("episodes-it{iteration}-shard{index}-of-{count}.bin")
}

/// SHA-256 of some bytes (the weights a shard was collected with).
pub fn sha256(bytes: &[u8]) -> [u8; 32] {
    Sha256::digest(bytes).into()
}

pub use harness_core::fsio::hex;

fn put_u32(out: &mut Vec<u8>, v: u32) {
    out.extend_from_slice(&v.to_le_bytes());
}

fn put_u64(out: &mut Vec<u8>, v: u64) {
    out.extend_from_slice(&v.to_le_bytes());
}

fn put_f32s(out: &mut Vec<u8>, v: &[f32]) {
    put_u32(out, v.len() as u32);
    for x in v {
        out.extend_from_slice(&x.to_bits().to_le_bytes());
    }
}

/// The bytes of a shard file. `header.indices` must name one episode per
/// entry of `episodes`.
pub fn encode_shard(header: &ShardHeader, episodes: &[StoredEpisode]) -> Result<Vec<u8>, EpisodesIoError> {
    if header.indices.len() != episodes.len() {
        return Err(EpisodesIoError::Mismatch(format!(
            "{} indices for {} episodes",
            header.indices.len(),
            episodes.len()
        )));
    }
    let mut out = Vec::new();
    out.extend_from_slice(MAGIC);
    put_u32(&mut out, FORMAT_VERSION);
    // The total length, filled in once known.
    put_u64(&mut out, 0);
    put_u32(&mut out, header.key.len() as u32);
    out.extend_from_slice(header.key.as_bytes());
    put_u64(&mut out, header.iteration);
    put_u32(&mut out, header.shard_index);
    put_u32(&mut out, header.shard_count);
    put_u64(&mut out, header.episodes_per_iteration);
    out.extend_from_slice(&header.weights_sha256);
    put_u32(&mut out, header.indices.len() as u32);
    for i in &header.indices {
        put_u64(&mut out, *i);
    }
    for e in episodes {
        out.push(match e.end {
            EpisodeEnd::Violation => 0,
            EpisodeEnd::TimeLimit => 1,
        });
        out.push(e.collided as u8);
        out.push(e.offroad as u8);
        put_u64(&mut out, e.progress_m.to_bits());
        put_u64(&mut out, e.reward.to_bits());
        put_u32(&mut out, e.steps.len() as u32);
        for s in &e.steps {
            let st = &s.state;
            for part in [&st.ego, &st.agents, &st.agent_mask, &st.map, &st.map_mask] {
                put_f32s(&mut out, part);
            }
            for x in st.cv {
                out.extend_from_slice(&x.to_bits().to_le_bytes());
            }
            put_f32s(&mut out, &s.features);
            put_u32(&mut out, s.action as u32);
            out.extend_from_slice(&s.reward.to_bits().to_le_bytes());
            out.extend_from_slice(&s.cost.to_bits().to_le_bytes());
            out.push(match s.acting {
                Acting::Task => 0,
                Acting::Recovery => 1,
            });
            put_u32(&mut out, s.label.map_or(u32::MAX, |l| l as u32));
        }
    }
    let total = out.len() as u64 + 32;
    out[12..20].copy_from_slice(&total.to_le_bytes());
    let digest = sha256(&out);
    out.extend_from_slice(&digest);
    Ok(out)
}

/// A bounds-checked reader over the body.
struct Reader<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], EpisodesIoError> {
        let left = self.b.len() - self.at;
        if n > left {
            return Err(EpisodesIoError::Truncated {
                at: self.at,
                needed: n - left,
            });
        }
        let s = &self.b[self.at..self.at + n];
        self.at += n;
        Ok(s)
    }

    fn u8(&mut self) -> Result<u8, EpisodesIoError> {
        Ok(self.take(1)?[0])
    }

    fn u32(&mut self) -> Result<u32, EpisodesIoError> {
        let mut a = [0u8; 4];
        a.copy_from_slice(self.take(4)?);
        Ok(u32::from_le_bytes(a))
    }

    fn u64(&mut self) -> Result<u64, EpisodesIoError> {
        let mut a = [0u8; 8];
        a.copy_from_slice(self.take(8)?);
        Ok(u64::from_le_bytes(a))
    }

    fn f32(&mut self) -> Result<f32, EpisodesIoError> {
        Ok(f32::from_bits(self.u32()?))
    }

    fn bool(&mut self, what: &str) -> Result<bool, EpisodesIoError> {
        match self.u8()? {
            0 => Ok(false),
            1 => Ok(true),
            v => Err(EpisodesIoError::Corrupt(format!(
                "{what} flag {v} at offset {}",
                self.at - 1
            ))),
        }
    }

    /// A count of items of `size` bytes each, checked against what is left
    /// so a damaged count fails before allocating.
    fn count(&mut self, size: usize) -> Result<usize, EpisodesIoError> {
        let n = self.u32()? as usize;
        let left = self.b.len() - self.at;
        if n.saturating_mul(size) > left {
            return Err(EpisodesIoError::Truncated {
                at: self.at,
                needed: n.saturating_mul(size) - left,
            });
        }
        Ok(n)
    }

    fn f32s(&mut self) -> Result<Vec<f32>, EpisodesIoError> {
        let n = self.count(4)?;
        let raw = self.take(n * 4)?;
        Ok(raw
            .chunks_exact(4)
            .map(|c| f32::from_bits(u32::from_le_bytes([c[0], c[1], c[2], c[3]])))
            .collect())
    }
}

/// Reads shard bytes back exactly. Checks the digest, magic, version and
/// structure; not which run the shard belongs to (see `check_header`).
pub fn decode_shard(bytes: &[u8]) -> Result<(ShardHeader, Vec<StoredEpisode>), EpisodesIoError> {
    if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
        return Err(EpisodesIoError::BadMagic);
    }
    const FIXED: usize = 8 + 4 + 8;
    if bytes.len() < FIXED {
        return Err(EpisodesIoError::Truncated {
            at: bytes.len(),
            needed: FIXED - bytes.len(),
        });
    }
    let version = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
    if version != FORMAT_VERSION {
        return Err(EpisodesIoError::Version { found: version });
    }
    let mut len = [0u8; 8];
    len.copy_from_slice(&bytes[12..20]);
    let declared = u64::from_le_bytes(len);
    let actual = bytes.len() as u64;
    if declared > actual {
        return Err(EpisodesIoError::Truncated {
            at: bytes.len(),
            needed: (declared - actual).try_into().unwrap_or(usize::MAX),
        });
    }
    if declared < actual || actual < (FIXED + 32) as u64 {
        return Err(EpisodesIoError::Corrupt(format!(
            "file has {actual} bytes, its header says {declared}"
        )));
    }
    let (body, digest) = bytes.split_at(bytes.len() - 32);
    if sha256(body) != digest {
        return Err(EpisodesIoError::Corrupt("checksum mismatch (damaged file)".into()));
    }
    parse_body(body)
}

fn parse_body(body: &[u8]) -> Result<(ShardHeader, Vec<StoredEpisode>), EpisodesIoError> {
    let mut r = Reader { b: body, at: 20 };
    let key_len = r.count(1)?;
    let key = String::from_utf8(r.take(key_len)?.to_vec())
        .map_err(|_| EpisodesIoError::Corrupt("config key is not UTF-8".into()))?;
    let iteration = r.u64()?;
    let shard_index = r.u32()?;
    let shard_count = r.u32()?;
    let episodes_per_iteration = r.u64()?;
    let mut weights_sha256 = [0u8; 32];
    weights_sha256.copy_from_slice(r.take(32)?);
    let n = r.count(8)?;
    let mut indices = Vec::with_capacity(n);
    for _ in 0..n {
        indices.push(r.u64()?);
    }
    let mut episodes = Vec::with_capacity(n);
    for _ in 0..n {
        let end = match r.u8()? {
            0 => EpisodeEnd::Violation,
            1 => EpisodeEnd::TimeLimit,
            v => return Err(EpisodesIoError::Corrupt(format!("episode end {v}"))),
        };
        let collided = r.bool("collided")?;
        let offroad = r.bool("offroad")?;
        let progress_m = f64::from_bits(r.u64()?);
        let reward = f64::from_bits(r.u64()?);
        // A step is at least 6 length prefixes + cv + action/reward/cost/acting/label.
        let n_steps = r.count(6 * 4 + 8 + 17)?;
        let mut steps = Vec::with_capacity(n_steps);
        for _ in 0..n_steps {
            let ego = r.f32s()?;
            let agents = r.f32s()?;
            let agent_mask = r.f32s()?;
            let map = r.f32s()?;
            let map_mask = r.f32s()?;
            let cv = [r.f32()?, r.f32()?];
            let features = r.f32s()?;
            let action = r.u32()? as usize;
            let reward = r.f32()?;
            let cost = r.f32()?;
            let acting = match r.u8()? {
                0 => Acting::Task,
                1 => Acting::Recovery,
                v => return Err(EpisodesIoError::Corrupt(format!("acting head {v}"))),
            };
            let label = match r.u32()? {
                u32::MAX => None,
                l => Some(l as usize),
            };
            steps.push(StoredStep {
                state: Encoded {
                    ego,
                    agents,
                    agent_mask,
                    map,
                    map_mask,
                    cv,
                },
                features,
                action,
                reward,
                cost,
                acting,
                label,
            });
        }
        episodes.push(StoredEpisode {
            steps,
            end,
            collided,
            offroad,
            progress_m,
            reward,
        });
    }
    if r.at != body.len() {
        return Err(EpisodesIoError::Corrupt(format!(
            "{} byte(s) after the last episode",
            body.len() - r.at
        )));
    }
    Ok((
        ShardHeader {
            key,
            iteration,
            shard_index,
            shard_count,
            episodes_per_iteration,
            weights_sha256,
            indices,
        },
        episodes,
    ))
}

/// What the learner expects of one shard file.
#[derive(Clone, Debug)]
pub struct Expected<'a> {
    pub cfg: &'a CimrlConfig,
    pub key: &'a str,
    pub iteration: u64,
    pub shard_index: u32,
    pub shard_count: u32,
    pub weights_sha256: [u8; 32],
}

/// Checks that a decoded shard is the one asked for: same config key,
/// iteration, shard, weights, exactly the episodes the partition gives it,
/// and episodes whose arrays fit the config (what the update's tensors
/// will assume).
pub fn check_shard(h: &ShardHeader, episodes: &[StoredEpisode], x: &Expected) -> Result<(), EpisodesIoError> {
    if h.key != x.key {
        return Err(EpisodesIoError::ForeignKey {
            expected: x.key.to_string(),
            found: h.key.clone(),
        });
    }
    if h.iteration != x.iteration {
        return Err(EpisodesIoError::ForeignIteration {
            expected: x.iteration,
            found: h.iteration,
        });
    }
    if (h.shard_index, h.shard_count) != (x.shard_index, x.shard_count) {
        return Err(EpisodesIoError::ForeignShard {
            expected_index: x.shard_index,
            expected_count: x.shard_count,
            found_index: h.shard_index,
            found_count: h.shard_count,
        });
    }
    if h.weights_sha256 != x.weights_sha256 {
        return Err(EpisodesIoError::ForeignWeights {
            expected: hex(&x.weights_sha256),
            found: hex(&h.weights_sha256),
        });
    }
    let want = shard_episodes(x.cfg, x.shard_index, x.shard_count);
    if h.episodes_per_iteration != x.cfg.episodes_per_iteration as u64 || h.indices != want {
        return Err(EpisodesIoError::Mismatch(format!(
            "episode indices {:?} of {}, the partition gives this shard {:?} of {}",
            h.indices, h.episodes_per_iteration, want, x.cfg.episodes_per_iteration
        )));
    }
    for (i, e) in h.indices.iter().zip(episodes) {
        check_episode(e, x.cfg).map_err(|m| EpisodesIoError::Mismatch(format!("episode {i}: {m}")))?;
    }
    Ok(())
}

/// Why a stored episode does not fit the config's encoder or candidates.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EpisodeShapeError {
    #[error("step {step}: {what} has {got} values, the encoder makes {want}")]
    StateSize {
        step: usize,
        what: &'static str,
        got: usize,
        want: usize,
    },
    #[error(
        "step {step}: {features} feature values / action {action} (or its imitation label) do not fit 1..={max_candidates} candidates of {cand_dim}",
        cand_dim = CAND_DIM
    )]
    Candidates {
        step: usize,
        features: usize,
        action: usize,
        max_candidates: usize,
    },
}

/// The array sizes and action ranges the update relies on.
pub fn check_episode(e: &StoredEpisode, cfg: &CimrlConfig) -> Result<(), EpisodeShapeError> {
    let enc = &cfg.encoder;
    let (k, l) = (enc.max_agents, enc.max_polylines);
    for (t, s) in e.steps.iter().enumerate() {
        let st = &s.state;
        for (what, got, want) in [
            ("ego", st.ego.len(), enc.ego_dim()),
            ("agents", st.agents.len(), k * enc.agent_dim()),
            ("agent_mask", st.agent_mask.len(), k),
            ("map", st.map.len(), l * enc.map_dim()),
            ("map_mask", st.map_mask.len(), l),
        ] {
            if got != want {
                return Err(EpisodeShapeError::StateSize {
                    step: t,
                    what,
                    got,
                    want,
                });
            }
        }
        let n = s.features.len() / CAND_DIM;
        if s.features.len() % CAND_DIM != 0
            || n == 0
            || n > cfg.max_candidates
            || s.action >= n
            || s.label.is_some_and(|l| l >= n)
        {
            return Err(EpisodeShapeError::Candidates {
                step: t,
                features: s.features.len(),
                action: s.action,
                max_candidates: cfg.max_candidates,
            });
        }
    }
    Ok(())
}

/// Writes a shard atomically (temporary file + rename): a file under its
/// final name is always complete, which is what the learner polls for.
pub fn write_shard_file(path: &Path, header: &ShardHeader, episodes: &[StoredEpisode]) -> Result<u64, EpisodesIoError> {
    let bytes = encode_shard(header, episodes)?;
    crate::bc::train::write_atomic(path, &bytes).map_err(|e| match e {
        crate::LearnError::Io { path, source } => EpisodesIoError::Io { path, source },
        other => EpisodesIoError::Io {
            path: path.to_path_buf(),
            source: std::io::Error::other(other.to_string()),
        },
    })?;
    Ok(bytes.len() as u64)
}

/// Reads and checks one shard file.
pub fn read_shard_file(path: &Path, x: &Expected) -> Result<Vec<StoredEpisode>, EpisodesIoError> {
    let bytes = harness_core::fsio::read_bounded(path, harness_core::fsio::MAX_CHECKPOINT_BYTES).map_err(|source| {
        EpisodesIoError::Io {
            path: path.to_path_buf(),
            source,
        }
    })?;
    let (h, eps) = decode_shard(&bytes)?;
    check_shard(&h, &eps, x)?;
    Ok(eps)
}

/// Puts the shards of one iteration (in shard order 0..N) back into
/// episode order. Each shard's episodes are its `shard_episodes`.
pub fn assemble(cfg: &CimrlConfig, shards: Vec<Vec<StoredEpisode>>) -> Result<Vec<StoredEpisode>, EpisodesIoError> {
    let count = shards.len() as u32;
    let mut slots: Vec<Option<StoredEpisode>> = (0..cfg.episodes_per_iteration).map(|_| None).collect();
    for (k, eps) in shards.into_iter().enumerate() {
        let idx = shard_episodes(cfg, k as u32, count);
        if idx.len() != eps.len() {
            return Err(EpisodesIoError::Mismatch(format!(
                "shard {k}/{count} holds {} episodes, owns {}",
                eps.len(),
                idx.len()
            )));
        }
        for (i, e) in idx.into_iter().zip(eps) {
            slots[i as usize] = Some(e);
        }
    }
    slots
        .into_iter()
        .enumerate()
        .map(|(i, e)| e.ok_or_else(|| EpisodesIoError::Mismatch(format!("episode {i} is in no shard"))))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn episode(seed: u32, n_steps: usize, cfg: &CimrlConfig) -> StoredEpisode {
        let enc = &cfg.encoder;
        let f = |i: usize| f32::from_bits(0x3f80_0000 ^ (seed.wrapping_mul(2654435761) ^ i as u32));
        let v = |n: usize, o: usize| (0..n).map(|i| f(i + o)).collect::<Vec<f32>>();
        let k = enc.max_agents;
        let l = enc.max_polylines;
        StoredEpisode {
            steps: (0..n_steps)
                .map(|t| StoredStep {
                    state: Encoded {
                        ego: v(enc.ego_dim(), t),
                        agents: v(k * enc.agent_dim(), t + 1),
                        agent_mask: v(k, t + 2),
                        map: v(l * enc.map_dim(), t + 3),
                        map_mask: v(l, t + 4),
                        cv: [f(t), -0.0],
                    },
                    features: v(3 * CAND_DIM, t + 5),
                    action: t % 3,
                    reward: 0.1 * t as f32,
                    cost: (t == n_steps - 1) as u8 as f32,
                    acting: if t % 2 == 0 { Acting::Task } else { Acting::Recovery },
                    label: if t % 4 == 3 { None } else { Some((t + 1) % 3) },
                })
                .collect(),
            end: if seed % 2 == 0 {
                EpisodeEnd::TimeLimit
            } else {
                EpisodeEnd::Violation
            },
            collided: seed % 3 == 0,
            offroad: true,
            progress_m: 12.345_678_901 * seed as f64,
            reward: f64::from_bits(0x3ff0_0000_0000_0001),
        }
    }

    fn cfg() -> CimrlConfig {
        CimrlConfig {
            episodes_per_iteration: 20,
            ..CimrlConfig::default()
        }
    }

    fn header(cfg: &CimrlConfig, k: u32, n: u32) -> ShardHeader {
        ShardHeader {
            key: "abc".into(),
            iteration: 4,
            shard_index: k,
            shard_count: n,
            episodes_per_iteration: cfg.episodes_per_iteration as u64,
            weights_sha256: sha256(b"w"),
            indices: shard_episodes(cfg, k, n),
        }
    }

    fn expected(cfg: &CimrlConfig, k: u32, n: u32) -> Expected<'_> {
        Expected {
            cfg,
            key: "abc",
            iteration: 4,
            shard_index: k,
            shard_count: n,
            weights_sha256: sha256(b"w"),
        }
    }

    fn same(a: &StoredEpisode, b: &StoredEpisode) -> bool {
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        a.end == b.end
            && a.collided == b.collided
            && a.offroad == b.offroad
            && a.progress_m.to_bits() == b.progress_m.to_bits()
            && a.reward.to_bits() == b.reward.to_bits()
            && a.steps.len() == b.steps.len()
            && a.steps.iter().zip(&b.steps).all(|(s, t)| {
                bits(&s.state.flat()) == bits(&t.state.flat())
                    && bits(&s.features) == bits(&t.features)
                    && (s.action, s.acting, s.label) == (t.action, t.acting, t.label)
                    && (s.reward.to_bits(), s.cost.to_bits()) == (t.reward.to_bits(), t.cost.to_bits())
            })
    }

    #[test]
    fn the_partition_covers_every_episode_once_in_whole_chunks() {
        let c = cfg();
        for n in [1u32, 2, 3, 5] {
            let mut all: Vec<u64> = (0..n).flat_map(|k| shard_episodes(&c, k, n)).collect();
            all.sort();
            assert_eq!(all, (0..20).collect::<Vec<u64>>());
        }
        // 20 episodes = chunks 0..8, 8..16, 16..20; chunk c to shard c mod 2.
        assert_eq!(shard_episodes(&c, 0, 2), (0..8).chain(16..20).collect::<Vec<u64>>());
        assert_eq!(shard_episodes(&c, 1, 2), (8..16).collect::<Vec<u64>>());
        assert!(shard_episodes(&c, 4, 5).is_empty(), "more shards than chunks");
    }

    #[test]
    fn a_shard_reads_back_bit_for_bit() {
        let c = cfg();
        let h = header(&c, 1, 2);
        let eps: Vec<StoredEpisode> = (0..h.indices.len()).map(|i| episode(i as u32, 3 + i, &c)).collect();
        let bytes = encode_shard(&h, &eps).unwrap();
        let (h2, eps2) = decode_shard(&bytes).unwrap();
        assert_eq!(h2, h);
        assert_eq!(eps2.len(), eps.len());
        assert!(eps.iter().zip(&eps2).all(|(a, b)| same(a, b)));
        check_shard(&h2, &eps2, &expected(&c, 1, 2)).unwrap();
        // Re-encoding gives the same bytes.
        assert_eq!(encode_shard(&h2, &eps2).unwrap(), bytes);
        // Through a file, atomically.
        let dir = std::env::temp_dir().join(format!("harness-episodes-io-{}", std::process::id()));
        let path = dir.join(shard_file_name(4, 1, 2));
        write_shard_file(&path, &h, &eps).unwrap();
        let back = read_shard_file(&path, &expected(&c, 1, 2)).unwrap();
        assert!(eps.iter().zip(&back).all(|(a, b)| same(a, b)));
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 1, "no temporary file left: {names:?}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn bad_files_are_typed_errors() {
        let c = cfg();
        let h = header(&c, 0, 2);
        let eps: Vec<StoredEpisode> = (0..h.indices.len()).map(|i| episode(i as u32, 2, &c)).collect();
        let bytes = encode_shard(&h, &eps).unwrap();
        // Every truncation is an error, never a panic.
        for cut in [0, 3, 7] {
            assert!(matches!(
                decode_shard(&bytes[..cut]).unwrap_err(),
                EpisodesIoError::BadMagic
            ));
        }
        for cut in [8, 12, 19, 20, 40, bytes.len() / 2, bytes.len() - 33, bytes.len() - 1] {
            let e = decode_shard(&bytes[..cut]).unwrap_err();
            assert!(matches!(e, EpisodesIoError::Truncated { .. }), "cut {cut}: {e}");
        }
        let mut long = bytes.clone();
        long.push(0);
        assert!(matches!(decode_shard(&long).unwrap_err(), EpisodesIoError::Corrupt(_)));
        let mut bad = bytes.clone();
        bad[0] = b'X';
        assert!(matches!(decode_shard(&bad).unwrap_err(), EpisodesIoError::BadMagic));
        let mut bad = bytes.clone();
        bad[8] = 9;
        assert!(matches!(
            decode_shard(&bad).unwrap_err(),
            EpisodesIoError::Version { found: 9 }
        ));
        // A flipped bit anywhere in the body: the digest catches it.
        for at in [20, bytes.len() / 3, bytes.len() - 40] {
            let mut bad = bytes.clone();
            bad[at] ^= 0x10;
            assert!(
                matches!(decode_shard(&bad).unwrap_err(), EpisodesIoError::Corrupt(_)),
                "at {at}"
            );
        }
        // A huge length with a valid digest fails before allocating.
        let mut bad = bytes[..bytes.len() - 32].to_vec();
        bad[20..24].copy_from_slice(&u32::MAX.to_le_bytes());
        let d = sha256(&bad);
        bad.extend_from_slice(&d);
        assert!(matches!(
            decode_shard(&bad).unwrap_err(),
            EpisodesIoError::Truncated { .. }
        ));
        // Foreign shards.
        let (h2, eps2) = decode_shard(&bytes).unwrap();
        let x = expected(&c, 0, 2);
        let e = check_shard(
            &h2,
            &eps2,
            &Expected {
                key: "other",
                ..x.clone()
            },
        )
        .unwrap_err();
        assert!(matches!(e, EpisodesIoError::ForeignKey { .. }), "{e}");
        let e = check_shard(
            &h2,
            &eps2,
            &Expected {
                iteration: 5,
                ..x.clone()
            },
        )
        .unwrap_err();
        assert!(
            matches!(e, EpisodesIoError::ForeignIteration { expected: 5, found: 4 }),
            "{e}"
        );
        let e = check_shard(
            &h2,
            &eps2,
            &Expected {
                shard_index: 1,
                ..x.clone()
            },
        )
        .unwrap_err();
        assert!(matches!(e, EpisodesIoError::ForeignShard { .. }), "{e}");
        let e = check_shard(
            &h2,
            &eps2,
            &Expected {
                weights_sha256: sha256(b"v"),
                ..x.clone()
            },
        )
        .unwrap_err();
        assert!(matches!(e, EpisodesIoError::ForeignWeights { .. }), "{e}");
        // Arrays that do not fit the encoder.
        let small = CimrlConfig {
            encoder: crate::encoding::EncoderConfig {
                max_agents: 2,
                ..c.encoder.clone()
            },
            ..c.clone()
        };
        let e = check_shard(&h2, &eps2, &Expected { cfg: &small, ..x }).unwrap_err();
        assert!(matches!(e, EpisodesIoError::Mismatch(_)), "{e}");
    }

    #[test]
    fn shards_assemble_in_episode_order() {
        let c = cfg();
        let shards: Vec<Vec<StoredEpisode>> = (0..3u32)
            .map(|k| {
                shard_episodes(&c, k, 3)
                    .into_iter()
                    .map(|i| episode(i as u32, 2, &c))
                    .collect()
            })
            .collect();
        let all = assemble(&c, shards).unwrap();
        assert_eq!(all.len(), 20);
        for (i, e) in all.iter().enumerate() {
            assert!(same(e, &episode(i as u32, 2, &c)), "episode {i}");
        }
        assert!(assemble(&c, vec![Vec::new(), Vec::new()]).is_err());
    }
}
