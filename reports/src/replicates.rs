//! Statistics over training replicates, after rliable (Agarwal et al.,
//! NeurIPS 2021, "Deep RL at the edge of the statistical precipice"): a
//! learned row trained N times is summarised by the mean over its runs, the
//! interquartile mean (IQM), a bootstrap 95% interval that resamples both
//! the runs and the scenes, and, for a pair of rows, the probability of
//! improvement and the paired difference that claims and gates decide on.
//!
//! Every replicate is evaluated on the same scenes, so scenes and runs are
//! crossed factors: one bootstrap sample draws the runs with replacement
//! and, independently, the scenes with replacement, and applies the same
//! scene draw to every run (and, for a pair of rows, to both rows). A
//! metric's value on a run is the ratio of its sums over the drawn scenes
//! (episodes that set it, numerators over denominators), so rates with a
//! denominator (stuck) and means (log ADE) are handled alike. The draws come
//! from fixed seeds derived from the row names, so the bytes are the same at
//! any thread count and across runs. This module owns the arithmetic; the
//! summary fills its rows from it and the render shows them.

use harness_core::EpisodeRecord;
use harness_core::rng::{HarnessRng, index_below, mix, rng_from_seed, stable_hash};

use crate::metric::{METRICS, Metric, Reading};
use crate::summary::Interval;

/// Bootstrap samples behind every replicate interval.
pub const BOOTSTRAP_SAMPLES: usize = 2000;
/// Root seed of every bootstrap stream (mixed with the row names and metric).
pub const BOOTSTRAP_SEED: u64 = 0x5EED_B007_2021;
/// The method, as the report and summary.json name it.
pub const BOOTSTRAP_METHOD: &str = "two-factor percentile bootstrap (training runs and scenes resampled with replacement, \
     crossed), 2000 samples, seed 0x5EED_B007_2021";

/// The sums of one metric over the episodes of one (replicate, scene) cell:
/// the numerator (true flags, or the sum of values) and the denominator
/// (episodes where the metric is defined).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Cell {
    pub num: f64,
    pub den: f64,
}

/// One report row's episodes folded into cells.
#[derive(Clone, Debug, PartialEq)]
pub struct RowCells {
    pub agent: String,
    pub agent_index: u32,
    /// The replicate ids present, ascending (`[0]` for a row that is not
    /// replicated).
    pub replicates: Vec<u32>,
    /// `cells[metric][replicate slot][scene slot]`.
    cells: Vec<Vec<Vec<Cell>>>,
}

/// Every row's cells over one shared list of scenes.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SuiteCells {
    /// The scene indices present in the records, ascending; a scene slot is
    /// a position here.
    pub scenes: Vec<u32>,
    pub rows: Vec<RowCells>,
}

/// One episode's contribution to a cell's numerator (1 or 0 for a flag,
/// the value for a mean), `None` where the metric is undefined (then the
/// denominator does not count the episode either).
fn contribution(reading: Reading, m: &harness_core::EpisodeMetrics) -> Option<f64> {
    match reading {
        Reading::Flag(get, _) => Some(get(m) as u8 as f64),
        Reading::MaybeFlag(get, _) => get(m).map(|b| b as u8 as f64),
        Reading::Value(get, _) => get(m).filter(|v| v.is_finite()),
    }
}

impl SuiteCells {
    /// Folds records into cells; rows in `agent_index` order.
    pub fn from_records(records: &[EpisodeRecord]) -> Self {
        let mut scenes: Vec<u32> = records.iter().map(|r| r.scenario_index).collect();
        scenes.sort_unstable();
        scenes.dedup();
        let mut keys: Vec<(u32, &str)> = records.iter().map(|r| (r.agent_index, r.agent.as_str())).collect();
        keys.sort_unstable();
        keys.dedup();
        let rows = keys
            .into_iter()
            .map(|(agent_index, agent)| {
                let mine: Vec<&EpisodeRecord> = records
                    .iter()
                    .filter(|r| r.agent_index == agent_index && r.agent == agent)
                    .collect();
                let mut replicates: Vec<u32> = mine.iter().map(|r| r.replicate).collect();
                replicates.sort_unstable();
                replicates.dedup();
                let mut cells = vec![vec![vec![Cell::default(); scenes.len()]; replicates.len()]; METRICS.len()];
                for r in mine {
                    let rep = replicates.binary_search(&r.replicate).unwrap_or(0);
                    let scene = scenes.binary_search(&r.scenario_index).unwrap_or(0);
                    for (mi, def) in METRICS.iter().enumerate() {
                        if let Some(v) = contribution(def.reading, &r.metrics) {
                            let c = &mut cells[mi][rep][scene];
                            c.num += v;
                            c.den += 1.0;
                        }
                    }
                }
                RowCells {
                    agent: agent.to_string(),
                    agent_index,
                    replicates,
                    cells,
                }
            })
            .collect();
        SuiteCells { scenes, rows }
    }

