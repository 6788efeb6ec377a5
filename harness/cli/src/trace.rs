//! Episode traces for people: re-simulating one (scene, agent, episode) of
//! a suite with everything kept (every object's states, the executed
//! actions, the plans, the candidate sets, the step records), and what the
//! CLI builds on that: MCAP recordings of a run's episodes (`run --record`),
//! the worst-episode thumbnails of a report (`run --thumbnails`), and the
//! lookups `render` needs. Re-simulation is exact because runs are
//! deterministic: the episode's RNG is derive_rng(seed, scene id, episode,
//! "agent") and agents are batch-invariant (core::contract), so running the
//! episode alone reproduces the lock-step batch's metrics bit for bit.

use crate::suite::Suite;
use harness_core::rng::derive_rng;
use harness_core::sim::run_lockstep;
use harness_core::{EpisodeRecord, Observation, Scene, SceneGeometry, SimConfig, Simulation, Trajectories};
use harness_viz::{DecisionTrace, EpisodeMeta, EpisodeTrace, RecordedAction, RenderOptions};
use rayon::prelude::*;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    #[error("scene {0} is not in the suite ({1} scenes)")]
    NoScene(String, u64),
    #[error("agent `{0}` is not in the suite (agents: {1})")]
    NoAgent(String, String),
    #[error("episode {0} is not in the suite ({1} episode(s) per scene)")]
    NoEpisode(u32, u32),
    #[error("scene {id}: {message}")]
    Scene { id: String, message: String },
    #[error("{0}")]
    Agent(#[from] harness_core::AgentError),
    #[error("{0}")]
    Viz(#[from] harness_viz::VizError),
    /// Two outputs would be written to one file.
    #[error("{0}")]
    NameCollision(String),
}

/// Which episodes `run --record` keeps.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum RecordMode {
    All,
    /// Episodes with a collision, offroad or stuck.
    Failures,
}

/// (source, index within the source) of a suite-wide scene index.
fn locate(suite: &Suite, scenario_index: u32) -> Result<(usize, u64), TraceError> {
    let mut rest = scenario_index as u64;
    for (si, src) in suite.sources.iter().enumerate() {
        if rest < src.count() {
            return Ok((si, rest));
        }
        rest -= src.count();
    }
    Err(TraceError::NoScene(scenario_index.to_string(), suite.num_scenes()))
}

/// Scene `scenario_index` of the suite, validated.
pub fn suite_scene(suite: &Suite, scenario_index: u32) -> Result<Scene, TraceError> {
    let (si, i) = locate(suite, scenario_index)?;
    let src = &suite.sources[si];
    let scene = src.scene(i).map_err(|e| TraceError::Scene {
        id: format!("{}[{i}]", src.name),
        message: e.to_string(),
    })?;
    scene.validate().map_err(|e| TraceError::Scene {
        id: scene.id.clone(),
        message: e.to_string(),
    })?;
    Ok(scene)
}

/// A scene by suite-wide index (a number) or by id.
pub fn find_scene(suite: &Suite, id_or_index: &str) -> Result<u32, TraceError> {
    if let Ok(k) = id_or_index.parse::<u32>() {
        locate(suite, k)?;
        return Ok(k);
    }
    let mut k = 0u32;
    for src in &suite.sources {
        for i in 0..src.count() {
            let s = src.scene(i).map_err(|e| TraceError::Scene {
                id: format!("{}[{i}]", src.name),
                message: e.to_string(),
            })?;
            if s.id == id_or_index {
                return Ok(k);
            }
            k += 1;
        }
    }
    Err(TraceError::NoScene(format!("`{id_or_index}`"), suite.num_scenes()))
}

/// The position of agent `name` in the suite.
pub fn find_agent(suite: &Suite, name: &str) -> Result<usize, TraceError> {
    suite
        .agents
        .iter()
        .position(|a| a.name == name)
        .ok_or_else(|| TraceError::NoAgent(name.to_string(), suite.agent_names().join(", ")))
}

