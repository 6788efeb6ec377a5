//! Long-tail mining (`kind: long_tail`): scores every scene of a nested
//! base source by difficulty features computed on its log from the current
//! index on, and keeps the hardest (`top_k` or `top_percent`), or, with
//! `selection: random`, the same number drawn uniformly as a control set.
//!
//! Features (all on the logged ego against every other valid object):
//! - `min_ttc`: smallest time-to-collision with an object ahead in the
//!   ego's corridor (ego heading frame; lateral overlap of the boxes plus
//!   0.3 m), gap / closing speed at constant speeds, capped at 10 s.
//! - `required_decel`: largest closing^2 / (2 gap) over the same pairs, the
//!   constant deceleration that avoids that conflict, capped at 10 m/s^2.
//! - `closest_approach`: smallest box-to-box distance, capped at 30 m.
//! - `lane_changes`: objects within 30 m of the ego whose lateral offset to
//!   the ego route varies by more than 2.5 m while that close.
//! - `density`: mean number of objects within 30 m of the ego per step.
//! - `rarity`: ln(N / n_key) / ln(N) for the scene's manoeuvre key (its
//!   sorted `maneuver:` tags, `none` without) among the N candidates.
//!
//! Score = 0.30 ttc + 0.25 decel + 0.15 approach + 0.10 lane_changes +
//! 0.10 density + 0.10 rarity, each term in [0, 1]: ttc = 1 - min_ttc / 6,
//! decel = required_decel / 6, approach = 1 - closest_approach / 5,
//! lane_changes / 2, density / 20 (all clamped), rarity as is. The top
//! selection orders by score (descending), ties by index; every selected
//! scene gets tags `mined:score=0.7-0.8` and one per feature bucket
//! (`mined:ttc=1-2`, `mined:decel=2-4`, ...). Scoring runs on scoped
//! threads over a fixed index partition, so the result does not depend on
//! the thread count.

use crate::families::{BaseSpec, bad_serde, bucket, build_base, push_tags, split_base};
use crate::source::{ScenarioSource, SourceContext, SourceError};
use harness_core::geometry::{OrientedBox, boxes_overlap, point_segment_distance};
use harness_core::rng::derive_rng;
use harness_core::roadgraph::ArcPolyline;
use harness_core::scene::Scene;
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Caps of the raw features.
pub const TTC_CAP: f64 = 10.0;
pub const DECEL_CAP: f64 = 10.0;
pub const APPROACH_CAP: f64 = 30.0;
/// Radius of "near the ego" for density and lane changes, m.
pub const NEAR: f64 = 30.0;
/// Lateral variation that counts as a lane change, m.
pub const LANE_CHANGE_SHIFT: f64 = 2.5;
/// Lateral margin of the ego corridor for TTC, m.
pub const CORRIDOR_MARGIN: f64 = 0.3;

/// Weights of the score terms (documented in the module doc and docs/scenarios.md).
pub const WEIGHTS: Weights = Weights {
    ttc: 0.30,
    decel: 0.25,
    approach: 0.15,
    lane_changes: 0.10,
    density: 0.10,
    rarity: 0.10,
};

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Weights {
    pub ttc: f64,
    pub decel: f64,
    pub approach: f64,
    pub lane_changes: f64,
    pub density: f64,
    pub rarity: f64,
}

/// Raw difficulty features of one scene.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Features {
    pub min_ttc: f64,
    pub required_decel: f64,
    pub closest_approach: f64,
    pub lane_changes: u32,
    pub density: f64,
    pub rarity: f64,
    /// Manoeuvre key the rarity is computed from.
    pub maneuver: String,
}

/// Features and the combined score of one scene.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Scores {
    pub features: Features,
    pub score: f64,
}

fn clamp01(v: f64) -> f64 {
    if v.is_finite() { v.clamp(0.0, 1.0) } else { 0.0 }
}

impl Scores {
    pub fn from_features(features: Features) -> Self {
        let w = WEIGHTS;
        let f = &features;
        let score = w.ttc * clamp01(1.0 - f.min_ttc / 6.0)
            + w.decel * clamp01(f.required_decel / 6.0)
            + w.approach * clamp01(1.0 - f.closest_approach / 5.0)
            + w.lane_changes * clamp01(f.lane_changes as f64 / 2.0)
            + w.density * clamp01(f.density / 20.0)
            + w.rarity * clamp01(f.rarity);
        Self { features, score }
    }

