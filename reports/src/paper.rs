//! The CIMRL paper's two result tables as constants (SPEC.md "The paper's
//! tables"), so reports can print the published numbers beside ours. The
//! Waymax table is absolute (Log ADE in m, rates in %); the in-house table is
//! relative to BC = 100. Our scenes differ, so only the shape is comparable.

use serde::{Deserialize, Serialize};

use crate::summary::Metric;

/// Which of the paper's tables.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PaperTable {
    /// Closed loop on WOMD in Waymax (absolute values).
    Waymax,
    /// Nuro's in-house evaluation (relative to BC = 100).
    Inhouse,
}

/// One row of a paper table: the method and its values in the table's units
/// (m for log ADE, % for Waymax rates, BC = 100 for in-house).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaperRow {
    pub method: &'static str,
    pub values: &'static [(Metric, f64)],
}

impl PaperRow {
    /// The paper's value of `metric`, if the table has that column.
    pub fn value(&self, metric: Metric) -> Option<f64> {
        self.values.iter().find(|(m, _)| *m == metric).map(|(_, v)| *v)
    }
}

/// The Waymax table (closed loop, WOMD).
pub const WAYMAX_ROWS: &[PaperRow] = &[
    PaperRow {
        method: "MTR (highest prob)",
        values: &[
            (Metric::LogAde, 29.93),
            (Metric::Collision, 41.29),
            (Metric::Offroad, 14.22),
        ],
    },
    PaperRow {
        method: "MTR (sample)",
        values: &[
            (Metric::LogAde, 30.78),
            (Metric::Collision, 43.28),
            (Metric::Offroad, 15.39),
        ],
    },
    PaperRow {
        method: "SAC",
        values: &[
            (Metric::LogAde, 0.58),
            (Metric::Collision, 18.03),
            (Metric::Offroad, 24.73),
        ],
    },
    PaperRow {
        method: "CIMRL",
        values: &[
            (Metric::LogAde, 1.62),
            (Metric::Collision, 16.76),
            (Metric::Offroad, 21.65),
        ],
    },
];

/// The in-house table (relative to BC = 100).
pub const INHOUSE_ROWS: &[PaperRow] = &[
    PaperRow {
        method: "BC",
        values: &[(Metric::Collision, 100.00), (Metric::Stuck, 100.00)],
    },
    PaperRow {
        method: "CIMRL (BC)",
        values: &[(Metric::Collision, 82.22), (Metric::Stuck, 54.54)],
    },
    PaperRow {
        method: "CIMRL (BC+Heuristics)",
        values: &[(Metric::Collision, 87.64), (Metric::Stuck, 16.98)],
    },
];

impl PaperTable {
    /// The spec name (`waymax`, `inhouse`).
    pub fn name(self) -> &'static str {
        match self {
            PaperTable::Waymax => "waymax",
            PaperTable::Inhouse => "inhouse",
        }
    }

    /// The table's rows, in the paper's order.
    pub fn rows(self) -> &'static [PaperRow] {
        match self {
            PaperTable::Waymax => WAYMAX_ROWS,
            PaperTable::Inhouse => INHOUSE_ROWS,
        }
    }

    /// The row named `method` (exact match).
    pub fn row(self, method: &str) -> Option<&'static PaperRow> {
        self.rows().iter().find(|r| r.method == method)
    }

    /// The metrics the table has columns for.
    pub fn metrics(self) -> &'static [Metric] {
        match self {
            PaperTable::Waymax => &[Metric::LogAde, Metric::Collision, Metric::Offroad],
            PaperTable::Inhouse => &[Metric::Collision, Metric::Stuck],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_values() {
        assert_eq!(
            PaperTable::Waymax.row("CIMRL").unwrap().value(Metric::Collision),
            Some(16.76)
        );
        assert_eq!(PaperTable::Waymax.row("SAC").unwrap().value(Metric::LogAde), Some(0.58));
        assert_eq!(
            PaperTable::Inhouse
                .row("CIMRL (BC+Heuristics)")
                .unwrap()
                .value(Metric::Stuck),
            Some(16.98)
        );
        assert_eq!(PaperTable::Inhouse.row("BC").unwrap().value(Metric::LogAde), None);
        assert!(PaperTable::Waymax.row("BC").is_none());
        for t in [PaperTable::Waymax, PaperTable::Inhouse] {
            for r in t.rows() {
                assert_eq!(r.values.iter().map(|(m, _)| *m).collect::<Vec<_>>(), t.metrics());
            }
        }
    }
}
