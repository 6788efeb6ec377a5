//! `harness._harness.VecEnv`: a suite's scenes as N independent copies of
//! `harness_learn::rl::env::Env` (decision granularity, the suite's action
//! repeat or the caller's, log-playback traffic, the RL env's reward and
//! risk cost), stepped together on a private rayon pool with the GIL
//! released. The Gymnasium classes (`harness.VecEnv`, `harness.Env` in
//! `python/harness/`) are built on it: this file owns the stepping, the
//! two auto-reset modes, the episode statistics, the action checks and the
//! frames; the Python side owns the spaces and the info layout.
//!
//! Determinism: env `i`'s `k`-th episode plays scene `order[(k * N + i) %
//! S]`, where `order` is a permutation of the suite's S scenes drawn from
//! the seed (a `reset(scenes=...)` names episode 0's scenes instead); each
//! env is stepped and encoded on its own, results are gathered in env
//! order, so the bytes returned do not depend on the thread count.
//!
//! Auto-reset, Gymnasium's two modes:
//! - `next_step` (Gymnasium's default): the step that ends an episode
//!   returns that episode's last observation; the env's next `step`
//!   ignores its action, starts the next episode and returns its first
//!   observation with reward 0 and both flags false (`info["reset"]`).
//! - `same_step`: the step that ends an episode returns the next episode's
//!   first observation, with the finished one's last observation in
//!   `info["final_obs"]` (rows where `info["ended"]`).
//!
//! Episode statistics: each env also runs a metrics-only twin of its
//! simulation (same scene, same actions; the RL env keeps its simulator to
//! itself), finished when the episode ends, so `info` carries the suite
//! metrics of every finished episode (collision, offroad, log ADE, ...),
//! the numbers `harness run` reports for the same rollout.

use crate::convert::{self, ActionBounds, ActionError};
use harness::suite::Suite;
use harness_core::rng::splitmix64;
use harness_core::{Action, EpisodeMetrics, Scene, SceneGeometry, SimConfig, Simulation};
use harness_learn::encoding::{Encoded, EncoderConfig, encode_observation};
use harness_learn::rl::env::{Env, Outcome, RewardConfig};
use numpy::PyReadonlyArrayDyn;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// The error of a load stopped by Ctrl-C (never shown: Python raises
/// KeyboardInterrupt instead).
const CANCELLED: &str = "cancelled";

/// The scenes and their geometry, never mutated after construction. The
/// envs borrow from it (see `VecEnv`'s safety note).
pub struct Store {
    pub scenes: Vec<Scene>,
    pub geos: Vec<SceneGeometry>,
}

impl Store {
    /// Every scene of every source of the suite, in suite order, validated,
    /// built in parallel on the current rayon pool. Scenes without a single
    /// decision (too short to step) are left out. Stops early with
    /// `CANCELLED` once `cancel` is set (Ctrl-C while a big suite loads).
    pub fn from_suite(suite: &Suite, sim: SimConfig, cancel: &AtomicBool) -> Result<Self, String> {
        let mut scenes = Vec::new();
        for src in &suite.sources {
            let built: Vec<Result<Scene, String>> = (0..src.count())
                .into_par_iter()
                .map(|i| {
                    if cancel.load(Ordering::Relaxed) {
                        return Err(CANCELLED.to_string());
                    }
                    let s = src.scene(i).map_err(|e| format!("{}[{i}]: {e}", src.name))?;
                    s.validate().map_err(|m| format!("scene {} is malformed: {m}", s.id))?;
                    Ok(s)
                })
                .collect();
            // The first failure in scene order, whatever the thread count.
            for s in built {
                scenes.push(s?);
            }
        }
        if cancel.load(Ordering::Relaxed) {
            return Err(CANCELLED.to_string());
        }
        let geos: Vec<SceneGeometry> = scenes.par_iter().map(SceneGeometry::new).collect();
        let (scenes, geos): (Vec<Scene>, Vec<SceneGeometry>) = scenes
            .into_iter()
            .zip(geos)
            .filter(|(s, g)| !Simulation::new(s, g, sim).done())
            .unzip();
        if scenes.is_empty() {
            return Err(format!(
                "suite {} has no scene with a decision to make",
                suite.path.display()
            ));
        }
        Ok(Self { scenes, geos })
    }
}

