//! Sources made of other sources, beside the sources they compose: `mix`
//! (components one after the other, counts allocated by largest
//! remainder, each scene tagged `mix:<component>`) and `mined` (the scenes
//! a `harness mine` index selected from its base source, tagged with their
//! score bucket). The suite resolver builds their parts (and shows the
//! parts' `warnings`, so these sources add none); the scenes and tags come
//! from here.

use crate::source::{ScenarioSource, SourceError};
use harness_core::Scene;

/// Hamilton's largest-remainder allocation of `total` by `weights`: each
/// gets the floor of its quota, the rest go one each to the largest
/// fractional parts (ties to the earlier component). Deterministic, sums
/// to `total`.
pub fn largest_remainder(total: u64, weights: &[f64]) -> Vec<u64> {
    let sum: f64 = weights.iter().sum();
    if weights.is_empty() || sum.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
        return vec![0; weights.len()];
    }
    let quotas: Vec<f64> = weights.iter().map(|w| total as f64 * w / sum).collect();
    let mut alloc: Vec<u64> = quotas.iter().map(|q| q.floor() as u64).collect();
    let given: u64 = alloc.iter().sum();
    let mut order: Vec<usize> = (0..weights.len()).collect();
    order.sort_by(|&a, &b| {
        let (fa, fb) = (quotas[a] - quotas[a].floor(), quotas[b] - quotas[b].floor());
        fb.total_cmp(&fa).then(a.cmp(&b))
    });
    for &i in order.iter().cycle().take(total.saturating_sub(given) as usize) {
        alloc[i] += 1;
    }
    alloc
}

/// `kind: mix`: its components' scenes one after the other, each tagged
/// `mix:<component>`.
pub struct MixSource {
    parts: Vec<(String, Box<dyn ScenarioSource>)>,
}

impl MixSource {
    /// `(component name, its source)` in mix order.
    pub fn new(parts: Vec<(String, Box<dyn ScenarioSource>)>) -> Self {
        Self { parts }
    }
}

impl ScenarioSource for MixSource {
    fn len(&self) -> u64 {
        self.parts.iter().map(|p| p.1.len()).sum()
    }

    fn scene(&self, index: u64) -> Result<Scene, SourceError> {
        let mut i = index;
        for (name, part) in &self.parts {
            if i < part.len() {
                let mut scene = part.scene(i)?;
                crate::families::push_tags(&mut scene, [format!("mix:{name}")]);
                return Ok(scene);
            }
            i -= part.len();
        }
        Err(SourceError::BadParams {
            field: None,
            message: format!("scene {index} beyond the {} scenes of the mix", self.len()),
        })
    }
}

/// `kind: mined`: the scenes a `harness mine` index selected, rebuilt from
/// the source it recorded, tagged with their score bucket.
pub struct MinedSource {
    base: Box<dyn ScenarioSource>,
    /// (base index, score).
    selected: Vec<(u64, Option<f64>)>,
}

impl MinedSource {
    /// The scenes of `base` at `selected`'s indices, with their scores.
    pub fn new(base: Box<dyn ScenarioSource>, selected: Vec<(u64, Option<f64>)>) -> Self {
        Self { base, selected }
    }
}

impl ScenarioSource for MinedSource {
    fn len(&self) -> u64 {
        self.selected.len() as u64
    }

    fn scene(&self, index: u64) -> Result<Scene, SourceError> {
        let (i, score) = self
            .selected
            .get(index as usize)
            .ok_or_else(|| SourceError::BadParams {
                field: None,
                message: format!("scene {index} beyond the {} mined scenes", self.selected.len()),
            })?;
        let mut scene = self.base.scene(*i)?;
        if let Some(sc) = score {
            let b = crate::families::bucket(*sc, &[0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]);
            crate::families::push_tags(&mut scene, [format!("mined:score={b}")]);
        }
        Ok(scene)
    }
}
