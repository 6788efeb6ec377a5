//! `sweep:` on a source: a grid or a seeded random sample of parameter
//! values, expanded into one source per point (its name labelled by the
//! point's values).

use super::*;

/// The most points a sweep may expand into.
pub const MAX_SWEEP_POINTS: usize = 10_000;

/// A parsed `sweep:`.
#[derive(Debug)]
pub(super) enum SweepSpec {
    Grid(BTreeMap<String, Vec<Value>>),
    Random { n: usize, params: BTreeMap<String, Dist> },
}

/// What a random sweep draws one parameter from.
#[derive(Debug)]
pub(super) enum Dist {
    /// Uniform over [min, max]: integers when both bounds are integers,
    /// else reals rounded to 3 decimals (readable source names).
    Range(Value, Value),
    /// Uniform over a list of values.
    Choice(Vec<Value>),
}

pub(super) fn parse_sweep(v: &Value) -> Result<SweepSpec, String> {
    let map = v.as_object().ok_or("`sweep` must be a mapping")?;
    if !map.contains_key("random") {
        let mut grid = BTreeMap::new();
        for (path, values) in map {
            let values = values
                .as_array()
                .ok_or_else(|| format!("sweep `{path}` must list values (or use `random:`)"))?;
            if values.is_empty() {
                return Err(format!("sweep `{path}` lists no value"));
            }
            grid.insert(path.clone(), values.clone());
        }
        return Ok(SweepSpec::Grid(grid));
    }
    if let Some(k) = map.keys().find(|k| *k != "random" && *k != "params") {
        return Err(format!(
            "unknown key `{k}` in a random sweep (expected `random` and `params`)"
        ));
    }
    let n = map["random"]
        .as_u64()
        .filter(|n| (1..=MAX_SWEEP_POINTS as u64).contains(n))
        .ok_or_else(|| format!("sweep `random` must be a number of points in 1..={MAX_SWEEP_POINTS}"))?
        as usize;
    let ps = map
        .get("params")
        .and_then(Value::as_object)
        .filter(|m| !m.is_empty())
        .ok_or("a random sweep needs `params: {path: {min, max} | [values]}`")?;
    let mut params = BTreeMap::new();
    for (path, d) in ps {
        let dist = match d {
            Value::Array(vs) if !vs.is_empty() => Dist::Choice(vs.clone()),
            Value::Object(m) => {
                if let Some(k) = m.keys().find(|k| *k != "min" && *k != "max") {
                    return Err(format!("sweep `{path}`: unknown key `{k}` (expected `min` and `max`)"));
                }
                let (lo, hi) = match (m.get("min"), m.get("max")) {
                    (Some(a), Some(b)) if a.is_number() && b.is_number() => (a.clone(), b.clone()),
                    _ => return Err(format!("sweep `{path}` needs numeric `min` and `max`")),
                };
                let (a, b) = (lo.as_f64().unwrap_or(f64::NAN), hi.as_f64().unwrap_or(f64::NAN));
                if !(a.is_finite() && b.is_finite() && a <= b) {
                    return Err(format!("sweep `{path}`: `min` must not exceed `max`"));
                }
                Dist::Range(lo, hi)
            }
            _ => return Err(format!("sweep `{path}` must be `{{min, max}}` or a non-empty list")),
        };
        params.insert(path.clone(), dist);
    }
    Ok(SweepSpec::Random { n, params })
}

/// `params` with `point`'s values set at their dotted paths.
pub(super) fn apply_point(params: &Value, point: &BTreeMap<String, Value>) -> Result<Value, String> {
    let mut p = if params.is_null() {
        serde_json::json!({})
    } else {
        params.clone()
    };
    for (path, v) in point {
        let mut node = &mut p;
        let keys: Vec<&str> = path.split('.').collect();
        for (i, key) in keys.iter().enumerate() {
            let map = node
                .as_object_mut()
                .ok_or_else(|| format!("sweep `{path}`: `{key}` is not inside a mapping"))?;
            if i + 1 == keys.len() {
                map.insert(key.to_string(), v.clone());
                break;
            }
            node = map.entry(key.to_string()).or_insert_with(|| serde_json::json!({}));
        }
    }
    Ok(p)
}

pub(super) fn point_label(point: &BTreeMap<String, Value>) -> String {
    point
        .iter()
        .map(|(path, v)| {
            let shown = match v {
                Value::String(s) => s.clone(),
                other => other.to_string(),
            };
            format!("{path}={shown}")
        })
        .collect::<Vec<_>>()
        .join(",")
}

/// The points of a sweep, in order: grid combinations with the first path
/// (sorted) varying slowest; random draws in draw order.
pub(super) fn sweep_points(spec: &SweepSpec, seed: u64, entry: &str) -> Result<Vec<BTreeMap<String, Value>>, String> {
    match spec {
        SweepSpec::Grid(grid) => {
            let total = grid.values().try_fold(1usize, |acc, v| acc.checked_mul(v.len()));
            if total.is_none_or(|t| t > MAX_SWEEP_POINTS) {
                return Err(format!("the sweep expands into more than {MAX_SWEEP_POINTS} sources"));
            }
            let mut out = vec![BTreeMap::new()];
            for (path, values) in grid {
                out = out
                    .iter()
                    .flat_map(|p| {
                        values.iter().map(move |v| {
                            let mut p = p.clone();
                            p.insert(path.clone(), v.clone());
                            p
                        })
                    })
                    .collect();
            }
            Ok(out)
        }
        SweepSpec::Random { n, params } => {
            let mut out = Vec::with_capacity(*n);
            let mut seen = BTreeSet::new();
            for k in 0..*n {
                // One stream per point: adding points never changes earlier ones.
                let mut rng = derive_rng(seed, &format!("sweep:{entry}"), k as u64, "random_sweep");
                // A repeat of an earlier point is redrawn from the same
                // stream (small integer ranges repeat often), a few times.
                let mut tries = 0;
                let point = loop {
                    let point = draw_point(params, &mut rng);
                    if seen.insert(point_label(&point)) {
                        break point;
                    }
                    tries += 1;
                    if tries == 64 {
                        return Err(format!(
                            "random sweep point {k} keeps repeating earlier ones ({}); widen the ranges or draw fewer points",
                            point_label(&point)
                        ));
                    }
                };
                out.push(point);
            }
            Ok(out)
        }
    }
}

/// One random sweep point (parameters in sorted path order).
pub(super) fn draw_point(
    params: &BTreeMap<String, Dist>,
    rng: &mut harness_core::rng::HarnessRng,
) -> BTreeMap<String, Value> {
    let mut point = BTreeMap::new();
    for (path, dist) in params {
        let v = match dist {
            Dist::Choice(vs) => vs[(rng.next_u64() % vs.len() as u64) as usize].clone(),
            Dist::Range(lo, hi) => match (lo.as_i64(), hi.as_i64()) {
                (Some(a), Some(b)) => {
                    let span = (b - a) as u64 + 1;
                    Value::from(a + (rng.next_u64() % span) as i64)
                }
                _ => {
                    let (a, b) = (lo.as_f64().unwrap_or(0.0), hi.as_f64().unwrap_or(0.0));
                    let u = harness_core::rng::unit_f64(rng);
                    let x = ((a + u * (b - a)) * 1000.0).round() / 1000.0;
                    serde_json::Number::from_f64(x).map_or(Value::Null, Value::Number)
                }
            },
        };
        point.insert(path.clone(), v);
    }
    point
}
