//! Freeway road geometry: the straight, curved and on-ramp merge families.
//! All three are one-way carriageways of parallel lanes offset from one
//! reference curve (its left edge, the median), so neighbouring lanes share
//! sample indices. The curved family integrates a piecewise-linear
//! curvature profile (clothoid transitions into constant-curvature arcs,
//! single bends and S-bends); the merge family adds a parabolic on-ramp
//! joining an acceleration lane that ends with a taper, with a rounded gore
//! nose so the offroad sign stays right around it.

use crate::draw::{chance, int_in, uniform};
use crate::path::{LanePath, SampledCurve, reversed};
use crate::road::{Family, FeatureBuilder, Lane, Road, SdcPlan, SpawnZone};
use harness_core::rng::HarnessRng;
use harness_core::scene::MapFeatureKind as K;
use std::f64::consts::PI;

/// What the family builders need to know about the scene being generated.
#[derive(Clone, Copy, Debug)]
pub struct RoadSpec {
    /// Lanes per direction.
    pub lanes: usize,
    /// Posted speed limit, m/s.
    pub speed_limit: f64,
    /// Seconds from the start of burn-in to the current index.
    pub t_current: f64,
    /// Seconds from the start of burn-in to the last logged step.
    pub t_total: f64,
}

impl RoadSpec {
    /// Fastest any driver goes (desired speeds reach 1.2x the limit).
    pub fn max_speed(&self) -> f64 {
        self.speed_limit * 1.25 + 1.0
    }
}

/// Distance behind and ahead of the SDC's start that gets initial traffic.
pub const TRAFFIC_BEHIND: f64 = 120.0;
pub const TRAFFIC_AHEAD: f64 = 260.0;
/// Road beyond the SDC's farthest possible position: the 50 m route
/// extension plus room for its leaders.
const DOWNSTREAM_MARGIN: f64 = 160.0;

/// Piecewise-linear curvature profile: (arc length, curvature) breakpoints.
fn curvature_profile(rng: &mut HarnessRng, length: f64) -> Vec<(f64, f64)> {
    let mut pts = vec![(0.0, 0.0)];
    let mut s = uniform(rng, 60.0, 200.0);
    pts.push((s, 0.0));
    let mut kappa = 0.0f64;
    while s < length {
        let transition = uniform(rng, 40.0, 110.0);
        let next = if kappa == 0.0 {
            let sign = if chance(rng, 0.5) { 1.0 } else { -1.0 };
            sign / uniform(rng, 150.0, 700.0)
        } else if chance(rng, 0.4) {
            // S-bend: straight into the opposite curvature.
            -kappa.signum() / uniform(rng, 150.0, 700.0)
        } else {
            0.0
        };
        s += transition;
        pts.push((s, next));
        s += if next == 0.0 {
            uniform(rng, 40.0, 200.0)
        } else {
            uniform(rng, 60.0, 260.0)
        };
        pts.push((s, next));
        kappa = next;
    }
    pts
}

fn eval_profile(pts: &[(f64, f64)], s: f64) -> f64 {
    match pts.iter().position(|p| p.0 > s) {
        None => pts.last().map_or(0.0, |p| p.1),
        Some(0) => pts[0].1,
        Some(k) => {
            let (s0, k0) = pts[k - 1];
            let (s1, k1) = pts[k];
            k0 + (k1 - k0) * (s - s0) / (s1 - s0)
        }
    }
}

/// Cross-section of a carriageway: offsets are to the left of the reference
/// curve (the median edge), lanes numbered from the left.
struct Section {
    width: f64,
    median_shoulder: f64,
}

impl Section {
    fn lane_center(&self, k: usize) -> f64 {
        -(self.median_shoulder + (k as f64 + 0.5) * self.width)
    }
    fn line(&self, k: usize) -> f64 {
        -(self.median_shoulder + k as f64 * self.width)
    }
}