/// The sim's view at decision step `t`, rebuilt from the finished episode:
/// up to `t` the simulated states, after it the log (what `Simulation`
/// starts from) with the ego's future hidden, exactly what the agent saw.
fn trajectories_at(scene: &Scene, states: &Trajectories, t: usize) -> Trajectories {
    let mut view = states.clone();
    for i in 0..view.num_objects {
        for k in t + 1..view.num_steps {
            let j = view.idx(i, k);
            view.x[j] = scene.log.x[j];
            view.y[j] = scene.log.y[j];
            view.yaw[j] = scene.log.yaw[j];
            view.vx[j] = scene.log.vx[j];
            view.vy[j] = scene.log.vy[j];
            view.valid[j] = scene.log.valid[j] && i != scene.sdc;
        }
    }
    view
}

/// `trajectories_at` at increasing decision steps, kept up to date: each
/// `advance` copies only the simulated steps since the last one, so a
/// whole episode costs one pass over its steps (a view rebuilt from
/// scratch at every decision made recording quadratic in the log length:
/// 7,280 steps took 25 s).
struct DecisionViews {
    view: Trajectories,
    upto: usize,
}

impl DecisionViews {
    fn new(scene: &Scene, states: &Trajectories) -> Self {
        Self {
            view: trajectories_at(scene, states, scene.current_index),
            upto: scene.current_index,
        }
    }

    /// The view at step `t` (>= every earlier `t`).
    fn advance(&mut self, scene: &Scene, states: &Trajectories, t: usize) -> &Trajectories {
        let v = &mut self.view;
        for i in 0..v.num_objects {
            for k in self.upto + 1..=t.min(v.num_steps.saturating_sub(1)) {
                let j = v.idx(i, k);
                v.x[j] = states.x[j];
                v.y[j] = states.y[j];
                v.yaw[j] = states.yaw[j];
                v.vx[j] = states.vx[j];
                v.vy[j] = states.vy[j];
                v.valid[j] = states.valid[j];
            }
        }
        debug_assert!(t >= scene.current_index);
        self.upto = self.upto.max(t);
        &self.view
    }
}

/// Re-simulates one episode of the suite and keeps its whole trace.
pub fn trace_episode(
    suite: &Suite,
    scenario_index: u32,
    agent_index: usize,
    episode: u32,
) -> Result<EpisodeTrace, TraceError> {
    if episode >= suite.episodes {
        return Err(TraceError::NoEpisode(episode, suite.episodes));
    }
    let sa = suite
        .agents
        .get(agent_index)
        .ok_or_else(|| TraceError::NoAgent(agent_index.to_string(), suite.agent_names().join(", ")))?;
    let scene = suite_scene(suite, scenario_index)?;
    let geo = SceneGeometry::new(&scene);
    let cfg = SimConfig {
        record_steps: true,
        ..suite.sim
    };
    let mut sims = [Simulation::new(&scene, &geo, cfg)];
    let mut rngs = [derive_rng(suite.seed, &scene.id, episode as u64, "agent")];
    let mut actions = Vec::new();
    run_lockstep(sa.agent.as_ref(), &mut sims, &mut rngs, |_, a| {
        actions.push(RecordedAction::from(a));
        Ok(())
    })?;
    let [sim] = sims;
    let states = sim.trajectories().clone();
    let (metrics, steps) = sim.finish();
    // Decisions fall every action_repeat steps from the current index.
    let repeat = cfg.action_repeat.max(1);
    let mut decisions = Vec::with_capacity(actions.len());
    let mut views = DecisionViews::new(&scene, &states);
    for (k, action) in actions.into_iter().enumerate() {
        let step = scene.current_index + k * repeat;
        let view = views.advance(&scene, &states, step);
        let obs = Observation {
            scene: &scene,
            geometry: &geo,
            sim: view,
            step,
            action_repeat: repeat,
        };
        let candidates = sa.agent.candidates(&obs)?;
        decisions.push(DecisionTrace {
            step: step as u32,
            action,
            candidates,
        });
    }
    Ok(EpisodeTrace {
        meta: EpisodeMeta {
            suite: suite.name.clone(),
            agent: sa.name.clone(),
            scenario_index,
            scenario_id: scene.id.clone(),
            episode,
            seed: suite.seed,
            action_repeat: cfg.action_repeat,
            other_agents: cfg.other_agents,
            metrics,
        },
        scene,
        states,
        decisions,
        steps,
    })
}

