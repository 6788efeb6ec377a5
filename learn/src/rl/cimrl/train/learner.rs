//! The learner half of training (`Learner`): ingesting an iteration's
//! episodes into the FIFO buffer, the updates, evaluations and partial
//! checkpoints, and the weights handed to (possibly remote) collectors.

use super::{StoredEpisode, Trained, Trainer, UpdateStats};
use crate::LearnError;
use crate::rl::candidates::Priors;
use crate::rl::cimrl::{CimrlAgent, CimrlConfig, CimrlPolicy};
use crate::rl::env::{EvalStats, evaluate, validation_score};
use crate::rl::nn::{load_module, module_bytes};
use crate::rl::targets::{Acting, EpisodeEnd};
use burn::optim::{AdamConfig, ModuleOptimizer};
use burn::prelude::*;
use harness_core::Scene;
use harness_core::rng::{HarnessRng, mix, rng_from_seed};
use rand::Rng;
use std::path::{Path, PathBuf};

/// What one learner iteration reports (the progress line).
#[derive(Clone, Copy, Debug)]
pub struct IterationReport {
    /// Iterations done after this one.
    pub iteration: usize,
    pub train_reward: f64,
    pub train_collision: f64,
    pub recovery_share: f64,
    /// NaN when the iteration had no evaluation.
    pub eval_collision: f64,
}

/// The learner half of training: everything of an iteration except the
/// collection. `train` drives it with local collection; `harness learn`
/// publishes `weights_for_iteration` to actor processes and ingests the
/// episodes they send back. Both go through `ingest_and_update`, so given
/// the same episodes the two produce the same bytes.
pub struct Learner {
    pub(super) tr: Trainer,
    optim: ModuleOptimizer,
    batch_rng: HarnessRng,
    eval_scenes: Vec<Scene>,
    checkpoint: Option<PathBuf>,
    resumed_from: Option<usize>,
}

impl Learner {
    /// A fresh learner, or one continued from the partial checkpoint
    /// beside `checkpoint` (same key) when there is one.
    pub fn new(cfg: &CimrlConfig, checkpoint: Option<&Path>) -> Result<Self, LearnError> {
        cfg.check()?;
        let mut tr = Trainer::new(cfg.clone())?;
        let resumed_from = match checkpoint {
            Some(p) if tr.try_resume(p)? => Some(tr.iteration),
            _ => None,
        };
        let eval_scenes = tr.eval_scenes();
        let batch_rng = rng_from_seed(mix(&[cfg.seed, 0xC1A1, tr.iteration as u64]));
        Ok(Self {
            tr,
            optim: AdamConfig::new().init(),
            batch_rng,
            eval_scenes,
            checkpoint: checkpoint.map(Path::to_path_buf),
            resumed_from,
        })
    }

    pub fn cfg(&self) -> &CimrlConfig {
        &self.tr.cfg
    }

    /// The next iteration to collect (iterations done so far).
    pub fn iteration(&self) -> usize {
        self.tr.iteration
    }

    pub fn done(&self) -> bool {
        self.tr.iteration >= self.tr.cfg.iterations
    }

    pub fn resumed_from(&self) -> Option<usize> {
        self.resumed_from
    }

    /// The weights that collect iteration `it` (burnpack bytes of the online
    /// network on the inference device; `load_module` into `cfg.net()`
    /// gives back the collection policy's network exactly). Only the
    /// current iteration's weights exist.
    pub fn weights_for_iteration(&self, it: usize) -> Result<Vec<u8>, LearnError> {
        if it != self.tr.iteration {
            return Err(LearnError::Config(format!(
                "weights of iteration {it} asked for; the learner is at iteration {}",
                self.tr.iteration
            )));
        }
        module_bytes(&self.tr.online_for_inference())
    }

    /// Collects the current iteration in this process (what `train` does).
    pub fn collect_local(&mut self, priors_for: &dyn Fn() -> Priors) -> Result<Vec<StoredEpisode>, LearnError> {
        self.tr.collect_iteration(priors_for)
    }

