//! The procedural generator of harness's embedded corpus, one module per
//! stage: `params` (YAML keys, validation), `path` (sampled curves and
//! lane projection), `road` (lane graph and map model), `freeway` and
//! `intersection` (road geometry per family), `spawn` (vehicles, drivers,
//! initial placement), `traffic` (IDM, MOBIL, steering, bicycle steps),
//! `events` (hard events), `draw` (the seeded draws every stage uses),
//! `assemble` (scene assembly, SDC, route, tags; `generate_scene`).

pub mod assemble;
pub mod draw;
pub mod events;
pub mod freeway;
pub mod intersection;
pub mod params;
pub mod path;
pub mod road;
pub mod spawn;
pub mod traffic;
