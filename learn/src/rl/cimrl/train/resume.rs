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
}

impl Trainer {
    pub(super) fn partial_files(final_path: &Path) -> PartialFiles {
        PartialFiles::beside(final_path, "online")
    }

    pub(super) fn save_partial(&self, final_path: &Path) -> Result<(), LearnError> {
        let m = PartialMeta {
            iteration: self.iteration,
            log_alpha_task: self.log_alpha_task,
            log_alpha_recov: self.log_alpha_recov,
            curve: self.curve.clone(),
            env_steps: self.env_steps,
            updates: self.updates,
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
        Ok(true)
    }
}