/// A file-name-safe form of an id or name ("procedural/s42/000017" ->
/// "procedural_s42_000017").
pub fn sanitize(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect();
    s.trim_matches('.').to_string()
}

/// The recording of an episode relative to the output folder:
/// `recordings/<agent>/<scene id>-e<episode>.mcap`, names sanitized.
pub fn recording_rel(agent: &str, scene_id: &str, episode: u32) -> String {
    format!("recordings/{}/{}-e{episode}.mcap", sanitize(agent), sanitize(scene_id))
}

/// Where `run --record` writes the recording of an episode.
pub fn recording_path(out_dir: &Path, agent: &str, scene_id: &str, episode: u32) -> PathBuf {
    out_dir.join(recording_rel(agent, scene_id, episode))
}

/// The file-name stem of a record's agent: the row name, with `-r<k>`
/// for replicate k > 0 of a replicated row (`SuiteAgent::file_stem`).
pub fn record_stem(r: &EpisodeRecord) -> String {
    crate::suite::run_stem(&r.agent, r.replicate)
}

/// The position in `suite.agents` of the run that produced `r`.
pub fn record_agent(suite: &Suite, r: &EpisodeRecord) -> Result<usize, TraceError> {
    suite
        .agent_position(r.agent_index, r.replicate)
        .ok_or_else(|| TraceError::NoAgent(record_stem(r), suite.agent_names().join(", ")))
}

/// Checks that the suite's agent names stay distinct as file names
/// (`recordings/<agent>/`, `thumbnails/<agent>-k.png`): "a b" and "a_b"
/// would write the same files. Cheap, so the CLI calls it before running.
pub fn check_agent_file_names(suite: &Suite) -> Result<(), TraceError> {
    let mut seen: std::collections::BTreeMap<String, &str> = std::collections::BTreeMap::new();
    for a in &suite.agents {
        let stem = a.file_stem();
        let file = sanitize(&stem);
        if file.is_empty() {
            return Err(TraceError::NameCollision(format!(
                "agent `{}` has no usable file name for recordings and thumbnails; rename it",
                a.name
            )));
        }
        if let Some(other) = seen.insert(file.clone(), &a.name) {
            return Err(TraceError::NameCollision(format!(
                "agents `{other}` and `{}` both become `{file}` as file names (recordings, thumbnails); rename one",
                a.name
            )));
        }
    }
    Ok(())
}

/// What `record_episodes` wrote.
#[derive(Clone, Debug, Default)]
pub struct RecordSummary {
    pub files: u64,
    pub bytes: u64,
    /// The recordings, relative to the folder they were written into.
    pub paths: Vec<String>,
}