    /// The tags a selected scene gets.
    pub fn tags(&self) -> Vec<String> {
        let f = &self.features;
        vec![
            format!(
                "mined:score={}",
                bucket(self.score, &[0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9])
            ),
            format!("mined:ttc={}", bucket(f.min_ttc, &[0.0, 1.0, 2.0, 4.0, 6.0])),
            format!("mined:decel={}", bucket(f.required_decel, &[0.0, 1.0, 2.0, 4.0, 6.0])),
            format!(
                "mined:approach={}",
                bucket(f.closest_approach, &[0.0, 0.5, 1.0, 2.0, 5.0])
            ),
            format!("mined:lane_changes={}", bucket(f.lane_changes as f64, &[0.0, 1.0, 2.0])),
            format!("mined:density={}", bucket(f.density, &[0.0, 5.0, 10.0, 20.0])),
            format!("mined:rarity={}", bucket(f.rarity, &[0.0, 0.2, 0.4, 0.6, 0.8])),
        ]
    }
}

/// The manoeuvre key of a scene: its sorted `maneuver:` tags, or `none`.
pub fn maneuver_key(scene: &Scene) -> String {
    let mut m: Vec<&str> = scene
        .tags
        .iter()
        .filter(|t| t.starts_with("maneuver:"))
        .map(String::as_str)
        .collect();
    m.sort();
    if m.is_empty() { "none".into() } else { m.join("+") }
}

/// Smallest distance between two boxes (0 when they overlap).
pub fn box_distance(a: &OrientedBox, b: &OrientedBox) -> f64 {
    if boxes_overlap(a, b) {
        return 0.0;
    }
    let (ca, cb) = (a.corners(), b.corners());
    let mut best = f64::INFINITY;
    for (pts, edges) in [(&ca, &cb), (&cb, &ca)] {
        for p in pts.iter() {
            for k in 0..4 {
                best = best.min(point_segment_distance(*p, edges[k], edges[(k + 1) % 4]));
            }
        }
    }
    best
}

/// The log features of one scene (`rarity` left at 0: it needs the corpus).
pub fn scene_features(scene: &Scene) -> Features {
    let log = &scene.log;
    let ego = scene.sdc;
    let (le, we) = (scene.objects[ego].length, scene.objects[ego].width);
    let route = ArcPolyline::new(&scene.route);
    let mut f = Features {
        min_ttc: TTC_CAP,
        required_decel: 0.0,
        closest_approach: APPROACH_CAP,
        maneuver: maneuver_key(scene),
        ..Default::default()
    };
    let mut near_offsets: Vec<(f64, f64)> = vec![(f64::INFINITY, f64::NEG_INFINITY); scene.num_objects()];
    let (mut near_sum, mut near_steps) = (0usize, 0usize);
    for t in scene.current_index..scene.num_steps() {
        if !log.is_valid(ego, t) {
            continue;
        }
        let e = log.state(ego, t);
        let eb = scene.log_box(ego, t);
        let (sy, cy) = e.yaw.sin_cos();
        let v_e = e.speed();
        near_steps += 1;
        for i in 0..scene.num_objects() {
            if i == ego || !log.is_valid(i, t) {
                continue;
            }
            let o = log.state(i, t);
            let (lo, wo) = (scene.objects[i].length, scene.objects[i].width);
            let (rx, ry) = (o.x - e.x, o.y - e.y);
            let centre = rx.hypot(ry);
            if centre < NEAR {
                near_sum += 1;
                if let Some(p) = route.project([o.x, o.y]) {
                    let r = &mut near_offsets[i];
                    *r = (r.0.min(p.lateral), r.1.max(p.lateral));
                }
            }
            let ob = scene.log_box(i, t);
            if centre - eb.radius() - ob.radius() < f.closest_approach {
                f.closest_approach = f.closest_approach.min(box_distance(&eb, &ob));
            }
            let dx = rx * cy + ry * sy;
            let dy = -rx * sy + ry * cy;
            let dyaw = o.yaw - e.yaw;
            let half_long = 0.5 * lo * dyaw.cos().abs() + 0.5 * wo * dyaw.sin().abs();
            let half_lat = 0.5 * lo * dyaw.sin().abs() + 0.5 * wo * dyaw.cos().abs();
            if dx <= 0.0 || dy.abs() >= 0.5 * we + half_lat + CORRIDOR_MARGIN {
                continue;
            }
            let gap = dx - 0.5 * le - half_long;
            let closing = v_e - (o.vx * cy + o.vy * sy);
            if gap <= 0.0 {
                f.min_ttc = 0.0;
                f.required_decel = DECEL_CAP;
            } else if closing > 0.0 {
                f.min_ttc = f.min_ttc.min(gap / closing);
                f.required_decel = f.required_decel.max((closing * closing / (2.0 * gap)).min(DECEL_CAP));
            }
        }
    }
    f.lane_changes = near_offsets
        .iter()
        .filter(|(lo, hi)| hi - lo > LANE_CHANGE_SHIFT)
        .count() as u32;
    f.density = if near_steps > 0 {
        near_sum as f64 / near_steps as f64
    } else {
        0.0
    };
    f
}

