//! Where the RL trainers (SAC and CIMRL) take their scenes from: the
//! procedural corpus (scene indices `0..scenes` of `scene_seed` for
//! training, the `eval_scenes` indices after them held out), or recorded
//! logs (`train.data:`, the same selection as BC's training data: a
//! `log_replay` source's params). Recorded scenes are read once, when the
//! trainer starts, because a source caches only a few files and the
//! trainers visit scenes in a cycling order that would re-read them.
//!
//! A training scene is prepared once, with its `SceneGeometry`, and kept
//! for the trainer's lifetime (`PreparedScene`): the trainers cycle over
//! their scenes, CIMRL meeting each of the waymax row's 320 about three
//! times and SAC's demonstration rounds each several times, and
//! generating a procedural scene (its traffic is simulated) and indexing
//! its road edges took about a fifth of CIMRL's collection. The cache
//! changes no value: generation is a pure function of (params, seed,
//! index), the geometry of the scene. It costs memory: about 0.6 MB per
//! procedural scene (a third the scene, a third the road-edge index, a
//! third the SDC's lane paths), so about 200 MB for 320 training scenes.
//!
//! The split of recorded scenes: every 8th scene of the source (index
//! `i % 8 == 7`) is held out for the learning curve, up to `eval_scenes`
//! of them; at most `scenes` of the others train, picked evenly over the
//! source so that every selected file contributes. The suites evaluate on
//! other files altogether; this split only keeps the learning curve from
//! measuring the scenes it trained on.

use crate::LearnError;
use crate::bc::train::{TrainData, resolve_data};
use crate::error::ConfigError;
use harness_core::{Scene, SceneGeometry};
use harness_scenarios::{ProceduralParams, ScenarioSource, generate_scene};
use std::sync::{Arc, OnceLock};

/// A training scene with its geometry (road-edge index, route, SDC
/// paths), built once per trainer.
pub struct PreparedScene {
    pub scene: Scene,
    pub geometry: SceneGeometry,
}

impl PreparedScene {
    pub fn new(scene: Scene) -> Self {
        let geometry = SceneGeometry::new(&scene);
        Self { scene, geometry }
    }
}

/// The training and held-out scenes of one RL run, the training scenes
/// prepared on first use and kept.
pub struct SceneSet {
    source: Source,
    prepared: Vec<OnceLock<Arc<PreparedScene>>>,
}

enum Source {
    Procedural {
        params: ProceduralParams,
        seed: u64,
        eval_scenes: u64,
    },
    Recorded {
        eval: Vec<Scene>,
    },
}

impl SceneSet {
    /// The scenes of a trainer's config fields.
    pub fn new(
        procedural: &ProceduralParams,
        scene_seed: u64,
        scenes: u64,
        eval_scenes: u64,
        data: Option<&TrainData>,
    ) -> Result<Self, LearnError> {
        let Some(data) = data else {
            return Ok(Self {
                source: Source::Procedural {
                    params: procedural.clone(),
                    seed: scene_seed,
                    eval_scenes,
                },
                prepared: (0..scenes.max(1)).map(|_| OnceLock::new()).collect(),
            });
        };
        let resolved = resolve_data(data).map_err(ConfigError::Data)?;
        let source = &resolved.source;
        let n = source.len();
        let held_out: Vec<u64> = (0..n).filter(|i| i % 8 == 7).take(eval_scenes as usize).collect();
        let rest: Vec<u64> = (0..n).filter(|i| !held_out.contains(i)).collect();
        if rest.is_empty() {
            return Err(ConfigError::TooFewRecordedScenes { scenes: n }.into());
        }
        let take = (scenes as usize).clamp(1, rest.len());
        let picked: Vec<u64> = (0..take).map(|k| rest[k * rest.len() / take]).collect();
        let read = |ids: &[u64]| -> Result<Vec<Scene>, LearnError> {
            ids.iter()
                .map(|&i| {
                    source
                        .scene(i)
                        .map_err(|e| LearnError::from(ConfigError::Data(e.into())))
                })
                .collect()
        };
        let prepared = read(&picked)?
            .into_iter()
            .map(|scene| OnceLock::from(Arc::new(PreparedScene::new(scene))))
            .collect();
        Ok(Self {
            source: Source::Recorded { eval: read(&held_out)? },
            prepared,
        })
    }