/// Writes one MCAP recording per selected episode of a run under `root`
/// (records in report order; each file depends only on its episode).
/// Two episodes whose file names collide (same agent and scene id after
/// sanitizing, e.g. two sources generating the same scene ids) are an
/// error before anything is written, not a silent overwrite.
pub fn record_episodes(
    suite: &Suite,
    records: &[EpisodeRecord],
    mode: RecordMode,
    root: &Path,
) -> Result<RecordSummary, TraceError> {
    check_agent_file_names(suite)?;
    let chosen: Vec<&EpisodeRecord> = records
        .iter()
        .filter(|r| mode == RecordMode::All || harness_viz::trace::failed(&r.metrics))
        .collect();
    let rels: Vec<String> = chosen
        .iter()
        .map(|r| recording_rel(&record_stem(r), &r.scenario_id, r.episode))
        .collect();
    let mut seen: std::collections::BTreeMap<&str, &EpisodeRecord> = std::collections::BTreeMap::new();
    for (rel, r) in rels.iter().zip(&chosen) {
        if let Some(prev) = seen.insert(rel.as_str(), r) {
            return Err(TraceError::NameCollision(format!(
                "{rel}: the recordings of {} scene `{}` (source {}) and scene `{}` (source {}) episode {} would \
                 share this file; give the sources distinct seeds or record fewer episodes",
                r.agent, prev.scenario_id, prev.source, r.scenario_id, r.source, r.episode
            )));
        }
    }
    let sizes: Result<Vec<u64>, TraceError> = chosen
        .par_iter()
        .zip(&rels)
        .map(|(r, rel)| {
            let trace = trace_episode(suite, r.scenario_index, record_agent(suite, r)?, r.episode)?;
            Ok(harness_viz::write_recording(&trace, &root.join(rel))?.bytes)
        })
        .collect();
    let sizes = sizes?;
    Ok(RecordSummary {
        files: sizes.len() as u64,
        bytes: sizes.iter().sum(),
        paths: rels,
    })
}

/// Up to `k` worst episodes of one agent: collisions first, then offroad,
/// then the rest, each by largest log ADE, ties by scene and episode.
pub fn worst_episodes<'a>(records: &'a [EpisodeRecord], agent: &str, k: usize) -> Vec<&'a EpisodeRecord> {
    let mut mine: Vec<&EpisodeRecord> = records.iter().filter(|r| r.agent == agent).collect();
    let class = |r: &EpisodeRecord| {
        if r.metrics.collision {
            0
        } else if r.metrics.offroad {
            1
        } else {
            2
        }
    };
    let ade = |r: &EpisodeRecord| r.metrics.log_ade.unwrap_or(f64::NEG_INFINITY);
    mine.sort_by(|a, b| {
        class(a)
            .cmp(&class(b))
            .then(ade(b).total_cmp(&ade(a)))
            .then(a.scenario_index.cmp(&b.scenario_index))
            .then(a.episode.cmp(&b.episode))
    });
    mine.truncate(k);
    mine
}

/// Thumbnail side, px.
pub const THUMBNAIL_SIZE: u32 = 320;
/// Worst episodes shown per agent.
pub const WORST_PER_AGENT: usize = 3;

fn fmt_opt(v: Option<f64>) -> String {
    v.map_or("-".into(), |x| format!("{x:.3}"))
}

/// What `write_worst_episodes` made.
pub struct WorstEpisodes {
    /// The "Worst episodes" section to append to report.md.
    pub markdown: String,
    /// report.html: the section with pictures, then the whole report.
    pub html: String,
    /// The thumbnails, relative to the folder they were written into.
    pub paths: Vec<String>,
}