    /// The row named `agent`.
    pub fn row(&self, agent: &str) -> Option<&RowCells> {
        self.rows.iter().find(|r| r.agent == agent)
    }
}

fn ratio(num: f64, den: f64) -> Option<f64> {
    (den > 0.0).then(|| num / den)
}

impl RowCells {
    pub fn num_replicates(&self) -> usize {
        self.replicates.len()
    }

    /// The metric's value on each replicate (all scenes), in replicate order.
    pub fn replicate_values(&self, metric: Metric) -> Vec<Option<f64>> {
        self.cells[metric.index()]
            .iter()
            .map(|scenes| {
                let (n, d) = scenes.iter().fold((0.0, 0.0), |(n, d), c| (n + c.num, d + c.den));
                ratio(n, d)
            })
            .collect()
    }

    /// Each replicate's value with the scenes weighted by how often a
    /// bootstrap sample drew them.
    fn weighted_values(&self, metric: Metric, weights: &[f64], out: &mut Vec<Option<f64>>) {
        out.clear();
        for scenes in &self.cells[metric.index()] {
            let (mut n, mut d) = (0.0, 0.0);
            for (c, &w) in scenes.iter().zip(weights) {
                if w != 0.0 {
                    n += w * c.num;
                    d += w * c.den;
                }
            }
            out.push(ratio(n, d));
        }
    }
}

/// The mean of the defined values (`None` when none is).
pub fn mean_defined(values: &[Option<f64>]) -> Option<f64> {
    mean(&values.iter().flatten().copied().collect::<Vec<_>>())
}

/// The interquartile mean, rliable's IQM: scipy's `trim_mean(x, 0.25)`,
/// the mean after cutting `floor(n / 4)` values from each end of the sorted
/// values (5 runs: the middle 3; 4 runs: the middle 2).
pub fn iqm(values: &[f64]) -> Option<f64> {
    if values.is_empty() || values.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let cut = v.len() / 4;
    let kept = &v[cut..v.len() - cut];
    Some(kept.iter().sum::<f64>() / kept.len() as f64)
}

/// The `q`-quantile of sorted values by linear interpolation (numpy's
/// default, which rliable's percentile intervals use).
pub fn quantile_sorted(sorted: &[f64], q: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let pos = q.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let (i, frac) = (pos.floor() as usize, pos - pos.floor());
    let hi = sorted[(i + 1).min(sorted.len() - 1)];
    Some(sorted[i] + frac * (hi - sorted[i]))
}

/// The percentile 95% interval of bootstrap statistics.
pub fn percentile_interval(mut stats: Vec<f64>) -> Option<Interval> {
    stats.retain(|v| v.is_finite());
    stats.sort_by(f64::total_cmp);
    Some(Interval {
        lo: quantile_sorted(&stats, 0.025)?,
        hi: quantile_sorted(&stats, 0.975)?,
    })
}

/// rliable's probability of improvement of X over Y on one task: the
/// Mann-Whitney statistic over every pair of runs, `P(X better than Y)`
/// with ties counted half. "Better" is lower unless `higher_is_better`.
pub fn probability_of_improvement(x: &[f64], y: &[f64], higher_is_better: bool) -> Option<f64> {
    if x.is_empty() || y.is_empty() {
        return None;
    }
    let mut s = 0.0;
    for &a in x {
        for &b in y {
            let better = if higher_is_better { a > b } else { a < b };
            s += if better {
                1.0
            } else if a == b {
                0.5
            } else {
                0.0
            };
        }
    }
    Some(s / (x.len() * y.len()) as f64)
}

