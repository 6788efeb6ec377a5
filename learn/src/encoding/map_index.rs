//! What encoding needs from a scene's map that depends on neither the ego
//! nor the step: each polyline cut into chunks and resampled once
//! (`MapIndex`), with the bounding boxes and circles that let the search
//! for the nearest chunks reject all but the few near the ego, and a
//! thread-local cache so a map is indexed once per thread rather than once
//! per decision (a hit compares the whole map with the cache's copy, except
//! for maps a caller pins with `with_pinned_maps` while it keeps them
//! borrowed: those are compared once per pin). It exists only for speed:
//! the encoder reads the same points it would have resampled itself, and
//! `reference` (tests) proves the result bit-identical. This file owns the
//! index, its cache, the pins and the slack of its rejection tests.

use harness_core::roadgraph::ArcPolyline;
use harness_core::scene::MapPolyline;

use super::EncoderConfig;

/// Slack of the conservative bounding-box and bounding-circle tests, m,
/// plus `RELATIVE_SLACK` times the coordinates' magnitude: far larger than
/// their rounding, so they never drop what the exact test keeps.
const SLACK: f64 = 1e-3;
const RELATIVE_SLACK: f64 = 1e-9;

/// An axis-aligned box (min x, min y, max x, max y) of finite points.
#[derive(Clone, Copy, Debug)]
pub(super) struct BBox([f64; 4]);

impl BBox {
    fn of(points: impl Iterator<Item = [f64; 2]>) -> Option<BBox> {
        let mut b: Option<[f64; 4]> = None;
        for p in points.filter(|p| p[0].is_finite() && p[1].is_finite()) {
            let v = b.get_or_insert([p[0], p[1], p[0], p[1]]);
            *v = [v[0].min(p[0]), v[1].min(p[1]), v[2].max(p[0]), v[3].max(p[1])];
        }
        b.map(BBox)
    }

    fn magnitude(&self) -> f64 {
        self.0.iter().fold(0.0, |m, v| m.max(v.abs()))
    }

    /// Whether (x, y) is within `reach` of the box (squared distances: no
    /// square root in a rejection test).
    pub(super) fn within(&self, x: f64, y: f64, reach: f64) -> bool {
        let [x0, y0, x1, y1] = self.0;
        let dx = (x0 - x).max(x - x1).max(0.0);
        let dy = (y0 - y).max(y - y1).max(0.0);
        dx * dx + dy * dy <= reach * reach
    }
}

/// One map chunk's place in a `MapIndex`.
pub(super) struct ChunkGeom {
    /// Index of the polyline in the scene's map.
    pub(super) poly: usize,
    /// Chunk number along its polyline.
    pub(super) ci: usize,
    /// Bounding circle of the chunk's points.
    pub(super) centre: [f64; 2],
    pub(super) radius: f64,
}

/// What encoding needs from a scene's map that does not depend on the ego
/// or the step, computed once per map: every polyline cut into chunks of
/// `chunk_length` and resampled at `points_per_polyline` points (world
/// coordinates and unit directions), each chunk with a bounding circle and
/// each polyline with a bounding box (the search for the nearest chunks is
/// then a cheap rejection test for all but the few near the ego), and the
/// bounding box of every lane (the ego's speed limit). Resampling every
/// polyline at every decision was most of the encoding's cost.
pub(super) struct MapIndex {
    chunk_length: f64,
    points_per_polyline: usize,
    /// `points_per_polyline` (point, direction) pairs per chunk, chunk-major.
    pub(super) points: Vec<([f64; 2], [f64; 2])>,
    pub(super) chunks: Vec<ChunkGeom>,
    /// Per polyline: its range in `chunks` and the box of its chunk points.
    pub(super) polys: Vec<(std::ops::Range<usize>, Option<BBox>)>,
    /// Per polyline of the map: the box of its finite points.
    pub(super) lane_boxes: Vec<Option<BBox>>,
    /// Largest finite |coordinate| of any point above (for the slack).
    magnitude: f64,
}