/// Renders the worst episodes of every agent as thumbnails
/// `<root>/thumbnails/<agent>-<k>.png` and returns the "Worst episodes"
/// section for report.md (`report_md`, the report so far) and report.html.
pub fn write_worst_episodes(
    suite: &Suite,
    records: &[EpisodeRecord],
    root: &Path,
    report_md: &str,
) -> anyhow::Result<WorstEpisodes> {
    check_agent_file_names(suite)?;
    let mut md = String::from("\n## Worst episodes\n\n");
    md.push_str("Per agent: collisions first, then offroad, then largest log ADE. Blue: ego and its trail; green: the log; red: contact; orange dots: offroad.\n\n");
    let mut html_rows = String::new();
    let mut paths = Vec::new();
    let opts = RenderOptions {
        width: THUMBNAIL_SIZE,
        height: THUMBNAIL_SIZE,
        step: None,
        focus: None,
    };
    for sa in suite.agents.iter().filter(|a| a.replicate == 0) {
        let worst = worst_episodes(records, &sa.name, WORST_PER_AGENT);
        if worst.is_empty() {
            continue;
        }
        md.push_str(&format!("### {}\n\n", sa.name));
        md.push_str("| | scene | episode | collision | offroad | stuck | log ADE | progress ratio |\n|---|---|---|---|---|---|---|---|\n");
        for (k, r) in worst.iter().enumerate() {
            let trace = trace_episode(suite, r.scenario_index, record_agent(suite, r)?, r.episode)?;
            let rel = format!("thumbnails/{}-{}.png", sanitize(&sa.name), k + 1);
            // A collision is shown close up at its first contact; other
            // episodes whole, at their last step.
            let step = trace
                .meta
                .metrics
                .first_collision_step
                .map(|s| trace.scene.current_index + s as usize);
            let focus = step.map(|_| 30.0);
            harness_viz::render_png(
                &trace.scene,
                Some(&trace),
                &RenderOptions { step, focus, ..opts },
                &root.join(&rel),
            )?;
            let m = &r.metrics;
            let stuck = m.stuck.map_or("-".to_string(), |s| s.to_string());
            md.push_str(&format!(
                "| ![{}]({rel}) | `{}` | {} | {} | {} | {stuck} | {} | {} |\n",
                sa.name,
                r.scenario_id,
                r.episode,
                m.collision,
                m.offroad,
                fmt_opt(m.log_ade),
                fmt_opt(m.progress_ratio)
            ));
            html_rows.push_str(&format!(
                "<tr><td><img src=\"{rel}\" width=\"{THUMBNAIL_SIZE}\" height=\"{THUMBNAIL_SIZE}\"></td><td>{}</td><td><code>{}</code></td><td>{}</td><td>{}</td><td>{}</td><td>{stuck}</td><td>{}</td><td>{}</td></tr>\n",
                html_escape(&sa.name),
                html_escape(&r.scenario_id),
                r.episode,
                m.collision,
                m.offroad,
                fmt_opt(m.log_ade),
                fmt_opt(m.progress_ratio)
            ));
            paths.push(rel);
        }
        md.push('\n');
    }
    let text = format!("{report_md}{md}");
    let html = format!(
        "<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>{name}</title></head><body>\n<h1>{name}</h1>\n<h2>Worst episodes</h2>\n<table border=\"1\" cellspacing=\"0\" cellpadding=\"4\">\n<tr><th></th><th>agent</th><th>scene</th><th>episode</th><th>collision</th><th>offroad</th><th>stuck</th><th>log ADE</th><th>progress ratio</th></tr>\n{html_rows}</table>\n<h2>Report</h2>\n<pre>{}</pre>\n</body></html>\n",
        html_escape(&text),
        name = html_escape(&suite.name),
    );
    Ok(WorstEpisodes {
        markdown: md,
        html,
        paths,
    })
}

fn html_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

#[cfg(test)]
mod tests {
    use super::*;
    use harness_core::synthetic::{SyntheticVehicle, straight_road_scene};

    /// The incremental views are, at every decision step, the view rebuilt
    /// from scratch (what the agent saw).
    #[test]
    fn decision_views_match_the_views_rebuilt_from_scratch() {
        let v = |lane, x| SyntheticVehicle {
            lane,
            x,
            speed: 8.0,
            accel: 0.0,
        };
        let scene = straight_road_scene(2, 300.0, 1.0, &[v(0, 0.0), v(1, 20.0)]);
        // A finished episode whose states differ from the log everywhere
        // after the current index.
        let mut states = scene.log.clone();
        for k in 0..states.x.len() {
            states.x[k] += 0.5 + k as f64 * 1e-3;
            states.yaw[k] -= 0.01;
        }
        let mut views = DecisionViews::new(&scene, &states);
        for t in (scene.current_index..scene.num_steps()).step_by(5) {
            let want = trajectories_at(&scene, &states, t);
            let got = views.advance(&scene, &states, t);
            assert_eq!(got.x, want.x, "step {t}");
            assert_eq!(got.yaw, want.yaw, "step {t}");
            assert_eq!(got.valid, want.valid, "step {t}");
        }
    }
}
