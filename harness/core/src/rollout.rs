//! The rollout loop: episodes of one agent run to their end in lock-step,
//! one batched `act` per round over every live episode. It sits above
//! both `sim` (which steps one episode) and `agent` (which decides), so
//! the simulator itself never calls an agent.

use crate::agent::{Action, Agent, AgentError, AgentMemory, Decision};
use crate::episode::{EpisodeMetrics, StepRecord};
use crate::rng::HarnessRng;
use crate::scene::Scene;
use crate::scene_geometry::SceneGeometry;
use crate::sim::{SimConfig, Simulation};

/// Runs episodes to their end in lock-step: each round collects the
/// decisions of every live episode, asks `agent` for all of them in one
/// batched `act`, hands each action to `on_action(episode, action)` and
/// applies it. `rngs[k]` is episode k's agent stream.
pub fn run_lockstep(
    agent: &dyn Agent,
    sims: &mut [Simulation<'_>],
    rngs: &mut [HarnessRng],
    mut on_action: impl FnMut(usize, &Action) -> Result<(), AgentError>,
) -> Result<(), AgentError> {
    let mut memories: Vec<AgentMemory> = sims.iter().map(|s| agent.begin_episode(&s.observation())).collect();
    loop {
        let live: Vec<usize> = (0..sims.len()).filter(|&k| !sims[k].done()).collect();
        if live.is_empty() {
            return Ok(());
        }
        let actions = {
            let mut decisions: Vec<Decision> = sims
                .iter()
                .zip(rngs.iter_mut())
                .zip(memories.iter_mut())
                .filter(|((s, _), _)| !s.done())
                .map(|((s, rng), memory)| Decision {
                    obs: s.observation(),
                    rng,
                    memory,
                })
                .collect();
            agent.act(&mut decisions)?
        };
        if actions.len() != live.len() {
            return Err(AgentError::WrongCount {
                agent: agent.name().to_string(),
                expected: live.len(),
                got: actions.len(),
            });
        }
        for (a, &k) in actions.iter().zip(&live) {
            on_action(k, a)?;
            sims[k].apply(a);
        }
    }
}

/// Runs one episode of `agent` on `scene` to its end and returns its
/// metrics and step records (`rng` is the episode's agent stream).
pub fn run_episode(
    agent: &dyn Agent,
    scene: &Scene,
    geo: &SceneGeometry,
    cfg: SimConfig,
    rng: HarnessRng,
) -> Result<(EpisodeMetrics, Vec<StepRecord>), AgentError> {
    let mut sims = [Simulation::new(scene, geo, cfg)];
    let mut rngs = [rng];
    run_lockstep(agent, &mut sims, &mut rngs, |_, _| Ok(()))?;
    let [sim] = sims;
    Ok(sim.finish())
}