    /// Adds time spent waiting for remote collection to the collection
    /// clock (the env-steps-per-second figure).
    pub fn add_collect_secs(&mut self, secs: f64) {
        self.tr.collect_secs += secs;
    }

    /// Iteration `it`'s episodes (all `episodes_per_iteration` of them, in
    /// episode order) into the FIFO buffer, then the updates, the
    /// evaluation when due and the partial checkpoint when due.
    pub fn ingest_and_update(
        &mut self,
        it: usize,
        eps: Vec<StoredEpisode>,
        priors_for: &dyn Fn() -> Priors,
    ) -> Result<IterationReport, LearnError> {
        let cfg = self.tr.cfg.clone();
        if it != self.tr.iteration || self.done() {
            return Err(LearnError::Config(format!(
                "episodes of iteration {it} offered; the learner is at iteration {} of {}",
                self.tr.iteration, cfg.iterations
            )));
        }
        if eps.len() != cfg.episodes_per_iteration {
            return Err(LearnError::Config(format!(
                "iteration {it}: {} episodes offered, an iteration has {}",
                eps.len(),
                cfg.episodes_per_iteration
            )));
        }
        let tr = &mut self.tr;
        tr.env_steps += eps
            .iter()
            .map(|e| e.steps.len() as u64 - (e.end == EpisodeEnd::TimeLimit) as u64)
            .sum::<u64>();
        let n = eps.len().max(1) as f64;
        let train_reward = eps.iter().map(|e| e.reward).sum::<f64>() / n;
        let train_collision = eps.iter().filter(|e| e.collided).count() as f64 / n;
        let train_offroad = eps.iter().filter(|e| e.offroad).count() as f64 / n;
        let steps: usize = eps.iter().map(|e| e.steps.len()).sum();
        let recov = eps
            .iter()
            .flat_map(|e| e.steps.iter())
            .filter(|s| s.acting == Acting::Recovery)
            .count() as f64
            / steps.max(1) as f64;
        // How often the collecting policy took the imitation label.
        let (labelled, agreed) = eps
            .iter()
            .flat_map(|e| e.steps.iter())
            .filter_map(|s| s.label.map(|l| l == s.action))
            .fold((0usize, 0usize), |(n, a), took| (n + 1, a + took as usize));
        let agreement = agreed as f64 / labelled.max(1) as f64;
        for e in eps {
            if tr.buffer.len() == cfg.buffer_episodes {
                tr.buffer.pop_front();
            }
            tr.buffer.push_back(e);
        }
        let mut last = UpdateStats {
            risk_violations: f64::NAN,
            risk_others: f64::NAN,
            ..UpdateStats::default()
        };
        let (mut seen_v, mut seen_o) = (Vec::new(), Vec::new());
        if tr.iteration + 1 >= cfg.warmup_iterations {
            for _ in 0..cfg.updates_per_iteration {
                let picks: Vec<usize> = (0..cfg.batch_episodes.min(tr.buffer.len()))
                    .map(|_| (self.batch_rng.next_u64() % tr.buffer.len() as u64) as usize)
                    .collect();
                let buffer = std::mem::take(&mut tr.buffer);
                let chosen: Vec<&StoredEpisode> = picks.iter().map(|&i| &buffer[i]).collect();
                let r = tr.update(&chosen, &mut self.optim);
                tr.buffer = buffer;
                last = r?;
                if last.risk_violations.is_finite() {
                    seen_v.push(last.risk_violations);
                }
                seen_o.push(last.risk_others);
            }
            let mean = |v: &[f64]| {
                if v.is_empty() {
                    f64::NAN
                } else {
                    v.iter().sum::<f64>() / v.len() as f64
                }
            };
            last.risk_violations = mean(&seen_v);
            last.risk_others = mean(&seen_o);
        }
        tr.iteration += 1;
        let (e, score) = if tr.iteration % cfg.eval_every == 0 || tr.iteration == cfg.iterations {
            let net = tr.online.valid();
            let agent = CimrlAgent::new("cimrl", CimrlPolicy::new(net.clone(), cfg.clone(), priors_for()));
            let e = evaluate(&agent, &self.eval_scenes, tr.sim(), cfg.seed)?;
            let score = validation_score(&e);
            if score.is_finite() && tr.best.as_ref().is_none_or(|(b, _, _)| score < *b) {
                tr.best = Some((score, tr.iteration, net));
            }
            (e, score)
        } else {
            (EvalStats::NONE, f64::NAN)
        };
        tr.curve.push(vec![
            tr.iteration as f64,
            tr.env_steps as f64,
            tr.updates as f64,
            train_reward,
            train_collision,
            train_offroad,
            recov,
            last.task,
            last.risk,
            tr.log_alpha_task.exp(),
            tr.log_alpha_recov.exp(),
            e.collision,
            e.offroad,
            e.progress,
            e.log_ade,
            e.stuck,
            score,
            last.risk_violations,
            last.risk_others,
            last.imitation,
            agreement,
        ]);
        if tr.iteration % cfg.checkpoint_every == 0 && tr.iteration < cfg.iterations {
            self.save_partial()?;
        }
        Ok(IterationReport {
            iteration: self.tr.iteration,
            train_reward,
            train_collision,
            recovery_share: recov,
            eval_collision: e.collision,
        })
    }