/// Gymnasium's auto-reset modes (module doc).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Autoreset {
    NextStep,
    SameStep,
}

impl Autoreset {
    fn parse(s: &str) -> Result<Self, String> {
        match s {
            "next_step" | "NextStep" => Ok(Self::NextStep),
            "same_step" | "SameStep" => Ok(Self::SameStep),
            other => Err(format!(
                "autoreset must be \"next_step\" or \"same_step\", got {other:?}"
            )),
        }
    }

    fn name(self) -> &'static str {
        match self {
            Self::NextStep => "next_step",
            Self::SameStep => "same_step",
        }
    }
}

/// One env of the batch.
struct Slot {
    env: Env<'static>,
    /// The metrics-only twin (module doc); None once finished.
    twin: Option<Simulation<'static>>,
    scene: usize,
    /// Episodes this env has started (the k above).
    episode: u64,
    steps: u32,
    ret: f64,
    cost: f64,
    /// next_step mode: the episode ended at the last step; the next step
    /// starts the next one.
    ended: bool,
}

/// A deterministic permutation of 0..n from the seed (Fisher-Yates on a
/// SplitMix64 stream, so it does not depend on a rand version).
fn permutation(n: usize, seed: u64) -> Vec<usize> {
    let mut order: Vec<usize> = (0..n).collect();
    let mut state = splitmix64(seed ^ 0x5645_4345_4e56);
    for i in (1..n).rev() {
        state = splitmix64(state);
        let j = (state % (i as u64 + 1)) as usize;
        order.swap(i, j);
    }
    order
}

/// What the envs share while they step in parallel.
struct Shared<'s> {
    store: &'s Arc<Store>,
    order: &'s [usize],
    sim: SimConfig,
    reward: &'s RewardConfig,
    num_envs: usize,
}

impl Shared<'_> {
    /// The scene of env `env`'s `episode`-th episode.
    fn scene_for(&self, env: usize, episode: u64) -> usize {
        let s = self.order.len() as u64;
        self.order[((episode.wrapping_mul(self.num_envs as u64) + env as u64) % s) as usize]
    }

    /// A fresh episode on `scene`.
    fn slot_on(&self, scene: usize, episode: u64) -> Slot {
        let s: *const Scene = &self.store.scenes[scene];
        let g: *const SceneGeometry = &self.store.geos[scene];
        // SAFETY: see the note on `VecEnv::slots`: the pointees live in the
        // `Arc<Store>` that outlives every `Env` and `Simulation` made here.
        let (s, g): (&'static Scene, &'static SceneGeometry) = unsafe { (&*s, &*g) };
        Slot {
            env: Env::new(s, g, self.sim, self.reward.clone()),
            twin: Some(Simulation::new(s, g, self.sim)),
            scene,
            episode,
            steps: 0,
            ret: 0.0,
            cost: 0.0,
            ended: false,
        }
    }

    fn slot(&self, env: usize, episode: u64) -> Slot {
        self.slot_on(self.scene_for(env, episode), episode)
    }
}

/// A finished episode: its last observation (same_step only), return,
/// cost, length and suite metrics.
struct Finished {
    last_obs: Option<Encoded>,
    ret: f64,
    cost: f64,
    length: u32,
    metrics: EpisodeMetrics,
}

/// What one env's step produced, computed off the GIL.
struct StepOut {
    outcome: Outcome,
    sac_reward: f64,
    /// The scene the step was taken in (next_step resets: the new scene).
    scene: usize,
    /// next_step mode: this step started a new episode instead of acting.
    reset: bool,
    finished: Option<Finished>,
    obs: Encoded,
}