/// One bootstrap sample's scene weights: how often each of `n` scenes was drawn.
fn draw_scene_weights(rng: &mut HarnessRng, n: usize, out: &mut [f64]) {
    out.fill(0.0);
    for _ in 0..n {
        out[index_below(rng, n)] += 1.0;
    }
}

fn draw_indices(rng: &mut HarnessRng, n: usize, out: &mut Vec<usize>) {
    out.clear();
    out.extend((0..n).map(|_| index_below(rng, n)));
}

fn picked(values: &[Option<f64>], idx: &[usize]) -> Vec<f64> {
    idx.iter().filter_map(|&i| values[i]).collect()
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// One row's metric over its replicates.
#[derive(Clone, Debug, PartialEq)]
pub struct ReplicateStat {
    /// Per replicate, in replicate order (`None`: undefined on that run).
    pub values: Vec<Option<f64>>,
    /// Mean over the replicates where the metric is defined.
    pub mean: Option<f64>,
    pub iqm: Option<f64>,
    /// The bootstrap 95% interval of the mean ([`BOOTSTRAP_METHOD`]).
    pub interval: Option<Interval>,
}

/// Every metric of a row over its replicates (in [`METRICS`] order), from
/// one bootstrap stream per row: each sample draws the runs and the scenes
/// once and evaluates every metric on that draw.
pub fn row_stats(row: &RowCells) -> Vec<ReplicateStat> {
    let n_rep = row.num_replicates();
    let n_scenes = row.cells.first().and_then(|m| m.first()).map_or(0, Vec::len);
    let mut rng = rng_from_seed(mix(&[BOOTSTRAP_SEED, stable_hash(&row.agent)]));
    let mut samples: Vec<Vec<f64>> = vec![Vec::with_capacity(BOOTSTRAP_SAMPLES); METRICS.len()];
    let (mut weights, mut reps, mut values) = (vec![0.0; n_scenes], Vec::new(), Vec::new());
    if n_scenes > 0 && n_rep > 0 {
        for _ in 0..BOOTSTRAP_SAMPLES {
            draw_indices(&mut rng, n_rep, &mut reps);
            draw_scene_weights(&mut rng, n_scenes, &mut weights);
            for (mi, def) in METRICS.iter().enumerate() {
                row.weighted_values(def.metric, &weights, &mut values);
                if let Some(m) = mean(&picked(&values, &reps)) {
                    samples[mi].push(m);
                }
            }
        }
    }
    METRICS
        .iter()
        .zip(samples)
        .map(|(def, s)| {
            let values = row.replicate_values(def.metric);
            let defined: Vec<f64> = values.iter().flatten().copied().collect();
            ReplicateStat {
                mean: mean_defined(&values),
                iqm: iqm(&defined),
                interval: percentile_interval(s),
                values,
            }
        })
        .collect()
}

/// How a claim compares X with Y.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Relation {
    /// X better than Y: the paired interval of X - factor x Y lies wholly
    /// on the better side of 0.
    #[default]
    Better,
    /// X no worse than Y: the paired interval reaches 0 or the better side
    /// (X is not shown to be worse).
    NoWorse,
}

/// The outcome of comparing two rows on one metric.
#[derive(Clone, Debug, PartialEq)]
pub struct Comparison {
    /// Means over replicates of X and of Y.
    pub x: Option<f64>,
    pub y: Option<f64>,
    /// X - factor x Y, and its paired bootstrap 95% interval.
    pub difference: Option<f64>,
    pub interval: Option<Interval>,
    /// Whether the claim holds on the aggregate.
    pub holds: bool,
    /// Replicates of X at which the claim held on their own (X_k against
    /// Y_k when Y has as many replicates, else against Y's mean), and N.
    pub held_at: usize,
    pub replicates: usize,
    /// P(X better than Y) over replicate pairs, and its bootstrap interval.
    pub poi: Option<f64>,
    pub poi_interval: Option<Interval>,
}

