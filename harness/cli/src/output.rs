//! What a run leaves behind in its output folder, and what it prints:
//! episodes.parquet/.csv (one row per episode), steps.parquet (per-step ego
//! states, when asked), summary.json, report.md with every table of the
//! suite (the paper's values beside ours where the table names a paper),
//! gates.xml (JUnit) when the suite has gates, for sweeps
//! sweep-<param>.png (`crate::sweep`), on request recordings and
//! thumbnails with report.html (`crate::trace`), and last `run.json`, the
//! manifest with every file's SHA-256. The folder is written as a unit
//! (`crate::outdir`): staged, then (clearing what an earlier run left)
//! renamed into place, manifest last. Everything written is a pure
//! function of the sorted records, so it is byte-identical across thread
//! counts and runs.

use crate::outdir::{OutputDir, RUN_MANIFEST, run_manifest_json};
use crate::suite::Suite;
use crate::trace::{RecordMode, RecordSummary};
use anyhow::Result;
use harness_core::EpisodeRecord;
use harness_reports::render::{Format, render_tables};
use harness_reports::{GateResult, SummaryJson, SummaryTable, TableSpec, evaluate_gates, junit_xml, load_summary_json};
use std::path::Path;

/// Every file an unsharded run (or a merge) can write at the top of its
/// folder, in a fixed order; `run.json` (the manifest) is written last.
pub const OUTPUT_FILES: &[&str] = &[
    "episodes.parquet",
    "episodes.csv",
    "steps.parquet",
    "summary.json",
    "report.md",
    "gates.xml",
    RUN_MANIFEST,
];

/// The opt-in visual outputs of a run.
#[derive(Clone, Copy, Debug, Default)]
pub struct Visuals {
    /// MCAP recordings of every episode or of the failed ones.
    pub record: Option<RecordMode>,
    /// Worst-episode thumbnails, their report.md section and report.html.
    pub thumbnails: bool,
}

/// What a run produced, for the CLI to print and to decide its exit code.
pub struct RunOutputs {
    pub summary: SummaryTable,
    /// The tables rendered for a terminal.
    pub terminal: String,
    pub gates: Vec<GateResult>,
    /// What `Visuals::record` wrote.
    pub recordings: Option<RecordSummary>,
}

/// The tables a suite reports (a full summary when it names none).
pub fn suite_tables(suite: &Suite) -> Vec<TableSpec> {
    if suite.tables.is_empty() {
        vec![TableSpec::summary("summary")]
    } else {
        suite.tables.clone()
    }
}

/// Rates per (source, agent) when a suite has several sources (sweeps,
/// mined versus random sets), over the metrics of its first table.
fn source_breakdown(suite: &Suite, records: &[EpisodeRecord], format: Format) -> Result<Option<String>> {
    if suite.sources.len() < 2 {
        return Ok(None);
    }
    let metrics = suite_tables(suite)[0].effective_metrics();
    let table = harness_reports::breakdown_by_source(records)?;
    Ok(Some(table.render_grouped("By source", "Source", &metrics, format)))
}

/// The Markdown report of a run.
pub fn markdown_report(
    suite: &Suite,
    records: &[EpisodeRecord],
    summary: &SummaryTable,
    gates: &[GateResult],
) -> Result<String> {
    let mut md = format!("# {}\n\n", suite.name);
    if let Some(d) = &suite.description {
        md.push_str(d.trim());
        md.push_str("\n\n");
    }
    let runs = suite.agents.len();
    let rows = suite.agent_names().len();
    let agents = if runs == rows {
        format!("{rows} agents")
    } else {
        format!("{rows} agents ({runs} runs: a learned row with replicates runs once per training run)")
    };
    md.push_str(&format!(
        "{} scenes x {agents} x {} episode(s), seed {}, action repeat {}.\n\n",
        suite.num_scenes(),
        suite.episodes,
        suite.seed,
        suite.sim.action_repeat
    ));
    md.push_str(&render_tables(summary, &suite_tables(suite), Format::Markdown)?);
    if let Some(by_source) = source_breakdown(suite, records, Format::Markdown)? {
        md.push('\n');
        md.push_str(&by_source);
    }
    // Sweeps only: the per-parameter tables (nothing for other suites).
    let sweeps = crate::sweep::sweep_tables(suite, records);
    md.push_str(&crate::sweep::sweep_markdown(&sweeps));
    if !gates.is_empty() {
        md.push_str("\n## Gates\n\n");
        for g in gates {
            md.push_str(&format!("- {} {}\n", if g.passed { "PASS" } else { "FAIL" }, g.message));
        }
    }
    Ok(md)
}