/// The batched environment (see the module doc and `harness.VecEnv`).
#[pyclass(module = "harness._harness", name = "VecEnv")]
pub struct VecEnv {
    // SAFETY: `slots` holds `Env<'static>` and `Simulation<'static>`
    // values that really borrow from `store`'s scenes and geometry. `store`
    // is an `Arc` owned here, its vectors are never resized or mutated
    // after construction (so the addresses are stable), and `slots` is
    // declared first, so it is dropped before `store`. No `Env` or
    // `Simulation` ever leaves this struct.
    slots: Vec<Slot>,
    store: Arc<Store>,
    order: Vec<usize>,
    sim: SimConfig,
    reward: RewardConfig,
    enc: EncoderConfig,
    autoreset: Autoreset,
    pool: rayon::ThreadPool,
    threads: usize,
    seed: u64,
}

impl VecEnv {
    fn shared(&self) -> Shared<'_> {
        Shared {
            store: &self.store,
            order: &self.order,
            sim: self.sim,
            reward: &self.reward,
            num_envs: self.slots.len().max(1),
        }
    }

    /// Every env back to its first episode, with the scene order of `seed`
    /// (and episode 0 on `scenes` when given).
    fn restart(&mut self, num_envs: usize, seed: u64, scenes: Option<&[usize]>) {
        self.seed = seed;
        self.order = permutation(self.store.scenes.len(), seed);
        let sh = Shared {
            num_envs,
            ..self.shared()
        };
        let fresh: Vec<Slot> = (0..num_envs)
            .map(|i| match scenes {
                Some(s) => sh.slot_on(s[i], 0),
                None => sh.slot(i, 0),
            })
            .collect();
        self.slots = fresh;
    }

    fn observations(&self) -> Vec<Encoded> {
        let (enc, slots) = (&self.enc, &self.slots);
        self.pool.install(|| {
            slots
                .par_iter()
                .map(|s| encode_observation(enc, &s.env.observation()))
                .collect()
        })
    }

    /// Executes one decision in every env (auto-resetting finished ones
    /// in the configured mode) and encodes the next observations, in
    /// parallel, in env order.
    fn advance(&mut self, actions: &[Action]) -> Vec<StepOut> {
        let n = self.slots.len();
        let Self {
            slots,
            store,
            order,
            sim,
            reward,
            enc,
            pool,
            autoreset,
            ..
        } = self;
        let sh = Shared {
            store,
            order,
            sim: *sim,
            reward,
            num_envs: n,
        };
        let mode = *autoreset;
        pool.install(|| {
            slots
                .par_iter_mut()
                .zip(actions.par_iter())
                .enumerate()
                .map(|(i, (slot, action))| {
                    if slot.ended {
                        *slot = sh.slot(i, slot.episode + 1);
                        return StepOut {
                            outcome: Outcome::default(),
                            sac_reward: 0.0,
                            scene: slot.scene,
                            reset: true,
                            finished: None,
                            obs: encode_observation(enc, &slot.env.observation()),
                        };
                    }
                    let scene = slot.scene;
                    let outcome = slot.env.step(action);
                    if let Some(twin) = slot.twin.as_mut() {
                        twin.apply(action);
                    }
                    let sac_reward = slot.env.scalar_reward(&outcome);
                    slot.ret += outcome.progress;
                    slot.cost += outcome.cost;
                    slot.steps += 1;
                    let mut finished = None;
                    if outcome.done || slot.env.done() {
                        let metrics = slot.twin.take().map(|t| t.finish().0).unwrap_or_default();
                        let mut fin = Finished {
                            last_obs: None,
                            ret: slot.ret,
                            cost: slot.cost,
                            length: slot.steps,
                            metrics,
                        };
                        match mode {
                            Autoreset::SameStep => {
                                fin.last_obs = Some(encode_observation(enc, &slot.env.observation()));
                                *slot = sh.slot(i, slot.episode + 1);
                            }
                            Autoreset::NextStep => slot.ended = true,
                        }
                        finished = Some(fin);
                    }
                    let obs = encode_observation(enc, &slot.env.observation());
                    StepOut {
                        outcome,
                        sac_reward,
                        scene,
                        reset: false,
                        finished,
                        obs,
                    }
                })
                .collect()
        })
    }

    fn info_scenes<'py>(&self, py: Python<'py>, scenes: &[usize]) -> PyResult<Bound<'py, PyDict>> {
        let info = PyDict::new(py);
        let ids: Vec<&str> = scenes.iter().map(|&k| self.store.scenes[k].id.as_str()).collect();
        info.set_item("scene_id", ids)?;
        info.set_item(
            "scene_index",
            convert::array(py, &[scenes.len()], scenes.iter().map(|&k| k as i64).collect())?,
        )?;
        Ok(info)
    }

    fn bounds(&self) -> ActionBounds {
        ActionBounds::SIM
    }
}