/// Scores every scene of `source` (index order), rarity included.
pub fn score_corpus(source: &dyn ScenarioSource) -> Result<Vec<Scores>, SourceError> {
    let n = source.len() as usize;
    let threads = std::thread::available_parallelism().map_or(1, |t| t.get()).clamp(1, 16);
    let mut features: Vec<Option<Result<Features, SourceError>>> = (0..n).map(|_| None).collect();
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|k| {
                scope.spawn(move || {
                    (k..n)
                        .step_by(threads)
                        .map(|i| (i, source.scene(i as u64).map(|s| scene_features(&s))))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        for h in handles {
            for (i, r) in h.join().expect("scoring threads do not panic") {
                features[i] = Some(r);
            }
        }
    });
    let mut out = Vec::with_capacity(n);
    for r in features {
        out.push(r.expect("every index is scored")?);
    }
    let mut counts: BTreeMap<String, usize> = BTreeMap::new();
    for f in &out {
        *counts.entry(f.maneuver.clone()).or_default() += 1;
    }
    let ln_n = (n as f64).ln();
    Ok(out
        .into_iter()
        .map(|mut f| {
            f.rarity = if n > 1 {
                (n as f64 / counts[&f.maneuver] as f64).ln() / ln_n
            } else {
                0.0
            };
            Scores::from_features(f)
        })
        .collect())
}

/// Which scenes a mined source keeps.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Selection {
    /// The highest scores.
    #[default]
    Top,
    /// The same number drawn uniformly (a control set).
    Random,
}

/// Parameters of `kind: long_tail` (besides `base`).
#[derive(Clone, Debug, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct MineConfig {
    /// Keep this many scenes.
    pub top_k: Option<u64>,
    /// Keep this percentage of the candidates (rounded up, at least 1).
    pub top_percent: Option<f64>,
    pub selection: Selection,
    /// Seed of the random selection (set from the source seed).
    #[serde(skip)]
    pub seed: u64,
}

impl MineConfig {
    pub fn validate(&self) -> Result<(), SourceError> {
        let bad = |field: &str, message: String| SourceError::BadParams {
            field: Some(field.into()),
            message,
        };
        match (self.top_k, self.top_percent) {
            (Some(_), Some(_)) => Err(bad("top_k", "give either `top_k` or `top_percent`, not both".into())),
            (None, None) => Err(bad(
                "top_k",
                "a `long_tail` source needs `top_k` or `top_percent`".into(),
            )),
            (Some(0), None) => Err(bad("top_k", "`top_k` must be at least 1".into())),
            (None, Some(p)) if !(p.is_finite() && p > 0.0 && p <= 100.0) => Err(bad(
                "top_percent",
                format!("`top_percent` must be in (0, 100], got {p}"),
            )),
            _ => Ok(()),
        }
    }

    /// Number of scenes kept out of `n` candidates.
    pub fn keep(&self, n: u64) -> u64 {
        let k = match (self.top_k, self.top_percent) {
            (Some(k), _) => k,
            (None, Some(p)) => ((p / 100.0) * n as f64 - 1e-9).ceil().max(1.0) as u64,
            (None, None) => n,
        };
        k.min(n)
    }
}