/// Writes every output of a run into `out_dir` and evaluates the gates.
pub fn write_outputs(suite: &Suite, records: &[EpisodeRecord], out_dir: &Path) -> Result<RunOutputs> {
    write_run(suite, records, out_dir, Visuals::default())
}

/// [`write_outputs`] with the visual outputs: every file is staged, then
/// moved into place, `run.json` last (`crate::outdir`).
pub fn write_run(suite: &Suite, records: &[EpisodeRecord], out_dir: &Path, visuals: Visuals) -> Result<RunOutputs> {
    let mut out = OutputDir::begin(out_dir)?;
    let episodes = harness_reports::episodes_frame(records)?;
    harness_reports::write_parquet(&episodes, out.add("episodes.parquet")?)?;
    harness_reports::write_csv(&episodes, out.add("episodes.csv")?)?;
    if suite.export_steps {
        let steps = harness_reports::steps_frame(records)?;
        harness_reports::write_parquet(&steps, out.add("steps.parquet")?)?;
    }
    let summary = SummaryTable::from_records(records)?;
    SummaryJson::with_claims(&summary, &suite.tables).write(out.add("summary.json")?)?;
    let suite_dir = suite.path.parent().map(Path::to_path_buf).unwrap_or_default();
    let gates = evaluate_gates(&summary, &suite.gates, |p| load_summary_json(suite_dir.join(p)));
    if !suite.gates.is_empty() {
        out.write("gates.xml", junit_xml(&suite.name, &gates).as_bytes())?;
    }
    // Sweeps only: sweep-<param>.png (the run and the merge both come here).
    for name in crate::sweep::write_sweep_plots(suite, &crate::sweep::sweep_tables(suite, records), out.staging())? {
        out.add(&name)?;
    }
    let mut md = markdown_report(suite, records, &summary, &gates)?;
    // Replicated rows: their learning curves over runs (curve-<row>.png).
    let (curve_files, curve_md) = crate::curves::write_replicate_curves(suite, out.staging())?;
    for name in curve_files {
        out.add(&name)?;
    }
    md.push_str(&curve_md);
    let (tradeoff_files, tradeoff_md) = crate::tradeoff::write_tradeoffs(suite, &summary, out.staging())?;
    for name in tradeoff_files {
        out.add(&name)?;
    }
    md.push_str(&tradeoff_md);
    md.push_str(&crate::calibration::calibration_markdown(suite));
    let recordings = match visuals.record {
        Some(mode) => {
            let r = crate::trace::record_episodes(suite, records, mode, out.staging())?;
            for rel in &r.paths {
                out.add(rel)?;
            }
            Some(r)
        }
        None => None,
    };
    if visuals.thumbnails {
        let worst = crate::trace::write_worst_episodes(suite, records, out.staging(), &md)?;
        for rel in &worst.paths {
            out.add(rel)?;
        }
        md.push_str(&worst.markdown);
        out.write("report.html", worst.html.as_bytes())?;
    }
    out.write("report.md", md.as_bytes())?;
    out.commit(RUN_MANIFEST, |files| {
        run_manifest_json(suite, records.len() as u64, files)
    })?;
    let mut terminal = render_tables(&summary, &suite_tables(suite), Format::Terminal)?;
    if let Some(by_source) = source_breakdown(suite, records, Format::Terminal)? {
        terminal.push('\n');
        terminal.push_str(&by_source);
    }
    Ok(RunOutputs {
        summary,
        terminal,
        gates,
        recordings,
    })
}