    /// Training scenes in the cycle (scene `index % len`).
    pub fn len(&self) -> u64 {
        self.prepared.len() as u64
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The `index`-th training scene (cycling), prepared on first use.
    pub fn train_scene(&self, index: u64) -> Arc<PreparedScene> {
        let i = (index % self.len().max(1)) as usize;
        let slot = &self.prepared[i];
        slot.get_or_init(|| {
            // Recorded scenes are prepared when the set is built, so only
            // procedural ones arrive here.
            let scene = match &self.source {
                Source::Procedural { params, seed, .. } => generate_scene(params, *seed, i as u64),
                Source::Recorded { .. } => unreachable!("recorded training scenes are prepared up front"),
            };
            Arc::new(PreparedScene::new(scene))
        })
        .clone()
    }

    /// The held-out scenes of the learning curve.
    pub fn eval_scenes(&self) -> Vec<Scene> {
        match &self.source {
            Source::Procedural {
                params,
                seed,
                eval_scenes,
            } => (0..*eval_scenes)
                .map(|i| generate_scene(params, *seed, self.len() + i))
                .collect(),
            Source::Recorded { eval, .. } => eval.clone(),
        }
    }

    /// `n` more held-out scenes, for measurements that must not reuse the
    /// scenes a trainer chose its network on (CIMRL's risk calibration):
    /// the procedural indices after the evaluation ones. Recorded data has
    /// no third split, so it gives its evaluation scenes.
    pub fn calibration_scenes(&self, n: u64) -> Vec<Scene> {
        match &self.source {
            Source::Procedural {
                params,
                seed,
                eval_scenes,
            } => (0..n)
                .map(|i| generate_scene(params, *seed, self.len() + eval_scenes + i))
                .collect(),
            Source::Recorded { eval, .. } => eval.clone(),
        }
    }
}

/// The part of a checkpoint key that stands for `data`: the selection
/// without its `data_root` (the same files found elsewhere share the
/// checkpoint) and the fingerprint of the selected files' content.
pub fn data_key(data: &Option<TrainData>) -> Option<(TrainData, String)> {
    let data = data.as_ref()?;
    let mut bare = data.clone();
    if let serde_json::Value::Object(m) = &mut bare.params {
        m.remove("data_root");
    }
    let content = resolve_data(data).map_or_else(|e| format!("unresolved: {e}"), |r| r.fingerprint.clone());
    Some((bare, content))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bc::train::ExampleVehicles;
    use std::path::Path;

    #[test]
    fn procedural_scenes_cycle_and_hold_out_the_next_indices() {
        let p = ProceduralParams::default();
        let set = SceneSet::new(&p, 5, 3, 2, None).unwrap();
        assert_eq!(set.len(), 3);
        assert_eq!(set.train_scene(4).scene.id, generate_scene(&p, 5, 1).id);
        let eval: Vec<String> = set.eval_scenes().into_iter().map(|s| s.id).collect();
        assert_eq!(eval, vec![generate_scene(&p, 5, 3).id, generate_scene(&p, 5, 4).id]);
        let calib: Vec<String> = set.calibration_scenes(2).into_iter().map(|s| s.id).collect();
        assert_eq!(calib, vec![generate_scene(&p, 5, 5).id, generate_scene(&p, 5, 6).id]);
    }

    #[test]
    fn a_training_scene_is_prepared_once_and_is_the_generated_scene() {
        let p = ProceduralParams::default();
        let set = SceneSet::new(&p, 5, 3, 2, None).unwrap();
        let first = set.train_scene(1);
        assert!(
            Arc::ptr_eq(&first, &set.train_scene(4)),
            "index 4 cycles to scene 1, kept"
        );
        let fresh = generate_scene(&p, 5, 1);
        assert_eq!(first.scene, fresh);
        let geometry = SceneGeometry::new(&fresh);
        assert_eq!(first.geometry.log_progress.to_bits(), geometry.log_progress.to_bits());
        assert_eq!(first.geometry.route, geometry.route);
    }

    #[test]
    fn recorded_scenes_split_without_overlap() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/commonroad");
        if !root.join("ngsim").is_dir() {
            eprintln!("notice: {} is absent: recorded RL scene test skipped", root.display());
            return;
        }
        let data = TrainData::new(
            "log_replay",
            serde_json::json!({"format": "commonroad", "data_root": root,
                "files": ["ngsim/USA_US101-1*"], "ego": "every_vehicle", "limit": 60}),
            ExampleVehicles::EveryVehicle,
        );
        let set = SceneSet::new(&ProceduralParams::default(), 0, 20, 4, Some(&data)).unwrap();
        assert_eq!(set.len(), 20);
        let eval: Vec<String> = set.eval_scenes().into_iter().map(|s| s.id).collect();
        assert_eq!(eval.len(), 4);
        let train: Vec<String> = (0..20).map(|i| set.train_scene(i).scene.id.clone()).collect();
        assert!(train.iter().all(|id| !eval.contains(id)), "{train:?} / {eval:?}");
        assert_eq!(set.train_scene(20).scene.id, train[0]);
        // The key part drops data_root and carries the content fingerprint.
        let (bare, content) = data_key(&Some(data)).unwrap();
        assert!(bare.params.get("data_root").is_none());
        assert_eq!(content.len(), 64);
    }
}