impl MapIndex {
    fn new(cfg: &EncoderConfig, map: &[MapPolyline]) -> Self {
        let p = cfg.points_per_polyline;
        let mut points = Vec::new();
        let mut chunks = Vec::new();
        let mut polys = Vec::with_capacity(map.len());
        for (pi, poly) in map.iter().enumerate() {
            let first = chunks.len();
            let line = ArcPolyline::new(&poly.points);
            let mut emit = |ci: usize, pts: &mut dyn Iterator<Item = ([f64; 2], [f64; 2])>| {
                let start = points.len();
                points.extend(pts);
                let own = &points[start..];
                let b = BBox::of(own.iter().map(|(q, _)| *q)).unwrap_or(BBox([0.0; 4]));
                let centre = [(b.0[0] + b.0[2]) / 2.0, (b.0[1] + b.0[3]) / 2.0];
                let radius = own
                    .iter()
                    .map(|(q, _)| (q[0] - centre[0]).hypot(q[1] - centre[1]))
                    .fold(0.0, f64::max);
                chunks.push(ChunkGeom {
                    poly: pi,
                    ci,
                    centre,
                    radius,
                });
            };
            if line.is_empty() {
                if let Some(pt) = poly.points.iter().find(|q| q[0].is_finite() && q[1].is_finite()) {
                    emit(0, &mut std::iter::repeat_n((*pt, [0.0, 0.0]), p));
                }
            } else {
                let n = (line.length() / cfg.chunk_length).ceil().max(1.0) as usize;
                for c in 0..n.min(10_000) {
                    let s0 = c as f64 * cfg.chunk_length;
                    let s1 = (s0 + cfg.chunk_length).min(line.length());
                    emit(
                        c,
                        &mut (0..p).map(|k| {
                            let s = s0 + (s1 - s0) * k as f64 / (p - 1) as f64;
                            let (q, h) = line.at(s);
                            (q, [h.cos(), h.sin()])
                        }),
                    );
                }
            }
            let range = first..chunks.len();
            let bbox = BBox::of(points[first * p..chunks.len() * p].iter().map(|(q, _)| *q));
            polys.push((range, bbox));
        }
        let lane_boxes = map
            .iter()
            .map(|poly| {
                if poly.kind.is_lane() {
                    BBox::of(poly.points.iter().copied())
                } else {
                    None
                }
            })
            .collect::<Vec<_>>();
        let magnitude = polys
            .iter()
            .filter_map(|(_, b)| b.as_ref())
            .chain(lane_boxes.iter().flatten())
            .map(BBox::magnitude)
            .fold(0.0, f64::max);
        Self {
            chunk_length: cfg.chunk_length,
            points_per_polyline: p,
            points,
            chunks,
            polys,
            lane_boxes,
            magnitude,
        }
    }

    /// The slack of the rejection tests around an ego at (x, y).
    pub(super) fn tolerance(&self, x: f64, y: f64) -> f64 {
        SLACK + RELATIVE_SLACK * (self.magnitude + x.abs() + y.abs())
    }

    /// Whether this index was built with `cfg`'s chunking.
    fn fits(&self, cfg: &EncoderConfig) -> bool {
        self.chunk_length.to_bits() == cfg.chunk_length.to_bits() && self.points_per_polyline == cfg.points_per_polyline
    }
}

/// Maps indexed on this thread, most recent last, with a copy of the map
/// each was built from: a hit needs an equal map (exact comparison, so a
/// scene dropped and another allocated in its place can never be served
/// a stale index). 64: a batch of 64 scenes on one thread still hits (a
/// few MB for real maps).
const INDEX_CACHE: usize = 64;

type CachedIndex = (MapSummary, Vec<MapPolyline>, std::rc::Rc<MapIndex>);

