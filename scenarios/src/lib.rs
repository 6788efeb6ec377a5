//! harness-scenarios: the procedural log corpus, harness's embedded default
//! data. `generate_scene(params, seed, index)` returns a WOMD-shaped logged
//! scene, deterministic per (seed, index) and cheap enough to generate
//! thousands per second on one core, so suites need no downloaded data.
//!
//! The corpus mixes four road families (see `ProceduralParams::families`):
//! multi-lane straight freeways, curved freeways (clothoid transitions into
//! arcs, single and S-bends), on-ramp merges onto an acceleration lane that
//! ends with a taper, and signalised 4-way intersections with straight,
//! left- and right-turning traffic on protected phases. Maps carry WOMD
//! polyline kinds: lane centres with speed limits and connectivity, road
//! lines, road edges oriented with the road on their left, crosswalks, and
//! per-lane traffic-light states at the stop lines.
//!
//! Traffic is simulated, not scripted: IDM drivers with individual
//! parameters, MOBIL lane changes, path tracking with curvature
//! feed-forward, stopping for red and yellow lights. Every logged state is a
//! `harness_core::dynamics::bicycle_step` of the previous one, so inverse
//! dynamics reproduces the logs exactly. Occasional injected events (hard
//! braking leader, cut-in, stalled vehicle; on request a blocked lane that
//! a nearly stopped SDC passes, the stuck test) put the SDC in harder
//! situations in the logged future. After an unlogged burn-in the scene
//! logs `num_steps` steps at 10 Hz; the SDC is a moving logged vehicle that
//! interacts with traffic (a close leader, an event, a turn or a merge).
//!
//!
//! The generator lives in `procedural`; the other sources (real-log
//! readers, families, mining, MCAP corpora) sit beside it and share
//! `source`'s registry.

pub mod compose;
pub mod families;
pub mod mcap_corpus;
pub(crate) mod mcap_read;
pub mod mining;
pub mod procedural;
pub mod readers;
pub mod source;

// The generator's modules at their old paths (`harness_scenarios::road`, ...).
pub use procedural::{assemble, draw, events, freeway, intersection, params, path, road, spawn, traffic};

pub use assemble::generate_scene;
pub use params::{EventProbabilities, FamilyWeights, ParamError, ProceduralParams, Range};
pub use source::{ScenarioSource, SourceContext, SourceError, build_source};