    /// Writes the resumable partial checkpoint now (no-op without a
    /// checkpoint path or once training is done).
    pub fn save_partial(&self) -> Result<(), LearnError> {
        match &self.checkpoint {
            Some(p) if !self.done() => self.tr.save_partial(p),
            _ => Ok(()),
        }
    }

    /// (validation score, iteration) of the network `finish` keeps when
    /// `select_best` keeps the best evaluated one.
    pub fn kept(&self) -> Option<(f64, usize)> {
        match &self.tr.best {
            Some((score, iteration, _)) if self.tr.cfg.select_best => Some((*score, *iteration)),
            _ => None,
        }
    }

    /// The result (the best evaluated network with `select_best`, else the
    /// last); removes the partial checkpoint when training is done.
    pub fn finish(self) -> Trained {
        let mut tr = self.tr;
        if let Some(p) = &self.checkpoint
            && tr.iteration >= tr.cfg.iterations
        {
            Trainer::partial_files(p).remove();
            let _ = std::fs::remove_file(Trainer::best_file(p));
        }
        let net = match tr.best.take() {
            Some((_, _, net)) if tr.cfg.select_best => net,
            _ => tr.online.valid(),
        };
        Trained {
            net,
            curve: tr.curve,
            env_steps: tr.env_steps,
            updates: tr.updates,
            env_steps_per_second: tr.env_steps as f64 / tr.collect_secs.max(1e-9),
            updates_per_second: tr.updates as f64 / tr.update_secs.max(1e-9),
            resumed_from: self.resumed_from,
        }
    }
}

/// The collection policy of published weights (the bytes of
/// `Learner::weights_for_iteration`): the same network, bit for bit, as the
/// learner's own collection would use.
pub fn policy_from_weights(cfg: &CimrlConfig, bytes: Vec<u8>, priors: Priors) -> Result<CimrlPolicy, LearnError> {
    let net = load_module(cfg.net().init(0, &Device::flex()), bytes)?;
    Ok(CimrlPolicy::new(net, cfg.clone(), priors))
}

/// The progress line of an iteration.
pub fn progress_message(r: &IterationReport) -> String {
    format!(
        "return {:.2} collision {:.0}% recovery {:.0}%{}",
        r.train_reward,
        100.0 * r.train_collision,
        100.0 * r.recovery_share,
        if r.eval_collision.is_finite() {
            format!(" | eval collision {:.1}%", 100.0 * r.eval_collision)
        } else {
            String::new()
        }
    )
}