/// Compares rows `x` and `y` on `metric`: X - factor x Y over replicates,
/// resampled together (the same scene draw for both rows; the same run
/// draw when they have as many runs, which pairs X's run k with Y's, as a
/// CIMRL replicate is paired with the BC replicate it was built on).
pub fn compare(x: &RowCells, y: &RowCells, metric: Metric, factor: f64, relation: Relation) -> Comparison {
    let hib = metric.higher_is_better();
    let (nx, ny) = (x.num_replicates(), y.num_replicates());
    let paired = nx == ny;
    let n_scenes = x.cells[metric.index()].first().map_or(0, Vec::len);
    let xv = x.replicate_values(metric);
    let yv = y.replicate_values(metric);
    let (xm, ym) = (mean_defined(&xv), mean_defined(&yv));
    let difference = xm.zip(ym).map(|(a, b)| a - factor * b);
    let mut rng = rng_from_seed(mix(&[
        BOOTSTRAP_SEED,
        stable_hash(&x.agent),
        stable_hash(&y.agent),
        stable_hash(metric.name()),
    ]));
    let (mut diffs, mut pois) = (Vec::new(), Vec::new());
    let (mut weights, mut rx, mut ry) = (vec![0.0; n_scenes], Vec::new(), Vec::new());
    let (mut wx, mut wy) = (Vec::new(), Vec::new());
    if n_scenes > 0 && nx > 0 && ny > 0 {
        for _ in 0..BOOTSTRAP_SAMPLES {
            draw_indices(&mut rng, nx, &mut rx);
            if paired {
                ry.clone_from(&rx);
            } else {
                draw_indices(&mut rng, ny, &mut ry);
            }
            draw_scene_weights(&mut rng, n_scenes, &mut weights);
            x.weighted_values(metric, &weights, &mut wx);
            y.weighted_values(metric, &weights, &mut wy);
            let (px, py) = (picked(&wx, &rx), picked(&wy, &ry));
            if let (Some(a), Some(b)) = (mean(&px), mean(&py)) {
                diffs.push(a - factor * b);
            }
            let scaled: Vec<f64> = py.iter().map(|b| factor * b).collect();
            if let Some(p) = probability_of_improvement(&px, &scaled, hib) {
                pois.push(p);
            }
        }
    }
    let interval = percentile_interval(diffs);
    // A difference on the claim's side of 0, in the metric's direction
    // (below 0 for lower-is-better): strictly better, or not worse.
    let on_side = |d: f64| {
        let d = if hib { -d } else { d };
        match relation {
            Relation::Better => d < 0.0,
            Relation::NoWorse => d <= 0.0,
        }
    };
    // "Better" needs the whole interval on its side (its worst end there);
    // "no worse" only its best end.
    let holds = interval.is_some_and(|i| {
        let (best, worst) = if hib { (i.hi, i.lo) } else { (i.lo, i.hi) };
        on_side(match relation {
            Relation::Better => worst,
            Relation::NoWorse => best,
        })
    });
    let held_one = |a: f64, b: f64| on_side(a - factor * b);
    let held_at = xv
        .iter()
        .enumerate()
        .filter(|(k, a)| {
            let b = if paired { yv[*k] } else { ym };
            matches!((a, b), (Some(a), Some(b)) if held_one(*a, b))
        })
        .count();
    let xs: Vec<f64> = xv.iter().flatten().copied().collect();
    let ys: Vec<f64> = yv.iter().flatten().map(|b| factor * b).collect();
    Comparison {
        x: xm,
        y: ym,
        difference,
        interval,
        holds,
        held_at,
        replicates: nx,
        poi: probability_of_improvement(&xs, &ys, hib),
        poi_interval: percentile_interval(pois),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn iqm_is_scipy_trim_mean_at_a_quarter() {
        // scipy.stats.trim_mean([5, 1, 4, 2, 3], 0.25) = mean(2, 3, 4) = 3.
        assert_eq!(iqm(&[5.0, 1.0, 4.0, 2.0, 3.0]), Some(3.0));
        // 4 values: floor(4 / 4) = 1 cut each end: mean(2, 10) = 6.
        assert_eq!(iqm(&[100.0, 2.0, 10.0, 0.0]), Some(6.0));
        // 8 values: 2 cut each end: mean(3, 4, 5, 6) = 4.5.
        assert_eq!(iqm(&[8.0, 7.0, 6.0, 5.0, 4.0, 3.0, 2.0, 1.0]), Some(4.5));
        // Fewer than 4: nothing cut.
        assert_eq!(iqm(&[1.0, 2.0, 6.0]), Some(3.0));
        assert_eq!(iqm(&[]), None);
        assert_eq!(iqm(&[1.0, f64::NAN]), None);
        // The Waymax CIMRL collisions over 5 seeds: 11.00 11.00
        // 11.25 11.50 12.25 -> IQM mean(11.00, 11.25, 11.50) = 11.25.
        assert!(close(iqm(&[11.0, 11.0, 11.25, 11.5, 12.25]).unwrap(), 11.25));
    }

    #[test]
    fn quantiles_interpolate_like_numpy() {
        let s = [1.0, 2.0, 3.0, 4.0, 5.0];
        // numpy.percentile([1..5], 2.5) = 1.1, (97.5) = 4.9.
        assert!(close(quantile_sorted(&s, 0.025).unwrap(), 1.1));
        assert!(close(quantile_sorted(&s, 0.975).unwrap(), 4.9));
        assert_eq!(quantile_sorted(&s, 0.5), Some(3.0));
        assert_eq!(quantile_sorted(&[], 0.5), None);
    }

    #[test]
    fn probability_of_improvement_counts_pairs_with_ties_half() {
        // Lower is better: x = [1, 3], y = [2, 3]: pairs (1<2) 1, (1<3) 1,
        // (3<2) 0, (3=3) 0.5 -> 2.5 / 4.
        assert_eq!(probability_of_improvement(&[1.0, 3.0], &[2.0, 3.0], false), Some(0.625));
        // Higher is better flips it: (1>2) 0, (1>3) 0, (3>2) 1, tie 0.5.
        assert_eq!(probability_of_improvement(&[1.0, 3.0], &[2.0, 3.0], true), Some(0.375));
        // P(X > Y) + P(Y > X) = 1 (rliable's definition is antisymmetric).
        let (a, b) = ([0.1, 0.4, 0.2], [0.3, 0.2]);
        let p = probability_of_improvement(&a, &b, true).unwrap();
        let q = probability_of_improvement(&b, &a, true).unwrap();
        assert!(close(p + q, 1.0));
        assert_eq!(probability_of_improvement(&[], &[1.0], true), None);
    }

    /// A row with one metric's cells given as per-(replicate, scene) flags.
    fn row(name: &str, flags: &[&[u8]]) -> RowCells {
        let ci = Metric::Collision.index();
        let mut cells = vec![vec![vec![Cell::default(); flags[0].len()]; flags.len()]; METRICS.len()];
        for (r, scenes) in flags.iter().enumerate() {
            for (s, &f) in scenes.iter().enumerate() {
                cells[ci][r][s] = Cell {
                    num: f as f64,
                    den: 1.0,
                };
            }
        }
        RowCells {
            agent: name.into(),
            agent_index: 0,
            replicates: (0..flags.len() as u32).collect(),
            cells,
        }
    }

    #[test]
    fn row_stats_mean_iqm_and_a_bootstrap_interval_that_covers_the_spread() {
        let r = row(
            "x",
            &[
                &[1, 0, 0, 0],
                &[1, 1, 0, 0],
                &[0, 0, 0, 0],
                &[1, 1, 1, 0],
                &[1, 0, 0, 0],
            ],
        );
        let s = &row_stats(&r)[Metric::Collision.index()];
        assert_eq!(s.values, vec![Some(0.25), Some(0.5), Some(0.0), Some(0.75), Some(0.25)]);
        assert!(close(s.mean.unwrap(), 0.35));
        // Sorted 0, .25, .25, .5, .75: middle three -> 1/3.
        assert!(close(s.iqm.unwrap(), 1.0 / 3.0));
        let i = s.interval.unwrap();
        // (Scene resampling can carry a run above its own value: <= 1.)
        assert!(i.lo < 0.35 && 0.35 < i.hi && i.lo >= 0.0 && i.hi <= 1.0, "{i:?}");
        // Runs that agree still vary with the scenes drawn: two scenes give
        // 0, 0.5 or 1, and the interval spans the scene spread.
        let flat = row("flat", &[&[1, 0], &[1, 0], &[1, 0]]);
        let f = &row_stats(&flat)[Metric::Collision.index()];
        assert_eq!((f.interval.unwrap().lo, f.interval.unwrap().hi), (0.0, 1.0));
        // A row whose every episode collides has a zero-width interval at 1.
        let one = row("one", &[&[1, 1, 1]]);
        let o = &row_stats(&one)[Metric::Collision.index()];
        assert_eq!((o.interval.unwrap().lo, o.interval.unwrap().hi), (1.0, 1.0));
        // Same input, same bytes.
        assert_eq!(row_stats(&r), row_stats(&r));
    }

    #[test]
    fn the_bootstrap_of_two_runs_on_one_scene_is_the_hand_computed_one() {
        // One scene, runs 0 and 1: a sample's mean is 0, 0.5 or 1 with
        // probability 1/4, 1/2, 1/4, so the 2.5% and 97.5% quantiles are 0
        // and 1, and about half the samples sit at 0.5.
        let r = row("two", &[&[0], &[1]]);
        let s = &row_stats(&r)[Metric::Collision.index()];
        assert_eq!(s.interval, Some(Interval { lo: 0.0, hi: 1.0 }));
        assert_eq!(s.mean, Some(0.5));
        let mut rng = rng_from_seed(1);
        let (mut reps, mut halves) = (Vec::new(), 0);
        for _ in 0..4000 {
            draw_indices(&mut rng, 2, &mut reps);
            halves += (reps[0] != reps[1]) as u32;
        }
        assert!((1800..2200).contains(&halves), "{halves}");
    }

    #[test]
    fn a_clear_paired_difference_holds_and_a_null_one_does_not() {
        let x = row("x", &[&[0, 0, 0, 1], &[0, 0, 0, 0], &[0, 0, 1, 0]]);
        let y = row("y", &[&[1, 1, 1, 1], &[1, 1, 0, 1], &[1, 1, 1, 1]]);
        let c = compare(&x, &y, Metric::Collision, 1.0, Relation::Better);
        assert!(close(c.difference.unwrap(), 2.0 / 12.0 - 11.0 / 12.0));
        assert!(c.holds && c.interval.unwrap().hi < 0.0, "{c:?}");
        assert_eq!((c.held_at, c.replicates), (3, 3));
        // Every x run beats every y run.
        assert_eq!(c.poi, Some(1.0));
        // Against itself: the difference is 0 in every sample.
        let s = compare(&x, &x, Metric::Collision, 1.0, Relation::Better);
        assert_eq!(s.interval, Some(Interval { lo: 0.0, hi: 0.0 }));
        assert!(!s.holds && s.held_at == 0);
        assert!(compare(&x, &x, Metric::Collision, 1.0, Relation::NoWorse).holds);
        assert_eq!(s.poi, Some(0.5));
        // A factor: x below half of y.
        let h = compare(&x, &y, Metric::Collision, 0.5, Relation::Better);
        assert!(close(h.difference.unwrap(), 2.0 / 12.0 - 0.5 * 11.0 / 12.0));
        // An unreplicated y: each x run is held against y's one value.
        let y1 = row("y1", &[&[0, 0, 1, 0]]);
        let u = compare(&x, &y1, Metric::Collision, 1.0, Relation::Better);
        assert_eq!(u.held_at, 1, "{u:?}");
        assert!(!u.holds);
    }

    #[test]
    fn cells_fold_records_by_row_replicate_and_scene() {
        let mut recs = crate::fixtures::records();
        let extra: Vec<_> = recs
            .iter()
            .filter(|r| r.agent == "cimrl")
            .map(|r| {
                let mut r = r.clone();
                r.replicate = 1;
                r.metrics.collision = true;
                r
            })
            .collect();
        recs.extend(extra);
        let cells = SuiteCells::from_records(&recs);
        let c = cells.row("cimrl").unwrap();
        assert_eq!(c.replicates, vec![0, 1]);
        // The fixture's cimrl never collides; replicate 1 always does.
        assert_eq!(c.replicate_values(Metric::Collision), vec![Some(0.0), Some(1.0)]);
        assert_eq!(cells.row("bc").unwrap().replicates, vec![0]);
    }
}