/// Orders (index, scores) by score descending, ties by index.
pub fn rank(scores: Vec<Scores>) -> Vec<(u64, Scores)> {
    let mut ranked: Vec<(u64, Scores)> = scores.into_iter().enumerate().map(|(i, s)| (i as u64, s)).collect();
    ranked.sort_by(|a, b| b.1.score.total_cmp(&a.1.score).then(a.0.cmp(&b.0)));
    ranked
}

/// Mines `source`: the kept (index, scores), best first for `top`, by
/// index for `random`.
pub fn mine(source: &dyn ScenarioSource, config: &MineConfig) -> Result<Vec<(u64, Scores)>, SourceError> {
    config.validate()?;
    let scores = score_corpus(source)?;
    let k = config.keep(scores.len() as u64) as usize;
    Ok(match config.selection {
        Selection::Top => {
            let mut r = rank(scores);
            r.truncate(k);
            r
        }
        Selection::Random => {
            let mut rng = derive_rng(config.seed, "long_tail", 0, "random_selection");
            let mut idx: Vec<u64> = (0..scores.len() as u64).collect();
            for i in 0..k {
                let j = i + (rng.next_u64() % (idx.len() - i) as u64) as usize;
                idx.swap(i, j);
            }
            idx.truncate(k);
            idx.sort();
            idx.into_iter().map(|i| (i, scores[i as usize].clone())).collect()
        }
    })
}

/// The selected indices as JSON: `{"weights": {...}, "selected":
/// [{"index", "score", "features"}...]}` in selection order.
pub fn selection_json(selected: &[(u64, Scores)]) -> serde_json::Value {
    serde_json::json!({
        "weights": WEIGHTS,
        "selected": selected
            .iter()
            .map(|(i, s)| serde_json::json!({"index": i, "score": s.score, "features": s.features}))
            .collect::<Vec<_>>(),
    })
}

/// Writes `selection_json` (pretty, trailing newline) to `path`.
pub fn write_selection_json(path: &std::path::Path, selected: &[(u64, Scores)]) -> std::io::Result<()> {
    let mut text = serde_json::to_string_pretty(&selection_json(selected)).map_err(std::io::Error::other)?;
    text.push('\n');
    harness_core::fsio::write_atomic(path, text.as_bytes())
}

/// `kind: long_tail` as a source: scene i is the i-th selected base scene,
/// tagged with its scores.
pub struct LongTailSource {
    pub base: Box<dyn ScenarioSource>,
    pub selected: Vec<(u64, Scores)>,
}

impl ScenarioSource for LongTailSource {
    /// The base source's notices (this source builds it).
    fn warnings(&self) -> Vec<String> {
        self.base.warnings()
    }

    fn len(&self) -> u64 {
        self.selected.len() as u64
    }

    fn scene(&self, index: u64) -> Result<Scene, SourceError> {
        let (base_index, scores) = self
            .selected
            .get(index as usize)
            .ok_or_else(|| SourceError::BadParams {
                field: None,
                message: format!("scene {index} beyond the {} mined scenes", self.selected.len()),
            })?;
        let mut scene = self.base.scene(*base_index)?;
        push_tags(&mut scene, scores.tags());
        Ok(scene)
    }
}

/// The most base scenes a `long_tail` source scores.
pub const MAX_MINED_BASE: u64 = 100_000;

/// Builds `kind: long_tail` (mines the base at build time).
pub fn build(
    count: Option<u64>,
    params: &serde_json::Value,
    ctx: &SourceContext,
) -> Result<Box<dyn ScenarioSource>, SourceError> {
    let (base_spec, rest): (BaseSpec, _) = split_base(params, "long_tail")?;
    let mut config: MineConfig = serde_json::from_value(rest).map_err(|e| bad_serde(e, ""))?;
    config.seed = ctx.seed;
    config.validate()?;
    let base = build_base(&base_spec, count, ctx)?;
    // Every base scene is generated and scored when the suite resolves
    // (also by `check`): bound that work before starting it.
    if base.len() > MAX_MINED_BASE {
        return Err(SourceError::BadParams {
            field: Some("base".into()),
            message: format!(
                "the long_tail base has {} scenes; at most {MAX_MINED_BASE} are scored (lower the base `count`)",
                base.len()
            ),
        });
    }
    let selected = mine(base.as_ref(), &config)?;
    Ok(Box::new(LongTailSource { base, selected }))
}
