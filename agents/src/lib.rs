//! harness-agents: the non-learned driving policies and the registry that
//! builds any agent from its suite name and parameters. Every agent here
//! implements `harness_core::Agent` and passes `harness_core::contract`.
//! The learned kinds (BC, CIMRL, SAC) live in harness-learn, whose
//! `registry` serves these and them as one registry of every kind.

pub mod constant_velocity;
pub mod expert;
pub mod heuristic_best;
pub mod idm;
pub mod lattice;
pub mod motion;

use harness_core::Agent;
use serde::de::DeserializeOwned;

pub use constant_velocity::ConstantVelocityAgent;
pub use expert::ExpertAgent;
pub use heuristic_best::{HeuristicBestAgent, HeuristicBestParams};
pub use idm::{IdmAgent, IdmAgentParams};
pub use lattice::{LaneLattice, LatticeParamError, LatticeParams};
pub use motion::{Candidate, MotionGenerator, UnionGenerator};

/// Why an agent could not be built.
#[derive(Debug, thiserror::Error)]
pub enum RegistryError {
    #[error("unknown agent kind `{kind}`; known kinds: {known}")]
    UnknownKind { kind: String, known: String },
    #[error("bad params for agent kind `{kind}`: {source}")]
    BadParams {
        kind: String,
        #[source]
        source: ParamsError,
    },
}

/// Why an agent's `params:` were rejected.
#[derive(Debug, thiserror::Error)]
pub enum ParamsError {
    /// They do not parse (unknown key, wrong type).
    #[error("{0}")]
    Parse(#[from] serde_json::Error),
    #[error("this agent takes no params")]
    NoParams,
    #[error(transparent)]
    Idm(#[from] harness_core::idm::IdmParamError),
    #[error(transparent)]
    Lattice(#[from] lattice::LatticeParamError),
}

/// One registered agent kind.
pub struct AgentKind {
    pub kind: &'static str,
    pub summary: &'static str,
    build: fn(name: &str, params: &serde_json::Value) -> Result<Box<dyn Agent>, ParamsError>,
}

fn params<T: DeserializeOwned + Default>(v: &serde_json::Value) -> Result<T, ParamsError> {
    if v.is_null() {
        Ok(T::default())
    } else {
        Ok(serde_json::from_value(v.clone())?)
    }
}

fn no_params(v: &serde_json::Value) -> Result<(), ParamsError> {
    match v {
        serde_json::Value::Null => Ok(()),
        serde_json::Value::Object(m) if m.is_empty() => Ok(()),
        _ => Err(ParamsError::NoParams),
    }
}

/// Every agent kind harness knows, in a fixed order.
pub fn registry() -> &'static [AgentKind] {
    const KINDS: &[AgentKind] = &[
        AgentKind {
            kind: "expert",
            summary: "replays the logged ego through the waypoint tracker (inverse bicycle dynamics)",
            build: |name, p| {
                no_params(p)?;
                Ok(Box::new(ExpertAgent::new(name)))
            },
        },
        AgentKind {
            kind: "constant_velocity",
            summary: "keeps the current speed and heading (a = 0, kappa = 0)",
            build: |name, p| {
                no_params(p)?;
                Ok(Box::new(ConstantVelocityAgent::new(name)))
            },
        },
        AgentKind {
            kind: "idm",
            summary: "follows the route with pure pursuit, IDM speed behind the leader and red lights",
            build: |name, p| {
                let params = params::<IdmAgentParams>(p)?;
                params.validate()?;
                Ok(Box::new(IdmAgent::new(name, params)))
            },
        },
        AgentKind {
            kind: "heuristic_best",
            summary: "lane-lattice candidates (keep/left/right x stop/slow/keep/speed up/follow), lowest cost wins",
            build: |name, p| {
                Ok(Box::new(HeuristicBestAgent::new(
                    name,
                    params::<HeuristicBestParams>(p)?,
                )?))
            },
        },
    ];
    KINDS
}

/// Builds the agent of `kind`, named `name` (its row in reports).
pub fn build_agent(kind: &str, name: &str, params: &serde_json::Value) -> Result<Box<dyn Agent>, RegistryError> {
    let entry = registry()
        .iter()
        .find(|k| k.kind == kind)
        .ok_or_else(|| RegistryError::UnknownKind {
            kind: kind.to_string(),
            known: registry().iter().map(|k| k.kind).collect::<Vec<_>>().join(", "),
        })?;
    (entry.build)(name, params).map_err(|source| RegistryError::BadParams {
        kind: kind.to_string(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_kind_lists_known_ones() {
        let err = build_agent("mtr", "x", &serde_json::Value::Null)
            .err()
            .unwrap()
            .to_string();
        assert!(
            err.contains("unknown agent kind `mtr`") && err.contains("expert, constant_velocity, idm"),
            "{err}"
        );
    }

    #[test]
    fn unknown_param_is_an_error() {
        let err = build_agent("idm", "x", &serde_json::json!({"desired_sped": 3}))
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("desired_sped"), "{err}");
        assert!(build_agent("expert", "x", &serde_json::json!({"a": 1})).is_err());
    }
}
