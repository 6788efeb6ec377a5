//! The contract every Agent must pass (the stable-baselines3 `check_env`
//! idea, for policies): one action per decision; the same RNG seeds give
//! bit-identical actions; acting on a batch gives the same actions as
//! acting one decision at a time; actions are finite; a whole episode runs.
//! Agent crates call `check_agent` in their tests on a few scenes.

use crate::agent::{Action, Agent};
use crate::rng::derive_rng;
use crate::scene::Scene;
use crate::sim::{SceneGeometry, SimConfig, Simulation, run_lockstep};

/// Why an agent broke the contract.
#[derive(Debug, thiserror::Error)]
pub enum ContractViolation {
    #[error("agent {agent} on {scene}: {message}")]
    Broken {
        agent: String,
        scene: String,
        message: String,
    },
}

fn action_bits(a: &Action) -> Vec<u64> {
    match a {
        Action::Bicycle(b) => vec![0, b.accel.to_bits(), b.curvature.to_bits()],
        Action::Trajectory(w) => std::iter::once(1)
            .chain(w.iter().flat_map(|p| p.map(f64::to_bits)))
            .collect(),
    }
}

fn is_finite(a: &Action) -> bool {
    match a {
        Action::Bicycle(b) => b.accel.is_finite() && b.curvature.is_finite(),
        Action::Trajectory(w) => !w.is_empty() && w.iter().all(|p| p.iter().all(|v| v.is_finite())),
    }
}

/// Runs every scene as one batch and each scene alone, twice, and compares
/// every decision's action bit for bit.
pub fn check_agent(agent: &dyn Agent, scenes: &[Scene]) -> Result<(), ContractViolation> {
    let geos: Vec<SceneGeometry> = scenes.iter().map(SceneGeometry::new).collect();
    let broken = |scene: &str, message: String| ContractViolation::Broken {
        agent: agent.name().to_string(),
        scene: scene.to_string(),
        message,
    };
    let run = |batch: &[usize]| -> Result<Vec<Vec<Vec<u64>>>, ContractViolation> {
        let mut sims: Vec<Simulation> = batch
            .iter()
            .map(|&i| Simulation::new(&scenes[i], &geos[i], SimConfig::default()))
            .collect();
        let mut rngs: Vec<_> = batch
            .iter()
            .map(|&i| derive_rng(1, &scenes[i].id, 0, "agent"))
            .collect();
        let mut out = vec![Vec::new(); batch.len()];
        let mut bad: Option<(usize, String)> = None;
        run_lockstep(agent, &mut sims, &mut rngs, |k, a| {
            if !is_finite(a) && bad.is_none() {
                bad = Some((k, format!("non-finite or empty action {a:?}")));
            }
            out[k].push(action_bits(a));
            Ok(())
        })
        .map_err(|e| broken(&scenes[batch[0]].id, e.to_string()))?;
        if let Some((k, message)) = bad {
            return Err(broken(&scenes[batch[k]].id, message));
        }
        for (k, sim) in sims.into_iter().enumerate() {
            if sim.finish().0.num_steps == 0 {
                return Err(broken(&scenes[batch[k]].id, "episode ran no step".into()));
            }
        }
        Ok(out)
    };
    let all: Vec<usize> = (0..scenes.len()).collect();
    let batched = run(&all)?;
    let again = run(&all)?;
    for (k, s) in scenes.iter().enumerate() {
        if batched[k] != again[k] {
            return Err(broken(&s.id, "same seeds gave different actions".into()));
        }
        let alone = run(&[k])?;
        if alone[0] != batched[k] {
            return Err(broken(&s.id, "acting in a batch changed the actions".into()));
        }
    }
    Ok(())
}
