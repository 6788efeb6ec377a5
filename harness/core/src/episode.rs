//! The record of one closed-loop episode: what the runner produces and the
//! reports consume. Plain data with no table library, so the sim core stays
//! light; the reports crate turns a slice of records into DataFrames.

use serde::{Deserialize, Serialize};

/// Per-episode ego metrics (SPEC "Metrics").
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMetrics {
    /// Simulated steps (80 for a WOMD-shaped scene).
    pub num_steps: u32,
    /// Mean L2 distance to the log over steps where both are valid.
    pub log_ade: Option<f64>,
    /// L2 distance to the log at the last step where both are valid.
    pub log_fde: Option<f64>,
    /// Any step with an ego overlap (Waymax overlap metric).
    pub collision: bool,
    /// A collision judged the ego's fault (front half involved or the other
    /// object stationary).
    pub at_fault_collision: bool,
    /// First simulated step with an overlap.
    pub first_collision_step: Option<u32>,
    /// Any step with an ego corner off the road.
    pub offroad: bool,
    /// Largest positive signed road-edge distance of an ego corner, m.
    pub max_offroad_distance: f64,
    /// Any step whose state change is kinematically infeasible.
    pub kinematic_infeasible: bool,
    /// Ego progress along the route, m.
    pub progress: f64,
    /// Logged ego progress along the route over the same steps, m.
    pub log_progress: f64,
    /// progress / log_progress (None when the log does not move).
    pub progress_ratio: Option<f64>,
    /// Stuck per SPEC; None when the log moves less than 5 m (excluded).
    pub stuck: Option<bool>,
    // The Waymax route metrics default to None when reading records (MCAP
    // recordings) written before them.
    /// Waymax `sdc_wrongway`: some step farther than 3.5 m from every lane
    /// path the SDC could legally follow from its start; None when the
    /// scene has no such path (no lane near the start).
    #[serde(default)]
    pub sdc_wrongway: Option<bool>,
    /// Waymax `sdc_off_route`: some step off the logged route's paths
    /// (more than 5 m from them, or 2 m farther than from an off-route
    /// path); None when the scene has no route.
    #[serde(default)]
    pub sdc_off_route: Option<bool>,
    /// Waymax `sdc_progression` at the last step: progress along the route
    /// path, 0 at the logged start, 1 where the log ends; None when the
    /// scene has no route.
    #[serde(default)]
    pub sdc_progression: Option<f64>,
    /// Decisions whose action was not finite and was replaced.
    pub replaced_actions: u32,
    /// Steps whose action was clipped to the limits.
    pub clipped_actions: u32,
}

impl EpisodeMetrics {
    /// True when a bad action (non-finite) was replaced during the episode.
    pub fn flagged(&self) -> bool {
        self.replaced_actions > 0
    }
}

/// One simulated step of the ego, for outside checking.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// Scene step index of this state (current_index + 1 for the first).
    pub step: u32,
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
    pub vx: f64,
    pub vy: f64,
    /// The executed action that produced this state.
    pub accel: f64,
    pub curvature: f64,
    pub log_valid: bool,
    /// Distance to the logged ego at this step (None when the log is invalid).
    pub log_divergence: Option<f64>,
    pub overlap: bool,
    /// Largest signed road-edge distance of the 4 corners (positive = off).
    pub edge_distance: Option<f64>,
    pub offroad: bool,
    pub infeasible: bool,
    /// Progress along the route so far, m.
    pub progress: f64,
    /// Waymax's per-step `sdc_wrongway` value: 0 within 3.5 m of a lane
    /// path, else the distance to the nearest path point, m (None: no paths).
    #[serde(default)]
    pub wrongway_distance: Option<f64>,
    /// Waymax's per-step `sdc_off_route` value: 0 on route, else the
    /// distance to the nearest on-route path point, m (None: no route).
    #[serde(default)]
    pub off_route_distance: Option<f64>,
    /// Waymax's per-step `sdc_progression` (None: no route).
    #[serde(default)]
    pub progression: Option<f64>,
}

/// One (scene, agent, episode) result.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    /// Position of the scene in the suite's resolved scene list.
    pub scenario_index: u32,
    pub scenario_id: String,
    /// The suite source that produced the scene.
    pub source: String,
    pub agent: String,
    /// Position of the agent's row in the suite's agent list (report row
    /// order); the replicates of one learned row share it.
    pub agent_index: u32,
    /// Which training run of the row this is (0 for a row that is not
    /// replicated); replicate 0 is the row as configured.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub replicate: u32,
    pub episode: u32,
    /// The seed the episode's RNG streams derive from.
    pub seed: u64,
    /// Scene tags (family, events), sorted.
    pub tags: Vec<String>,
    pub metrics: EpisodeMetrics,
    /// Per-step ego states (empty unless step export was requested).
    pub steps: Vec<StepRecord>,
}

impl EpisodeRecord {
    /// The order every report uses: agent (suite order), replicate, scene,
    /// episode.
    pub fn sort_key(&self) -> (u32, u32, u32, u32) {
        (self.agent_index, self.replicate, self.scenario_index, self.episode)
    }
}

fn is_zero(v: &u32) -> bool {
    *v == 0
}