/// The most environments one `VecEnv` steps.
pub const MAX_NUM_ENVS: usize = 65_536;
/// The longest action repeat (steps of 0.1 s per decision).
pub const MAX_ACTION_REPEAT: usize = 100;

/// A float metric of finished episodes: values and where they are defined.
fn metric_f(outs: &[StepOut], f: impl Fn(&EpisodeMetrics) -> Option<f64>) -> (Vec<f64>, Vec<bool>) {
    outs.iter()
        .map(|o| match o.finished.as_ref().and_then(|x| f(&x.metrics)) {
            Some(v) => (v, true),
            None => (f64::NAN, false),
        })
        .unzip()
}

/// A yes/no metric of finished episodes: values and where they are defined.
fn metric_b(outs: &[StepOut], f: impl Fn(&EpisodeMetrics) -> Option<bool>) -> (Vec<bool>, Vec<bool>) {
    outs.iter()
        .map(|o| match o.finished.as_ref().and_then(|x| f(&x.metrics)) {
            Some(v) => (v, true),
            None => (false, false),
        })
        .unzip()
}

#[pymethods]
impl VecEnv {
    #[new]
    #[pyo3(signature = (suite_path, num_envs, seed = 0, threads = None, autoreset = "next_step", action_repeat = None))]
    fn new(
        py: Python<'_>,
        suite_path: std::path::PathBuf,
        num_envs: usize,
        seed: u64,
        threads: Option<usize>,
        autoreset: &str,
        action_repeat: Option<usize>,
    ) -> PyResult<Self> {
        // Each env holds a simulation and its observation buffers: a count
        // far past any machine's memory aborted the host process.
        if !(1..=MAX_NUM_ENVS).contains(&num_envs) {
            return Err(PyValueError::new_err(format!(
                "num_envs must be in 1..={MAX_NUM_ENVS}, got {num_envs}"
            )));
        }
        let threads = threads.unwrap_or(0);
        if threads > harness::runner::MAX_THREADS {
            return Err(PyValueError::new_err(format!(
                "threads must be at most {} (None = all cores)",
                harness::runner::MAX_THREADS
            )));
        }
        let autoreset = Autoreset::parse(autoreset).map_err(PyValueError::new_err)?;
        if let Some(r) = action_repeat
            && !(1..=MAX_ACTION_REPEAT).contains(&r)
        {
            return Err(PyValueError::new_err(format!(
                "action_repeat must be in 1..={MAX_ACTION_REPEAT} (steps of 0.1 s per decision), got {r}"
            )));
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| PyValueError::new_err(format!("cannot start {threads} threads: {e}")))?;
        // The suite loads on a thread of its own while this (the calling)
        // thread waits with the GIL released, waking every 50 ms for
        // signals: Ctrl-C raises KeyboardInterrupt promptly (the load stops
        // at its next scene) instead of after the whole corpus is built.
        let cancel = Arc::new(AtomicBool::new(false));
        let stop = cancel.clone();
        let work = move || -> (rayon::ThreadPool, Result<(Store, SimConfig), String>) {
            let loaded = pool.install(|| -> Result<_, String> {
                // Untrained: the env needs the suite's scenes and sim
                // settings, never its learned agents' checkpoints.
                let overrides = harness::Overrides {
                    mode: harness::BuildMode::Check,
                    ..Default::default()
                };
                let suite = harness::load_suite(&suite_path, &overrides).map_err(|e| e.to_string())?;
                let sim = SimConfig {
                    action_repeat: action_repeat.unwrap_or(suite.sim.action_repeat),
                    ..suite.sim
                };
                Ok((Store::from_suite(&suite, sim, &stop)?, sim))
            });
            (pool, loaded)
        };
        let handle = std::thread::Builder::new()
            .name("harness-vecenv-load".into())
            .spawn(work)
            .map_err(|e| pyo3::exceptions::PyRuntimeError::new_err(format!("cannot start the loader: {e}")))?;
        while !handle.is_finished() {
            py.detach(|| std::thread::sleep(std::time::Duration::from_millis(50)));
            if let Err(interrupt) = py.check_signals() {
                cancel.store(true, Ordering::Relaxed);
                let _ = py.detach(|| handle.join());
                return Err(interrupt);
            }
        }
        let (pool, loaded) = py
            .detach(|| handle.join())
            .map_err(|_| pyo3::exceptions::PyRuntimeError::new_err("loading the suite panicked"))?;
        let (store, sim) = loaded.map_err(PyValueError::new_err)?;
        let store = Arc::new(store);
        let mut me = Self {
            slots: Vec::new(),
            order: Vec::new(),
            store,
            sim,
            reward: RewardConfig::default(),
            enc: EncoderConfig::default(),
            autoreset,
            pool,
            threads,
            seed,
        };
        me.restart(num_envs, seed, None);
        Ok(me)
    }

