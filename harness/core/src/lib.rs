//! harness-core: the bottom layer of harness. It owns the WOMD-shaped scene
//! model, the geometry the metrics need (oriented boxes, road-edge index),
//! the invertible bicycle dynamics, the closed-loop simulator, the metric
//! definitions of SPEC.md, the Agent interface every policy implements and
//! the episode record the reports consume. It depends on no table or
//! learning library, so iterating on the sim recompiles little; everything
//! else in the workspace sits on top of it.

pub mod agent;
pub mod contract;
pub mod dynamics;
pub mod episode;
pub mod fsio;
pub mod geometry;
pub mod idm;
pub mod metrics;
pub mod rng;
pub mod roadgraph;
pub mod rollout;
pub mod route_paths;
pub mod scene;
pub mod scene_geometry;
pub mod sim;
pub mod synthetic;

pub use dynamics::{BicycleAction, ObjectState};
pub use episode::{EpisodeMetrics, EpisodeRecord, StepRecord};
pub use scene::{
    MapFeatureKind, MapPolyline, ObjectInfo, ObjectType, Scene, SceneError, SignalState, TrafficLight, Trajectories,
};

/// Simulation step length in seconds (10 Hz, WOMD).
pub const DT: f64 = 0.1;
/// Steps between policy decisions (2 Hz decisions, as in the paper).
pub const DEFAULT_ACTION_REPEAT: usize = 5;

pub use agent::{Action, Agent, AgentError, AgentMemory, Decision, Observation};
pub use sim::{MetricScope, OtherAgents, SceneGeometry, SimConfig, Simulation};
