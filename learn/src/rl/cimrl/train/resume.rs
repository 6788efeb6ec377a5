//! The resumable partial checkpoint of a trainer: online and target
//! weights, temperatures, iteration, curve and counters, written beside
//! the final checkpoint path and picked up by a restarted run of the same
//! key.

use super::Trainer;
use crate::LearnError;
use crate::rl::nn::{Curve, PartialFiles, load_module};
use burn::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The resumable part of a trainer.
#[derive(Serialize, Deserialize)]
struct PartialMeta {
    iteration: usize,
    log_alpha_task: f64,
    log_alpha_recov: f64,
    curve: Curve,
    env_steps: u64,
    updates: u64,
    /// Validation score and iteration of the best evaluated network (its
    /// weights in `<stem>.partial.best.bpk`).
    best: Option<(f64, usize)>,
}

impl Trainer {
    pub(super) fn partial_files(final_path: &Path) -> PartialFiles {
        PartialFiles::beside(final_path, "online")
    }

    pub(super) fn best_file(final_path: &Path) -> std::path::PathBuf {
        let base = final_path.with_extension("").to_string_lossy().to_string();
        format!("{base}.partial.best.bpk").into()
    }

    pub(super) fn save_partial(&self, final_path: &Path) -> Result<(), LearnError> {
        // The best network first: the metadata that points at it is the
        // last file written, so a crash in between leaves the older pair.
        if let Some((_, _, net)) = &self.best {
            crate::bc::train::write_atomic(&Self::best_file(final_path), &crate::rl::nn::module_bytes(net)?)?;
        }
        let m = PartialMeta {
            iteration: self.iteration,
            log_alpha_task: self.log_alpha_task,
            log_alpha_recov: self.log_alpha_recov,
            curve: self.curve.clone(),
            env_steps: self.env_steps,
            updates: self.updates,
            best: self.best.as_ref().map(|(s, i, _)| (*s, *i)),
        };
        Self::partial_files(final_path).save(&self.online.valid(), &self.target, &m)
    }

    /// Continues from a partial checkpoint of the same key, if one exists.
    pub(super) fn try_resume(&mut self, final_path: &Path) -> Result<bool, LearnError> {
        let Some((on_b, tg_b, m)) = Self::partial_files(final_path).load::<PartialMeta>()? else {
            return Ok(false);
        };
        let net = self.cfg.net();
        self.online = load_module(net.init(0, &self.device), on_b)?;
        self.target = load_module(net.init(0, &Device::flex()), tg_b)?;
        self.iteration = m.iteration;
        self.log_alpha_task = m.log_alpha_task;
        self.log_alpha_recov = m.log_alpha_recov;
        self.curve = m.curve;
        self.env_steps = m.env_steps;
        self.updates = m.updates;
        if let Some((score, iteration)) = m.best {
            let path = Self::best_file(final_path);
            let bytes = harness_core::fsio::read_bounded(&path, harness_core::fsio::MAX_CHECKPOINT_BYTES)
                .map_err(|source| LearnError::Io { path, source })?;
            self.best = Some((score, iteration, load_module(net.init(0, &Device::flex()), bytes)?));
        }
        Ok(true)
    }
}