/// Builds a straight, curved or merge road.
pub fn build(family: Family, rng: &mut HarnessRng, spec: &RoadSpec) -> Road {
    let n = spec.lanes.max(1);
    let sec = Section {
        width: uniform(rng, 3.5, 3.8),
        median_shoulder: uniform(rng, 0.6, 1.8),
    };
    let right_shoulder = uniform(rng, 0.6, 2.0);
    let limit = spec.speed_limit;
    let origin = [uniform(rng, -300.0, 300.0), uniform(rng, -300.0, 300.0)];
    let yaw0 = uniform(rng, -PI, PI);

    // Longitudinal layout along the reference (metres from its start).
    let sdc_speed = limit * uniform(rng, 0.85, 1.0);
    let mut merge = None;
    let (sdc_lane, sdc_s, on_ramp);
    if family == Family::Merge {
        let ramp_speed = 0.8 * limit;
        // The SDC reaches the aux lane (or the merge area) around the current step.
        let ramp_len = uniform(rng, 110.0, 170.0).max(ramp_speed * (spec.t_current + 3.0) + 15.0);
        let aux_start = (ramp_len + uniform(rng, 30.0, 60.0)).max(sdc_speed * (spec.t_current + 3.0) + 40.0);
        let aux_len = uniform(rng, 120.0, 240.0);
        let depth = uniform(rng, 18.0, 32.0);
        merge = Some((aux_start - ramp_len, aux_start, aux_start + aux_len, depth));
        on_ramp = chance(rng, 0.5);
        let lead = spec.t_current + uniform(rng, -2.0, 3.0);
        if on_ramp {
            sdc_lane = n; // the ramp, see below
            sdc_s = (ramp_len - ramp_speed * lead).clamp(5.0, ramp_len + aux_len - 60.0);
        } else {
            sdc_lane = if chance(rng, 0.7) {
                n - 1
            } else {
                int_in(rng, 0, n as i64 - 1) as usize
            };
            sdc_s = (aux_start - sdc_speed * lead).max(TRAFFIC_BEHIND.min(aux_start * 0.5));
        }
    } else {
        on_ramp = false;
        sdc_lane = int_in(rng, 0, n as i64 - 1) as usize;
        sdc_s = uniform(rng, 100.0, 160.0);
    }
    let sdc_main_s = match merge {
        Some((ramp_start, ..)) if on_ramp => ramp_start + sdc_s,
        _ => sdc_s,
    };
    let mut length = sdc_main_s + spec.max_speed() * spec.t_total + DOWNSTREAM_MARGIN;
    if let Some((_, _, aux_end, _)) = merge {
        length = length.max(aux_end + 200.0);
    }

    let reference = match family {
        Family::Curved => {
            let profile = curvature_profile(rng, length);
            SampledCurve::integrate(origin, yaw0, length, |s| eval_profile(&profile, s))
        }
        _ => SampledCurve::integrate(origin, yaw0, length, |_| 0.0),
    };
    let npts = reference.len();
    let kind = K::LaneFreeway;

    let mut lanes: Vec<Lane> = (0..n)
        .map(|k| {
            let o = sec.lane_center(k);
            Lane::new(LanePath::new(&reference.offset(0..npts, |_| o)), kind, limit)
        })
        .collect();
    for k in 1..n {
        Road::neighbours(&mut lanes, (k - 1) as u32, k as u32);
    }

    // Merge: ramp (index n) and acceleration lane (index n + 1).
    let idx = |s: f64| ((s / length) * (npts - 1) as f64).round().clamp(0.0, (npts - 1) as f64) as usize;
    let right_boundary = sec.line(n);
    let aux_center = right_boundary - 0.5 * sec.width;
    let mut merge_idx = None;
    if let Some((ramp_start, aux_start, aux_end, depth)) = merge {
        let (i0, ia, ib) = (idx(ramp_start), idx(aux_start), idx(aux_end));
        let dev = move |j: usize| {
            if j >= ia {
                0.0
            } else {
                let sig = (ia - j) as f64 / (ia - i0) as f64;
                depth * sig * sig
            }
        };
        let ramp_pts = reference.offset(i0..ia + 1, |j| aux_center - dev(j));
        let mut ramp = Lane::new(LanePath::new(&ramp_pts), kind, 0.8 * limit);
        ramp.ref_index0 = i0 as i64;
        ramp.changes_in = false;
        ramp.changes_out = false;
        let mut aux = Lane::new(
            LanePath::new(&reference.offset(ia..ib + 1, |_| aux_center)),
            kind,
            limit,
        );
        aux.ref_index0 = ia as i64;
        aux.dead_end = true;
        aux.changes_in = false;
        lanes.push(ramp);
        lanes.push(aux);
        Road::connect(&mut lanes, n as u32, n as u32 + 1);
        lanes[n + 1].left = Some(n as u32 - 1);
        lanes[n - 1].right = Some(n as u32 + 1);
        merge_idx = Some((i0, ia, ib, dev));
    }

    let mut fb = FeatureBuilder::new(lanes.len());
    // Lane markings: yellow on the median side, broken white between lanes.
    fb.push(K::RoadLineSolidSingleYellow, reference.offset(0..npts, |_| sec.line(0)));
    for k in 1..n {
        fb.push(K::RoadLineBrokenSingleWhite, reference.offset(0..npts, |_| sec.line(k)));
    }
    // Median edge, reversed so the road is on its left.
    fb.push(K::RoadEdgeMedian, reversed(reference.offset(0..npts, |_| 0.0)));
    match merge_idx {
        None => {
            fb.push(
                K::RoadLineSolidSingleWhite,
                reference.offset(0..npts, |_| right_boundary),
            );
            fb.push(
                K::RoadEdgeBoundary,
                reference.offset(0..npts, |_| right_boundary - right_shoulder),
            );
        }
        Some((i0, ia, ib, dev)) => {
            let taper = ((60.0 / length) * (npts - 1) as f64).round() as usize;
            let ic = (ib + taper).min(npts - 1);
            // Gore: main edge up to the nose, a rounded nose, the ramp's left edge back.
            const GORE_SHOULDER: f64 = 0.5;
            const NOSE_WIDTH: f64 = 1.0;
            let nose = (i0..ia).rev().find(|&j| dev(j) >= NOSE_WIDTH).unwrap_or(i0);
            let main_edge = right_boundary - GORE_SHOULDER;
            let mut gore = SampledCurve::default();
            gore.pts = reference.offset(0..nose + 1, |_| main_edge);
            let h = reference.heading[nose];
            let (sh, ch) = h.sin_cos();
            let half = 0.5 * dev(nose);
            let p = reference.pts[nose];
            let o = main_edge - half;
            let center = [p[0] - o * sh, p[1] + o * ch];
            let nose_arc = SampledCurve::arc(center, half, h + 0.5 * PI, -PI);
            gore.pts.extend_from_slice(&nose_arc.pts[1..nose_arc.pts.len() - 1]);
            gore.pts
                .extend(reversed(reference.offset(i0..nose + 1, |j| main_edge - dev(j))));
            fb.push(K::RoadEdgeBoundary, gore.pts);
            // Outer edge: ramp right edge, acceleration lane, taper, main road.
            let aux_w = |j: usize| {
                if j <= ib {
                    sec.width
                } else if j < ic {
                    sec.width * (1.0 - (j - ib) as f64 / (ic - ib) as f64)
                } else {
                    0.0
                }
            };
            fb.push(
                K::RoadEdgeBoundary,
                reference.offset(i0..npts, |j| right_boundary - aux_w(j) - dev(j) - right_shoulder),
            );
            fb.push(
                K::RoadLineSolidSingleWhite,
                reference.offset(0..nose + 1, |_| right_boundary),
            );
            fb.push(
                K::RoadLineBrokenSingleWhite,
                reference.offset(ia..ib + 1, |_| right_boundary),
            );
            fb.push(
                K::RoadLineSolidSingleWhite,
                reference.offset(i0..ic + 1, |j| right_boundary - aux_w(j) - dev(j)),
            );
            fb.push(
                K::RoadLineSolidSingleWhite,
                reference.offset(ic..npts, |_| right_boundary),
            );
        }
    }

    let mut spawn: Vec<SpawnZone> = (0..n)
        .map(|k| SpawnZone {
            lane: k as u32,
            s_lo: (sdc_main_s - TRAFFIC_BEHIND).max(3.0),
            s_hi: sdc_main_s + TRAFFIC_AHEAD,
        })
        .collect();
    let mut tags = Vec::new();
    let route = if family == Family::Merge {
        let ramp_len = lanes[n].path.length();
        spawn.push(SpawnZone {
            lane: n as u32,
            s_lo: 3.0,
            s_hi: ramp_len - 3.0,
        });
        spawn.push(SpawnZone {
            lane: n as u32 + 1,
            s_lo: 0.0,
            s_hi: lanes[n + 1].path.length() - 50.0,
        });
        if on_ramp {
            tags.push("maneuver:merge");
            vec![n as u32, n as u32 + 1]
        } else {
            vec![sdc_lane as u32]
        }
    } else {
        vec![sdc_lane as u32]
    };
    let sdc = SdcPlan {
        route,
        s: sdc_s,
        speed: sdc_speed,
        tags,
    };
    Road {
        family,
        lanes,
        features: fb.features,
        signals: Vec::new(),
        spawn,
        sdc,
        street: false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use harness_core::rng::rng_from_seed;
    use harness_core::roadgraph::RoadEdgeIndex;

    fn spec(lanes: usize) -> RoadSpec {
        RoadSpec {
            lanes,
            speed_limit: 29.0,
            t_current: 6.0,
            t_total: 14.0,
        }
    }

    #[test]
    fn lane_centres_are_on_road_and_edges_oriented() {
        for (seed, family) in [
            (1, Family::Straight),
            (2, Family::Curved),
            (3, Family::Merge),
            (4, Family::Merge),
        ] {
            let mut rng = rng_from_seed(seed);
            let road = build(family, &mut rng, &spec(3));
            let edges = RoadEdgeIndex::new(&road.features);
            for (li, lane) in road.lanes.iter().enumerate() {
                for p in lane.path.pts.iter().step_by(5) {
                    let d = edges.signed_distance(*p).unwrap();
                    assert!(d < -1.0, "{family:?} lane {li} centre at {p:?} has signed distance {d}");
                }
                assert!(lane.path.max_abs_curvature < 0.05);
            }
        }
    }
}
