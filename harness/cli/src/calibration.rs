//! The report's risk-calibration section: for every CIMRL row, the
//! calibration its trainer measured on held-out rollouts and wrote beside
//! each checkpoint (`cimrl-<key>.calib.json`, see
//! `harness_learn::rl::cimrl::calibration`): per run the ECE, AUROC, mean
//! Q_risk against the mean realised risk and how often the eps_risk filter
//! removed a candidate or left none, then the 10-bin reliability table
//! pooled over the row's runs. Rows whose runs left no calibration file (a
//! `checkpoint:` of older code, `calib_scenes: 0`) are left out; a file
//! that does not parse is said so.

use crate::suite::{Suite, SuiteAgent};
use harness_learn::rl::cimrl::calibration::{BINS, Calibration};

/// A row's runs' calibrations, in replicate order (`None` for a run
/// without a readable file).
fn row_calibrations(runs: &[&SuiteAgent]) -> Vec<Option<Result<Calibration, String>>> {
    runs.iter()
        .map(|a| {
            let path = harness_learn::registry::calibration_path(a.checkpoint.as_ref()?);
            let text =
                harness_core::fsio::read_to_string_bounded(&path, harness_core::fsio::MAX_TEXT_FILE_BYTES).ok()?;
            Some(serde_json::from_str::<Calibration>(&text).map_err(|e| format!("{}: {e}", path.display())))
        })
        .collect()
}

fn pct(v: f64) -> String {
    format!("{:.1}%", 100.0 * v)
}

/// The mean over a row's readable calibrations of (filter removed share,
/// recovery share); `None` when none is readable.
pub fn row_shares(suite: &Suite, row_name: &str) -> Option<(f64, f64)> {
    let runs: Vec<&SuiteAgent> = suite.agents.iter().filter(|a| a.name == row_name).collect();
    let found: Vec<Calibration> = row_calibrations(&runs).into_iter().flatten().flatten().collect();
    if found.is_empty() {
        return None;
    }
    let n = found.len() as f64;
    Some((
        found.iter().map(|c| c.filter_removed_share).sum::<f64>() / n,
        found.iter().map(|c| c.recovery_share).sum::<f64>() / n,
    ))
}

/// The Markdown section (empty when no row has a calibration).
pub fn calibration_markdown(suite: &Suite) -> String {
    let mut md = String::new();
    for row in suite.agents.iter().filter(|a| a.replicate == 0 && a.kind == "cimrl") {
        let runs: Vec<&SuiteAgent> = suite.agents.iter().filter(|a| a.row == row.row).collect();
        let found = row_calibrations(&runs);
        if found.iter().all(Option::is_none) {
            continue;
        }
        md.push_str(&format!("\n### {}\n\n", row.name));
        md.push_str(
            "| run | eps_risk | decisions | ECE | AUROC | mean Q_risk | mean realised | filter removed | recovery acted |\n\
             |---|---|---|---|---|---|---|---|---|\n",
        );
        let mut pooled: Vec<Calibration> = Vec::new();
        for (a, c) in runs.iter().zip(found) {
            match c {
                None => md.push_str(&format!("| {} | no calibration file | | | | | | | |\n", a.replicate)),
                Some(Err(e)) => md.push_str(&format!("| {} | unreadable: {e} | | | | | | | |\n", a.replicate)),
                Some(Ok(c)) => {
                    md.push_str(&format!(
                        "| {} | {} | {} | {:.3} | {} | {:.3} | {:.3} | {} | {} |\n",
                        a.replicate,
                        c.eps_risk,
                        c.decisions,
                        c.ece,
                        c.auroc.map_or("n/a".into(), |v| format!("{v:.3}")),
                        c.mean_predicted,
                        c.mean_realised,
                        pct(c.filter_removed_share),
                        pct(c.recovery_share),
                    ));
                    pooled.push(c);
                }
            }
        }
        if pooled.is_empty() {
            continue;
        }
        md.push_str(&format!(
            "\nReliability over {} run(s) (Q_risk of the chosen candidate against the realised discounted violation):\n\n\
             | Q_risk bin | decisions | mean predicted | mean realised |\n|---|---|---|---|\n",
            pooled.len()
        ));
        for b in 0..BINS {
            let n: usize = pooled.iter().map(|c| c.bins[b].decisions).sum();
            let weighted = |f: &dyn Fn(&Calibration) -> f64| {
                if n == 0 {
                    f64::NAN
                } else {
                    pooled.iter().map(|c| c.bins[b].decisions as f64 * f(c)).sum::<f64>() / n as f64
                }
            };
            let mp = weighted(&|c| c.bins[b].mean_predicted.unwrap_or(0.0));
            let mr = weighted(&|c| c.bins[b].mean_realised.unwrap_or(0.0));
            let (lo, hi) = (pooled[0].bins[b].lo, pooled[0].bins[b].hi);
            let cell = |v: f64| if v.is_finite() { format!("{v:.3}") } else { "-".into() };
            md.push_str(&format!("| [{lo:.1}, {hi:.1}) | {n} | {} | {} |\n", cell(mp), cell(mr)));
        }
    }
    if md.is_empty() {
        return md;
    }
    format!(
        "\n## Risk calibration of the CIMRL rows\n\nMeasured by each trainer on held-out scenes of its own \
         training distribution (the suite's scenes are not used), rolling the policy out as the suite does; \
         ECE over 10 equal bins, AUROC of Q_risk for \"a violation follows in this episode\".\n{md}"
    )
}
