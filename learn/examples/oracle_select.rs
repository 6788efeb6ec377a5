//! Diagnostic, not a suite agent: the closed-loop ceiling of choosing
//! among a CIMRL prior's candidates with the log in hand. At every
//! decision it executes the candidate whose waypoints stay nearest the
//! logged ego (mean distance over the candidate's horizon), and prints the
//! held-out metrics next to bc-highest and the rule (heuristic-best) over
//! the same candidates. If this "label" policy is not safe, no imitation
//! term on the selector can make CIMRL safe either.
//!
//! `cargo run --release -p harness-learn --example oracle_select -- [scenes]`

use harness_core::{Action, Agent, AgentError, Decision, Observation};
use harness_learn::rl::candidates::{PriorKind, Priors, nearest_to_log};
use harness_learn::rl::cimrl::CimrlConfig;

struct Oracle(Priors);

impl Agent for Oracle {
    fn name(&self) -> &str {
        "oracle"
    }
    fn act(&self, batch: &mut [Decision<'_>]) -> Result<Vec<Action>, AgentError> {
        let obs: Vec<Observation<'_>> = batch.iter().map(|d| d.obs).collect();
        let sets = self.0.propose(&obs)?;
        Ok(sets
            .iter()
            .zip(&obs)
            .map(|(set, o)| set[nearest_to_log(o, set).unwrap_or(0)].to_action())
            .collect())
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let n: u64 = std::env::args().nth(1).map(|s| s.parse()).transpose()?.unwrap_or(400);
    for kind in [PriorKind::Bc, PriorKind::BcHeuristic] {
        let cfg = CimrlConfig {
            priors: kind,
            eval_scenes: n,
            ..CimrlConfig::default()
        };
        let scenes = cfg.scene_set()?.eval_scenes();
        let oracle = Oracle(harness_learn::cimrl_priors(&cfg)?);
        let e = harness_learn::rl::env::evaluate(&oracle, &scenes, Default::default(), cfg.seed)?;
        println!(
            "{kind:?} nearest-to-log: collision {:.2}% offroad {:.2}% log ADE {:.2} m stuck {:.2}% ({} scenes)",
            100.0 * e.collision,
            100.0 * e.offroad,
            e.log_ade,
            100.0 * e.stuck,
            scenes.len()
        );
    }
    Ok(())
}
