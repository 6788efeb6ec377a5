//! The one table of reported metrics. Each metric is declared once, in
//! [`METRICS`]: its name (in specs, gates, frames and the summary JSON),
//! label and unit (tables), kind (a rate over episodes or a mean), the
//! direction that is better, how it is read from an episode record, and
//! the Waymax metric it reproduces where it has one. The episodes frame's
//! metric columns, the summary's aggregations and rows, the summary JSON
//! and the `All metrics` table all iterate this table, and so does
//! `readback` (each row's `Reading` also stores the column back into the
//! record), so adding a metric touches the sim's accumulator
//! (`harness_core::EpisodeMetrics`) and one row here (with its `Metric`
//! variant).

use std::fmt;
use std::str::FromStr;

use harness_core::EpisodeMetrics;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::spec::SpecError;

/// A metric the reports know, by the name specs and gates use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Metric {
    LogAde,
    LogFde,
    Collision,
    AtFaultCollision,
    Offroad,
    KinematicInfeasible,
    ProgressRatio,
    Stuck,
    SdcWrongway,
    SdcOffRoute,
    SdcProgression,
    Flagged,
}

/// Whether a metric is a rate (fraction of episodes) or a mean.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MetricKind {
    Rate,
    Mean,
}

/// How a metric's per-episode value is read from the record, and how
/// `readback` stores its episodes column back into the record (`None` for
/// a metric derived from other fields, like `flagged`); the variant also
/// fixes its column type in the episodes frame.
#[derive(Clone, Copy)]
pub enum Reading {
    /// A rate defined for every episode (boolean column, no nulls).
    Flag(fn(&EpisodeMetrics) -> bool, Option<fn(&mut EpisodeMetrics, bool)>),
    /// A rate whose denominator leaves out the episodes where it is `None`.
    MaybeFlag(
        fn(&EpisodeMetrics) -> Option<bool>,
        Option<fn(&mut EpisodeMetrics, Option<bool>)>,
    ),
    /// A mean over the episodes where it is a finite value.
    Value(
        fn(&EpisodeMetrics) -> Option<f64>,
        Option<fn(&mut EpisodeMetrics, Option<f64>)>,
    ),
}

/// One row of [`METRICS`].
#[derive(Clone, Copy)]
pub struct MetricDef {
    pub metric: Metric,
    pub name: &'static str,
    pub label: &'static str,
    /// Shown in absolute tables: `%` for rates, `m` for distances, none
    /// for ratios.
    pub unit: Option<&'static str>,
    pub kind: MetricKind,
    /// Baseline gates use it to decide which direction is "worse".
    pub higher_is_better: bool,
    pub reading: Reading,
    /// The Waymax metric this one reproduces, where it has one.
    pub waymax: Option<&'static str>,
}

