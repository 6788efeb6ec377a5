//! `harness.VecEnv`: a suite's scenes as N independent copies of
//! `harness_learn::rl::env::Env` (decision granularity, the suite's action
//! repeat, log-playback traffic, the RL env's reward and risk cost), stepped
//! together on a private rayon pool with the GIL released.
//!
//! Determinism: env `i`'s `k`-th episode plays scene `order[(k * N + i) %
//! S]`, where `order` is a permutation of the suite's S scenes drawn from
//! the seed; each env is stepped and encoded on its own, results are
//! gathered in env order, so the bytes returned do not depend on the thread
//! count.
//!
//! Auto-reset follows Gymnasium's "same step" mode: the step that ends an
//! episode returns the first observation of the next one, with the last
//! observation of the finished one in `info["final_obs"]` (rows where
//! `info["_final_obs"]` is true).

use crate::convert::{self, ActionError};
use harness::suite::Suite;
use harness_core::rng::splitmix64;
use harness_core::{Action, Scene, SceneGeometry, SimConfig, Simulation};
use harness_learn::encoding::{Encoded, EncoderConfig, encode_observation};
use harness_learn::rl::env::{Env, Outcome, RewardConfig};
use numpy::PyReadonlyArrayDyn;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;
use std::sync::Arc;

/// The scenes and their geometry, never mutated after construction. The
/// envs borrow from it (see `VecEnv`'s safety note).
pub struct Store {
    pub scenes: Vec<Scene>,
    pub geos: Vec<SceneGeometry>,
}

impl Store {
    /// Every scene of every source of the suite, in suite order, validated.
    /// Scenes without a single decision (too short to step) are left out.
    pub fn from_suite(suite: &Suite) -> Result<Self, String> {
        let mut scenes = Vec::new();
        for src in &suite.sources {
            for i in 0..src.count() {
                let s = src.scene(i).map_err(|e| format!("{}[{i}]: {e}", src.name))?;
                s.validate().map_err(|m| format!("scene {} is malformed: {m}", s.id))?;
                scenes.push(s);
            }
        }
        let geos: Vec<SceneGeometry> = scenes.par_iter().map(SceneGeometry::new).collect();
        let (scenes, geos): (Vec<Scene>, Vec<SceneGeometry>) = scenes
            .into_iter()
            .zip(geos)
            .filter(|(s, g)| !Simulation::new(s, g, suite.sim).done())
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

/// One env of the batch.
struct Slot {
    env: Env<'static>,
    scene: usize,
    /// Episodes this env has started (the k above).
    episode: u64,
    steps: u32,
    ret: f64,
    cost: f64,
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
    /// A fresh env on scene `scene`.
    fn env(&self, scene: usize) -> Env<'static> {
        let s: *const Scene = &self.store.scenes[scene];
        let g: *const SceneGeometry = &self.store.geos[scene];
        // SAFETY: see the note on `VecEnv::slots`: the pointees live in the
        // `Arc<Store>` that outlives every `Env` made here.
        let (s, g): (&'static Scene, &'static SceneGeometry) = unsafe { (&*s, &*g) };
        Env::new(s, g, self.sim, self.reward.clone())
    }

    /// The scene of env `env`'s `episode`-th episode.
    fn scene_for(&self, env: usize, episode: u64) -> usize {
        let s = self.order.len() as u64;
        self.order[((episode.wrapping_mul(self.num_envs as u64) + env as u64) % s) as usize]
    }

    fn slot(&self, env: usize, episode: u64) -> Slot {
        let scene = self.scene_for(env, episode);
        Slot {
            env: self.env(scene),
            scene,
            episode,
            steps: 0,
            ret: 0.0,
            cost: 0.0,
        }
    }
}

/// What one env's step produced, computed off the GIL.
struct StepOut {
    outcome: Outcome,
    sac_reward: f64,
    /// The scene the step was taken in.
    scene: usize,
    /// Set when the episode ended: (final observation, return, cost, length).
    last: Option<(Encoded, f64, f64, u32)>,
    obs: Encoded,
}

/// The batched environment (see the module doc and `harness.VecEnv`).
#[pyclass(module = "harness._harness", name = "VecEnv")]
pub struct VecEnv {
    // SAFETY: `slots` holds `Env<'static>` values that really borrow from
    // `store`'s scenes and geometry. `store` is an `Arc` owned here, its
    // vectors are never resized or mutated after construction (so the
    // addresses are stable), and `slots` is declared first, so it is
    // dropped before `store`. No `Env` ever leaves this struct.
    slots: Vec<Slot>,
    store: Arc<Store>,
    order: Vec<usize>,
    sim: SimConfig,
    reward: RewardConfig,
    enc: EncoderConfig,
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

