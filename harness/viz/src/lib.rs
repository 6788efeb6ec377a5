//! harness-viz: what happened in an episode, for people. It owns the
//! episode trace (every object's simulated states, the ego's executed
//! actions and plans, the candidate sets, the step records), MCAP
//! recordings of a trace that open in Foxglove (foxglove.SceneUpdate boxes,
//! map lines, plans; per-step metrics as JSON for the Plot panel) and that
//! carry the scene and the actions so `replay` re-runs the episode from the
//! file alone, and PNG bird's-eye views drawn with plotters' bitmap backend
//! (no text, so no system fonts). It sits beside reports: it reads
//! harness-core (and the scenarios crate's MCAP scene channel) and only the
//! CLI reads it. Every file it writes is a pure function of its input:
//! sim time as MCAP log time, a fixed library string, single-threaded zstd,
//! deterministic PNG encoding.

pub mod record;
pub mod render;
pub mod trace;

pub use record::{EpisodeRecording, RecordingStats, read_recording, write_recording};
pub use render::{RenderOptions, render_png, render_rgb};
pub use trace::{DecisionTrace, EpisodeMeta, EpisodeTrace, RecordedAction, ReplayError, replay};

/// Errors of harness-viz; all name the file.
#[derive(Debug, thiserror::Error)]
pub enum VizError {
    #[error("{path}: {message}")]
    Io { path: String, message: String },
    #[error("{path}: not a harness recording: {message}")]
    BadRecording { path: String, message: String },
    #[error("{path}: cannot draw: {message}")]
    Draw { path: String, message: String },
    #[error("replay of {path} failed: {message}")]
    Replay { path: String, message: String },
}