/// A cheap summary that tells most unequal maps apart before `same_map`:
/// polyline count, point count, and the bits of the first polyline's first point.
type MapSummary = (usize, usize, [u64; 2]);

fn summary(map: &[MapPolyline]) -> MapSummary {
    let first = map
        .iter()
        .find_map(|p| p.points.first())
        .map_or([0; 2], |q| [q[0].to_bits(), q[1].to_bits()]);
    (map.len(), map.iter().map(|p| p.points.len()).sum(), first)
}

thread_local! {
    static INDEXES: std::cell::RefCell<Vec<CachedIndex>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// A map slice that a caller of `with_pinned_maps` keeps borrowed, by
/// address and length, with the indexes a lookup has found for it.
struct Pin {
    addr: usize,
    len: usize,
    indexes: Vec<std::rc::Rc<MapIndex>>,
}

thread_local! {
    static PINNED: std::cell::RefCell<Vec<Pin>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Runs `f` with `maps` pinned on this thread: the first index lookup of a
/// pinned map compares it with the cache's copy as always, later ones
/// reuse that answer without the comparison (a whole map, read twice per
/// CIMRL decision: once for the BC prior's encoding, once for CIMRL's).
/// Sound because `maps` stay borrowed, hence unchanged, while `f` runs,
/// and no other slice of maps can have the same address and length.
pub fn with_pinned_maps<R>(maps: &[&[MapPolyline]], f: impl FnOnce() -> R) -> R {
    /// Unpins on the way out, unwinding included.
    struct Unpin(usize);
    impl Drop for Unpin {
        fn drop(&mut self) {
            PINNED.with(|p| p.borrow_mut().truncate(self.0));
        }
    }
    let _unpin = PINNED.with(|p| {
        let mut pins = p.borrow_mut();
        let before = pins.len();
        pins.extend(maps.iter().map(|m| Pin {
            addr: m.as_ptr() as usize,
            len: m.len(),
            indexes: Vec::new(),
        }));
        Unpin(before)
    });
    f()
}

/// The `MapIndex` of `map` under `cfg`: the one already found for this
/// pinned map, else from this thread's cache or built.
pub(super) fn cached_index(cfg: &EncoderConfig, map: &[MapPolyline]) -> std::rc::Rc<MapIndex> {
    let (addr, len) = (map.as_ptr() as usize, map.len());
    let is_this = |p: &Pin| p.addr == addr && p.len == len;
    if let Some(ix) = PINNED.with(|p| {
        p.borrow()
            .iter()
            .filter(|p| is_this(p))
            .find_map(|p| p.indexes.iter().find(|ix| ix.fits(cfg)).cloned())
    }) {
        return ix;
    }
    let ix = index_from_cache(cfg, map);
    // Kept by the outermost pin of this map, which lives longest (a
    // nested pin of the same map then finds it too).
    PINNED.with(|p| {
        if let Some(pin) = p.borrow_mut().iter_mut().find(|p| is_this(p)) {
            pin.indexes.push(ix.clone());
        }
    });
    ix
}

/// The `MapIndex` of `map` under `cfg`, from this thread's cache or built.
fn index_from_cache(cfg: &EncoderConfig, map: &[MapPolyline]) -> std::rc::Rc<MapIndex> {
    INDEXES.with(|cell| {
        let mut cache = cell.borrow_mut();
        let sum = summary(map);
        if let Some(at) = cache
            .iter()
            .rposition(|(s, m, ix)| *s == sum && ix.fits(cfg) && same_map(m, map))
        {
            let entry = cache.remove(at);
            let ix = entry.2.clone();
            cache.push(entry);
            return ix;
        }
        let ix = std::rc::Rc::new(MapIndex::new(cfg, map));
        if cache.len() >= INDEX_CACHE {
            cache.remove(0);
        }
        cache.push((sum, map.to_vec(), ix.clone()));
        ix
    })
}

/// The distance from (x, y) to the nearest point of a chunk, bit for bit
/// the reference's `min` over every point's `hypot`, or `None` when the
/// nearest point is clearly beyond `reach`. Squared distances pick the
/// candidates; `hypot` runs only on points within a relative 1e-6 of the
/// smallest square (far beyond rounding), so the minimum is the same value.
/// Points whose square is NaN are skipped: their `hypot` is NaN or
/// infinite, which a `min` starting from infinity ignores.
pub(super) fn chunk_distance(points: &[([f64; 2], [f64; 2])], x: f64, y: f64, reach: f64) -> Option<f64> {
    let sq = |q: &[f64; 2]| {
        let (dx, dy) = (q[0] - x, q[1] - y);
        dx * dx + dy * dy
    };
    let min_sq = points.iter().map(|(q, _)| sq(q)).fold(f64::INFINITY, f64::min);
    if min_sq > reach * reach * (1.0 + 1e-6) && min_sq.is_finite() {
        return None;
    }
    let near = min_sq * (1.0 + 1e-6);
    Some(
        points
            .iter()
            .filter(|(q, _)| sq(q) <= near)
            .map(|(q, _)| (q[0] - x).hypot(q[1] - y))
            .fold(f64::INFINITY, f64::min),
    )
}

/// Whether two maps are equal bit for bit (what `MapIndex::new` reads;
/// unlike `==`, NaN points compare equal to themselves, and the point
/// comparison has no early exit, so it vectorizes).
fn same_map(a: &[MapPolyline], b: &[MapPolyline]) -> bool {
    a.len() == b.len()
        && a.iter().zip(b).all(|(p, q)| {
            p.id == q.id
                && p.kind == q.kind
                && p.speed_limit.map(f64::to_bits) == q.speed_limit.map(f64::to_bits)
                && p.points.len() == q.points.len()
                && p.points.iter().zip(&q.points).fold(0u64, |acc, (u, v)| {
                    acc | (u[0].to_bits() ^ v[0].to_bits()) | (u[1].to_bits() ^ v[1].to_bits())
                }) == 0
        })
}

/// A map's index under the default chunking, outside the cache (tests of
/// the queries that read it).
#[cfg(test)]
pub(super) fn test_index(map: &[MapPolyline]) -> MapIndex {
    MapIndex::new(&EncoderConfig::default(), map)
}

#[cfg(test)]
mod tests {
    use super::*;
    use harness_scenarios::{ProceduralParams, generate_scene};

    fn pins() -> Vec<(usize, usize, usize)> {
        PINNED.with(|p| p.borrow().iter().map(|p| (p.addr, p.len, p.indexes.len())).collect())
    }

    /// A pinned map is looked up in the cache once and then served from its
    /// pin (nested pins of the same map share the outer one's index); an
    /// equal map elsewhere in memory is not pinned; every pin is gone when
    /// its scope ends, a panicking one included.
    #[test]
    fn pins_serve_their_own_map_and_end_with_their_scope() {
        let cfg = EncoderConfig::default();
        let a = generate_scene(&ProceduralParams::default(), 11, 3).map;
        let copy = a.clone();
        let b = generate_scene(&ProceduralParams::default(), 11, 4).map;
        with_pinned_maps(&[&a, &b], || {
            let first = cached_index(&cfg, &a);
            let again = with_pinned_maps(&[&a], || cached_index(&cfg, &a));
            assert!(std::rc::Rc::ptr_eq(&first, &again));
            let _ = cached_index(&cfg, &copy);
            let _ = cached_index(&cfg, &b);
            let counts: Vec<usize> = pins().iter().map(|p| p.2).collect();
            assert_eq!(counts, vec![1, 1], "one index per pinned map, none for the copy");
        });
        assert!(pins().is_empty());
        let unwound = std::panic::catch_unwind(|| with_pinned_maps(&[&a], || panic!("inside a pin")));
        assert!(unwound.is_err());
        assert!(pins().is_empty());
    }
}