/// Every metric, in report column order (summary JSON fields, `All
/// metrics` columns).
pub const METRICS: [MetricDef; 12] = [
    MetricDef {
        metric: Metric::LogAde,
        name: "log_ade",
        label: "Log ADE",
        unit: Some("m"),
        kind: MetricKind::Mean,
        higher_is_better: false,
        reading: Reading::Value(|m| m.log_ade, Some(|m, v| m.log_ade = v)),
        waymax: Some("log_divergence (mean over steps)"),
    },
    MetricDef {
        metric: Metric::LogFde,
        name: "log_fde",
        label: "Log FDE",
        unit: Some("m"),
        kind: MetricKind::Mean,
        higher_is_better: false,
        reading: Reading::Value(|m| m.log_fde, Some(|m, v| m.log_fde = v)),
        waymax: Some("log_divergence (last valid step)"),
    },
    MetricDef {
        metric: Metric::Collision,
        name: "collision",
        label: "Collision",
        unit: Some("%"),
        kind: MetricKind::Rate,
        higher_is_better: false,
        reading: Reading::Flag(|m| m.collision, Some(|m, v| m.collision = v)),
        waymax: Some("overlap"),
    },
    MetricDef {
        metric: Metric::AtFaultCollision,
        name: "at_fault_collision",
        label: "At-fault collision",
        unit: Some("%"),
        kind: MetricKind::Rate,
        higher_is_better: false,
        reading: Reading::Flag(|m| m.at_fault_collision, Some(|m, v| m.at_fault_collision = v)),
        waymax: None,
    },
    MetricDef {
        metric: Metric::Offroad,
        name: "offroad",
        label: "Offroad",
        unit: Some("%"),
        kind: MetricKind::Rate,
        higher_is_better: false,
        reading: Reading::Flag(|m| m.offroad, Some(|m, v| m.offroad = v)),
        waymax: Some("offroad"),
    },
    MetricDef {
        metric: Metric::KinematicInfeasible,
        name: "kinematic_infeasible",
        label: "Kin. infeasible",
        unit: Some("%"),
        kind: MetricKind::Rate,
        higher_is_better: false,
        reading: Reading::Flag(|m| m.kinematic_infeasible, Some(|m, v| m.kinematic_infeasible = v)),
        waymax: Some("kinematic_infeasibility"),
    },
    MetricDef {
        metric: Metric::ProgressRatio,
        name: "progress_ratio",
        label: "Progress ratio",
        unit: None,
        kind: MetricKind::Mean,
        higher_is_better: true,
        reading: Reading::Value(|m| m.progress_ratio, Some(|m, v| m.progress_ratio = v)),
        waymax: None,
    },
    MetricDef {
        metric: Metric::Stuck,
        name: "stuck",
        label: "Stuck",
        unit: Some("%"),
        kind: MetricKind::Rate,
        higher_is_better: false,
        reading: Reading::MaybeFlag(|m| m.stuck, Some(|m, v| m.stuck = v)),
        waymax: None,
    },
    MetricDef {
        metric: Metric::SdcWrongway,
        name: "sdc_wrongway",
        label: "Wrong-way",
        unit: Some("%"),
        kind: MetricKind::Rate,
        higher_is_better: false,
        reading: Reading::MaybeFlag(|m| m.sdc_wrongway, Some(|m, v| m.sdc_wrongway = v)),
        waymax: Some("sdc_wrongway"),
    },
    MetricDef {
        metric: Metric::SdcOffRoute,
        name: "sdc_off_route",
        label: "Off-route",
        unit: Some("%"),
        kind: MetricKind::Rate,
        higher_is_better: false,
        reading: Reading::MaybeFlag(|m| m.sdc_off_route, Some(|m, v| m.sdc_off_route = v)),
        waymax: Some("sdc_off_route"),
    },
    MetricDef {
        metric: Metric::SdcProgression,
        name: "sdc_progression",
        label: "Progression",
        unit: None,
        kind: MetricKind::Mean,
        higher_is_better: true,
        reading: Reading::Value(|m| m.sdc_progression, Some(|m, v| m.sdc_progression = v)),
        waymax: Some("sdc_progression (last step)"),
    },
    MetricDef {
        metric: Metric::Flagged,
        name: "flagged",
        label: "Flagged",
        unit: Some("%"),
        kind: MetricKind::Rate,
        higher_is_better: false,
        reading: Reading::Flag(EpisodeMetrics::flagged, None),
        waymax: None,
    },
];

impl Metric {
    /// Every metric, in report column order.
    pub const ALL: [Metric; 12] = {
        let mut all = [Metric::LogAde; 12];
        let mut i = 0;
        while i < METRICS.len() {
            all[i] = METRICS[i].metric;
            i += 1;
        }
        all
    };

    /// The rate metrics, in report column order (relative tables' default).
    pub const RATES: [Metric; 8] = {
        let mut rates = [Metric::LogAde; 8];
        let (mut i, mut n) = (0, 0);
        while i < METRICS.len() {
            if matches!(METRICS[i].kind, MetricKind::Rate) {
                rates[n] = METRICS[i].metric;
                n += 1;
            }
            i += 1;
        }
        assert!(n == 8, "RATES holds every rate metric");
        rates
    };

    /// Its row of [`METRICS`].
    pub fn def(self) -> &'static MetricDef {
        &METRICS[self.index()]
    }

    /// Its position in [`METRICS`] (and in a summary row's statistics).
    pub fn index(self) -> usize {
        self as usize
    }

    /// The name in specs, gates, frames and JSON.
    pub fn name(self) -> &'static str {
        self.def().name
    }

    /// The column label in rendered tables.
    pub fn label(self) -> &'static str {
        self.def().label
    }

    pub fn unit(self) -> Option<&'static str> {
        self.def().unit
    }

    pub fn kind(self) -> MetricKind {
        self.def().kind
    }

    pub fn higher_is_better(self) -> bool {
        self.def().higher_is_better
    }

    /// The valid names, comma-separated (for error messages).
    pub fn valid_names() -> String {
        METRICS.iter().map(|m| m.name).collect::<Vec<_>>().join(", ")
    }
}

// The enum's discriminants are the table's positions.
const _: () = {
    let mut i = 0;
    while i < METRICS.len() {
        assert!(METRICS[i].metric as usize == i, "METRICS is in Metric order");
        i += 1;
    }
};

impl fmt::Display for Metric {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Metric {
    type Err = SpecError;

    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        METRICS
            .iter()
            .find(|m| m.name == s)
            .map(|m| m.metric)
            .ok_or_else(|| SpecError::UnknownMetric {
                name: s.to_string(),
                valid: Metric::valid_names(),
            })
    }
}

impl Serialize for Metric {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for Metric {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_rates_are_the_rate_rows() {
        for m in Metric::ALL {
            assert_eq!(m.name().parse::<Metric>().unwrap(), m);
            assert_eq!(m.kind() == MetricKind::Rate, Metric::RATES.contains(&m), "{m}");
            assert_eq!(m.unit() == Some("%"), m.kind() == MetricKind::Rate, "{m}");
        }
        assert!("log_adee".parse::<Metric>().is_err());
    }
}