    /// Every env back to its first episode, with the scene order of `seed`.
    fn restart(&mut self, num_envs: usize, seed: u64) {
        self.seed = seed;
        self.order = permutation(self.store.scenes.len(), seed);
        let sh = Shared {
            num_envs,
            ..self.shared()
        };
        let fresh: Vec<Slot> = (0..num_envs).map(|i| sh.slot(i, 0)).collect();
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

    /// Executes one decision in every env (auto-resetting finished ones)
    /// and encodes the next observations, in parallel, in env order.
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
            ..
        } = self;
        let sh = Shared {
            store,
            order,
            sim: *sim,
            reward,
            num_envs: n,
        };
        pool.install(|| {
            slots
                .par_iter_mut()
                .zip(actions.par_iter())
                .enumerate()
                .map(|(i, (slot, action))| {
                    let scene = slot.scene;
                    let outcome = slot.env.step(action);
                    let sac_reward = slot.env.scalar_reward(&outcome);
                    slot.ret += outcome.progress;
                    slot.cost += outcome.cost;
                    slot.steps += 1;
                    let last = if outcome.done || slot.env.done() {
                        let fin = encode_observation(enc, &slot.env.observation());
                        let done = (fin, slot.ret, slot.cost, slot.steps);
                        *slot = sh.slot(i, slot.episode + 1);
                        Some(done)
                    } else {
                        None
                    };
                    let obs = encode_observation(enc, &slot.env.observation());
                    StepOut {
                        outcome,
                        sac_reward,
                        scene,
                        last,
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
}

/// The most environments one `VecEnv` steps.
pub const MAX_NUM_ENVS: usize = 65_536;

#[pymethods]
impl VecEnv {
    #[new]
    #[pyo3(signature = (suite_path, num_envs, seed = 0, threads = None))]
    fn new(
        py: Python<'_>,
        suite_path: std::path::PathBuf,
        num_envs: usize,
        seed: u64,
        threads: Option<usize>,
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
        let (store, sim) = py
            .detach(|| -> Result<_, String> {
                // Untrained: the env needs the suite's scenes and sim settings,
                // never its learned agents' checkpoints.
                let overrides = harness::Overrides {
                    mode: harness::BuildMode::Check,
                    ..Default::default()
                };
                let suite = harness::load_suite(&suite_path, &overrides).map_err(|e| e.to_string())?;
                Ok((Store::from_suite(&suite)?, suite.sim))
            })
            .map_err(PyValueError::new_err)?;
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| PyValueError::new_err(format!("cannot start {threads} threads: {e}")))?;
        let store = Arc::new(store);
        let mut me = Self {
            slots: Vec::new(),
            order: Vec::new(),
            store,
            sim,
            reward: RewardConfig::default(),
            enc: EncoderConfig::default(),
            pool,
            threads,
            seed,
        };
        me.restart(num_envs, seed);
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
    /// `seed`, or the constructor's seed) -> (obs, info).
    #[pyo3(signature = (seed = None))]
    fn reset<'py>(&mut self, py: Python<'py>, seed: Option<u64>) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyDict>)> {
        let seed = seed.unwrap_or(self.seed);
        let encoded = py.detach(|| {
            self.restart(self.slots.len(), seed);
            self.observations()
        });
        let n = self.slots.len();
        let obs = convert::obs_dict(py, &self.enc, n, convert::stack(&self.enc, encoded.iter()))?;
        let scenes: Vec<usize> = self.slots.iter().map(|s| s.scene).collect();
        Ok((obs, self.info_scenes(py, &scenes)?))
    }

    /// One decision for every env -> (obs, reward, terminated, truncated,
    /// info); `actions` is float64 (N, 2) or (N, K, 3).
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
        let actions = convert::parse_actions(actions.as_array(), n)
            .map_err(|e: ActionError| PyValueError::new_err(e.to_string()))?;
        let outs: Vec<StepOut> = py.detach(|| self.advance(&actions));
        let enc = &self.enc;
        let col = |f: &dyn Fn(&StepOut) -> f64| outs.iter().map(f).collect::<Vec<f64>>();
        let flag = |f: &dyn Fn(&StepOut) -> bool| outs.iter().map(f).collect::<Vec<bool>>();
        let obs = convert::obs_dict(py, enc, n, convert::stack(enc, outs.iter().map(|o| &o.obs)))?;
        let reward = convert::array(py, &[n], col(&|o| o.outcome.progress))?;
        let terminated = convert::array(py, &[n], flag(&|o| o.outcome.violation_end))?;
        let truncated = convert::array(py, &[n], flag(&|o| o.last.is_some() && !o.outcome.violation_end))?;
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
        info.set_item("_final_obs", convert::array(py, &[n], flag(&|o| o.last.is_some()))?)?;
        // Rows of envs that did not finish are zeros.
        let finals = convert::stack_sparse(
            enc,
            n,
            outs.iter()
                .enumerate()
                .filter_map(|(i, o)| o.last.as_ref().map(|l| (i, &l.0))),
        );
        info.set_item("final_obs", convert::obs_dict(py, enc, n, finals)?)?;
        info.set_item(
            "episode_return",
            convert::array(py, &[n], col(&|o| o.last.as_ref().map_or(0.0, |l| l.1)))?,
        )?;
        info.set_item(
            "episode_cost",
            convert::array(py, &[n], col(&|o| o.last.as_ref().map_or(0.0, |l| l.2)))?,
        )?;
        info.set_item(
            "episode_length",
            convert::array(
                py,
                &[n],
                outs.iter()
                    .map(|o| o.last.as_ref().map_or(0i64, |l| l.3 as i64))
                    .collect(),
            )?,
        )?;
        Ok((obs, reward, terminated, truncated, info))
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
