//! A fixed, hand-built set of 12 episode records (3 agents x 4 scenes) that
//! the unit tests and snapshots share. Hand counts (per agent, 4 episodes):
//! - constant_velocity: collision 2 (at fault 1), offroad 1, stuck 0/3.
//! - bc: collision 1, offroad 2, stuck 1/3, flagged 1, progress_ratio mean 0.575.
//! - cimrl: collision 0, offroad 1, infeasible 1, stuck 0/3, log_ade null once.
//!
//! Scene s3's log moves less than 5 m, so stuck is null there for everyone.
//! Scene s3 also has no lane near the ego's start, so the Waymax route
//! metrics are null there; elsewhere `sdc_wrongway` = offroad,
//! `sdc_off_route` = progress ratio < 0.5 and `sdc_progression` = 0.9 x
//! the progress ratio: wrong-way 1/3 for every agent, off-route 0/3, 1/3
//! (bc), 0/3.

use harness_core::{EpisodeMetrics, EpisodeRecord, StepRecord};

struct Ep {
    ade: Option<f64>,
    collision: bool,
    at_fault: bool,
    offroad: bool,
    infeasible: bool,
    ratio: f64,
    stuck: bool,
    replaced: u32,
}

const fn ep(ade: Option<f64>, collision: bool, at_fault: bool, offroad: bool, ratio: f64, stuck: bool) -> Ep {
    Ep {
        ade,
        collision,
        at_fault,
        offroad,
        infeasible: false,
        ratio,
        stuck,
        replaced: 0,
    }
}

pub(crate) fn records() -> Vec<EpisodeRecord> {
    let scenes: [(&str, &[&str], f64); 4] = [
        ("s0", &["event:cut_in", "family:merge"], 40.0),
        ("s1", &["family:merge"], 35.0),
        ("s2", &["event:cut_in", "family:intersection"], 30.0),
        ("s3", &["family:intersection"], 2.0),
    ];
    let agents: [(&str, [Ep; 4]); 3] = [
        (
            "constant_velocity",
            [
                ep(Some(3.1), true, true, false, 1.1, false),
                ep(Some(4.5), false, false, true, 0.95, false),
                ep(Some(2.2), true, false, false, 1.2, false),
                ep(Some(0.9), false, false, false, 0.5, false),
            ],
        ),
        (
            "bc",
            [
                ep(Some(1.8), false, false, false, 0.9, false),
                ep(Some(2.6), false, false, true, 0.15, true),
                ep(Some(2.0), true, true, false, 0.85, false),
                Ep {
                    replaced: 2,
                    ..ep(Some(1.2), false, false, true, 0.4, false)
                },
            ],
        ),
        (
            "cimrl",
            [
                ep(Some(1.1), false, false, false, 0.95, false),
                Ep {
                    infeasible: true,
                    ..ep(Some(1.4), false, false, false, 0.9, false)
                },
                ep(Some(1.7), false, false, true, 0.88, false),
                ep(None, false, false, false, 0.7, false),
            ],
        ),
    ];
    let mut out = Vec::new();
    for (agent_index, (agent, eps)) in agents.iter().enumerate() {
        for (scenario_index, ((scenario_id, tags, log_progress), e)) in scenes.iter().zip(eps).enumerate() {
            let moves = *log_progress >= 5.0;
            let metrics = EpisodeMetrics {
                num_steps: 80,
                log_ade: e.ade,
                log_fde: e.ade.map(|a| a * 2.0),
                collision: e.collision,
                at_fault_collision: e.at_fault,
                first_collision_step: e.collision.then_some(40 + scenario_index as u32),
                offroad: e.offroad,
                max_offroad_distance: if e.offroad { 0.75 } else { -1.5 },
                kinematic_infeasible: e.infeasible,
                progress: e.ratio * log_progress,
                log_progress: *log_progress,
                progress_ratio: Some(e.ratio),
                stuck: moves.then_some(e.stuck),
                sdc_wrongway: moves.then_some(e.offroad),
                sdc_off_route: moves.then_some(e.ratio < 0.5),
                sdc_progression: moves.then_some(0.9 * e.ratio),
                replaced_actions: e.replaced,
                clipped_actions: scenario_index as u32,
            };
            let steps = if agent_index == 0 && scenario_index < 2 {
                (11..14)
                    .map(|step| StepRecord {
                        step,
                        x: step as f64 * 0.5,
                        y: 1.0,
                        yaw: 0.01 * step as f64,
                        vx: 5.0,
                        vy: 0.0,
                        accel: 0.5,
                        curvature: 0.0,
                        log_valid: step != 13,
                        log_divergence: (step != 13).then_some(0.1 * step as f64),
                        overlap: false,
                        edge_distance: Some(-2.0),
                        offroad: false,
                        infeasible: false,
                        progress: step as f64 * 0.5,
                        wrongway_distance: Some(0.0),
                        off_route_distance: Some(0.0),
                        progression: Some(0.01 * step as f64),
                    })
                    .collect()
            } else {
                Vec::new()
            };
            out.push(EpisodeRecord {
                scenario_index: scenario_index as u32,
                scenario_id: scenario_id.to_string(),
                source: "fixture".to_string(),
                agent: agent.to_string(),
                agent_index: agent_index as u32,
                replicate: 0,
                episode: 0,
                seed: 1000 + (agent_index * 10 + scenario_index) as u64,
                tags: tags.iter().map(|t| t.to_string()).collect(),
                metrics,
                steps,
            });
        }
    }
    out
}