    /// Number of envs in the batch.
    #[getter]
    fn num_envs(&self) -> usize {
        self.slots.len()
    }

    /// Number of distinct scenes the envs cycle through.
    #[getter]
    fn num_scenes(&self) -> usize {
        self.store.scenes.len()
    }

    /// Simulator steps (0.1 s) per decision.
    #[getter]
    fn action_repeat(&self) -> usize {
        self.sim.action_repeat
    }

    /// Worker threads (0 = all cores).
    #[getter]
    fn threads(&self) -> usize {
        self.threads
    }

    /// "next_step" or "same_step".
    #[getter]
    fn autoreset(&self) -> &'static str {
        self.autoreset.name()
    }

    /// The bounds of a (accel, curvature) action: ((lo, lo), (hi, hi)).
    #[getter]
    fn action_bounds(&self) -> ((f64, f64), (f64, f64)) {
        let b = self.bounds();
        ((-b.accel, -b.curvature), (b.accel, b.curvature))
    }

    /// Shape of each observation array for one env, by key.
    #[getter]
    fn single_obs_shapes<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for (k, s) in convert::OBS_KEYS.iter().zip(convert::obs_shapes(&self.enc, 1)) {
            d.set_item(*k, pyo3::types::PyTuple::new(py, &s[1..])?)?;
        }
        Ok(d)
    }

    /// Starts every env on its first episode (scene order drawn from
    /// `seed`, or the constructor's seed; `scenes`: the scene index of each
    /// env's first episode instead) -> (obs, info).
    #[pyo3(signature = (seed = None, scenes = None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<u64>,
        scenes: Option<Vec<usize>>,
    ) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyDict>)> {
        let n = self.slots.len();
        if let Some(s) = &scenes {
            if s.len() != n {
                return Err(PyValueError::new_err(format!(
                    "scenes must name one scene per env ({n}), got {}",
                    s.len()
                )));
            }
            if let Some((i, &k)) = s.iter().enumerate().find(|(_, k)| **k >= self.store.scenes.len()) {
                return Err(PyValueError::new_err(format!(
                    "env {i}: scene index {k} is out of range (the suite has {} scenes)",
                    self.store.scenes.len()
                )));
            }
        }
        let seed = seed.unwrap_or(self.seed);
        let encoded = py.detach(|| {
            self.restart(n, seed, scenes.as_deref());
            self.observations()
        });
        let obs = convert::obs_dict(py, &self.enc, n, convert::stack(&self.enc, encoded.iter()))?;
        let scenes: Vec<usize> = self.slots.iter().map(|s| s.scene).collect();
        Ok((obs, self.info_scenes(py, &scenes)?))
    }

    /// One decision for every env -> (obs, reward, terminated, truncated,
    /// info); `actions` is float (N, 2) within `action_bounds`, or
    /// (N, K, 3) ego-frame waypoints. `info` is flat: per-step arrays,
    /// `ended` (an episode ended at this step) with the finished episodes'
    /// statistics (`episode_return`, `episode_cost`, `episode_length`,
    /// `metrics`: name -> (values, defined)), `reset` (next_step: the env
    /// started a new episode instead of acting) and, in same_step mode,
    /// `final_obs` (the finished episodes' last observations, zero rows
    /// elsewhere).
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<(
        Bound<'py, PyDict>,
        Bound<'py, numpy::PyArrayDyn<f64>>,
        Bound<'py, numpy::PyArrayDyn<bool>>,
        Bound<'py, numpy::PyArrayDyn<bool>>,
        Bound<'py, PyDict>,
    )> {
        let n = self.slots.len();
        let actions = convert::parse_actions(actions.as_array(), n, Some(self.bounds()))
            .map_err(|e: ActionError| PyValueError::new_err(e.to_string()))?;
        let outs: Vec<StepOut> = py.detach(|| self.advance(&actions));
        let enc = &self.enc;
        let col = |f: &dyn Fn(&StepOut) -> f64| outs.iter().map(f).collect::<Vec<f64>>();
        let flag = |f: &dyn Fn(&StepOut) -> bool| outs.iter().map(f).collect::<Vec<bool>>();
        let obs = convert::obs_dict(py, enc, n, convert::stack(enc, outs.iter().map(|o| &o.obs)))?;
        let reward = convert::array(py, &[n], col(&|o| o.outcome.progress))?;
        let terminated = convert::array(py, &[n], flag(&|o| o.outcome.violation_end))?;
        let truncated = convert::array(py, &[n], flag(&|o| o.finished.is_some() && !o.outcome.violation_end))?;
        let scenes: Vec<usize> = outs.iter().map(|o| o.scene).collect();
        let info = self.info_scenes(py, &scenes)?;
        info.set_item("cost", convert::array(py, &[n], col(&|o| o.outcome.cost))?)?;
        info.set_item("sac_reward", convert::array(py, &[n], col(&|o| o.sac_reward))?)?;
        info.set_item("progress_m", convert::array(py, &[n], col(&|o| o.outcome.progress_m))?)?;
        info.set_item(
            "divergence_m",
            convert::array(py, &[n], col(&|o| o.outcome.divergence_m))?,
        )?;
        info.set_item("collided", convert::array(py, &[n], flag(&|o| o.outcome.collided))?)?;
        info.set_item("offroad", convert::array(py, &[n], flag(&|o| o.outcome.offroad))?)?;
        info.set_item("reset", convert::array(py, &[n], flag(&|o| o.reset))?)?;
        info.set_item("ended", convert::array(py, &[n], flag(&|o| o.finished.is_some()))?)?;
        if self.autoreset == Autoreset::SameStep {
            // Rows of envs that did not finish are zeros.
            let finals = convert::stack_sparse(
                enc,
                n,
                outs.iter()
                    .enumerate()
                    .filter_map(|(i, o)| o.finished.as_ref().and_then(|f| f.last_obs.as_ref()).map(|e| (i, e))),
            );
            info.set_item("final_obs", convert::obs_dict(py, enc, n, finals)?)?;
        }
        let fin = |f: &dyn Fn(&Finished) -> f64| outs.iter().map(|o| o.finished.as_ref().map_or(0.0, f)).collect();
        info.set_item("episode_return", convert::array(py, &[n], fin(&|f| f.ret))?)?;
        info.set_item("episode_cost", convert::array(py, &[n], fin(&|f| f.cost))?)?;
        info.set_item(
            "episode_length",
            convert::array(
                py,
                &[n],
                outs.iter()
                    .map(|o| o.finished.as_ref().map_or(0i64, |f| f.length as i64))
                    .collect(),
            )?,
        )?;
        let metrics = PyDict::new(py);
        let floats: [(&str, fn(&EpisodeMetrics) -> Option<f64>); 6] = [
            ("log_ade", |m| m.log_ade),
            ("log_fde", |m| m.log_fde),
            ("progress_ratio", |m| m.progress_ratio),
            ("progress", |m| Some(m.progress)),
            ("max_offroad_distance", |m| Some(m.max_offroad_distance)),
            ("sdc_progression", |m| m.sdc_progression),
        ];
        for (name, f) in floats {
            let (v, ok) = metric_f(&outs, f);
            metrics.set_item(name, (convert::array(py, &[n], v)?, convert::array(py, &[n], ok)?))?;
        }
        let bools: [(&str, fn(&EpisodeMetrics) -> Option<bool>); 7] = [
            ("collision", |m| Some(m.collision)),
            ("at_fault_collision", |m| Some(m.at_fault_collision)),
            ("offroad", |m| Some(m.offroad)),
            ("kinematic_infeasible", |m| Some(m.kinematic_infeasible)),
            ("stuck", |m| m.stuck),
            ("sdc_wrongway", |m| m.sdc_wrongway),
            ("sdc_off_route", |m| m.sdc_off_route),
        ];
        for (name, f) in bools {
            let (v, ok) = metric_b(&outs, f);
            metrics.set_item(name, (convert::array(py, &[n], v)?, convert::array(py, &[n], ok)?))?;
        }
        info.set_item("metrics", metrics)?;
        Ok((obs, reward, terminated, truncated, info))
    }

    /// A bird's-eye frame of env `env` now: (height, width, 3) uint8 RGB,
    /// `focus` metres around the ego (harness-viz's renderer: lanes, road
    /// edges, every box, the log ghost in green, the ego's trail in blue).
    #[pyo3(signature = (env, width = 400, height = 400, focus = 40.0))]
    fn render<'py>(
        &self,
        py: Python<'py>,
        env: usize,
        width: u32,
        height: u32,
        focus: f64,
    ) -> PyResult<Bound<'py, numpy::PyArrayDyn<u8>>> {
        let slot = self.slots.get(env).ok_or_else(|| {
            PyValueError::new_err(format!("env {env} is out of range (num_envs = {})", self.slots.len()))
        })?;
        let obs = slot.env.observation();
        let opts = harness_viz::RenderOptions {
            width,
            height,
            step: Some(obs.step),
            focus: Some(focus),
        };
        let rgb = py
            .detach(|| harness_viz::render_rgb(obs.scene, obs.sim, &[], &opts))
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        convert::array(py, &[height as usize, width as usize, 3], rgb)
    }

    /// The benchmark's Rust loop: `steps` batched steps with uniform random
    /// actions (accel in [-4, 3] m/s^2, curvature in [-0.05, 0.05] 1/m,
    /// drawn in Rust from `seed`), the observations stacked into the
    /// buffers `step` hands numpy, all without the GIL. Returns seconds.
    #[pyo3(signature = (steps, seed = 0))]
    fn _rust_loop(&mut self, py: Python<'_>, steps: usize, seed: u64) -> f64 {
        py.detach(|| {
            let n = self.slots.len();
            let mut state = splitmix64(seed);
            let mut uniform = |lo: f64, hi: f64| {
                state = splitmix64(state);
                lo + (hi - lo) * ((state >> 11) as f64 / (1u64 << 53) as f64)
            };
            let started = std::time::Instant::now();
            for _ in 0..steps {
                let actions: Vec<Action> = (0..n)
                    .map(|_| {
                        Action::Bicycle(harness_core::BicycleAction {
                            accel: uniform(-4.0, 3.0),
                            curvature: uniform(-0.05, 0.05),
                        })
                    })
                    .collect();
                let outs = self.advance(&actions);
                std::hint::black_box(convert::stack(&self.enc, outs.iter().map(|o| &o.obs)));
            }
            started.elapsed().as_secs_f64()
        })
    }
}
