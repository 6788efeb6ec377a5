//! Line charts as PNG for the harness: named series of (x, y) points, each
//! optionally with a shaded band (a 95% interval), a title, axis labels and
//! a legend. It exists as its own tiny crate (only plotters and png below
//! it) so that `learn` (BC and RL learning curves), `reports` and the CLI
//! (sweep plots) can all draw without `learn` depending on polars or
//! `reports` on burn.
//!
//! # Text
//! plotters' default `ttf` feature needs the system's fontconfig and
//! freetype, and whichever font a machine has would change the pixels. We
//! use plotters' `ab_glyph` feature instead, with DejaVu Sans **vendored**
//! in `plots/fonts/` (Bitstream Vera licence, `fonts/LICENSE-DejaVu.txt`)
//! and compiled in with `include_bytes!`, registered once as `sans-serif`.
//! So charts render the same on every machine, with no system package.
//!
//! # Determinism
//! The chart is rasterised into an in-memory RGB buffer and encoded here
//! with the `png` crate (fixed compression and filter, no timestamps or
//! text chunks), so the same chart gives the same bytes; files are written
//! atomically (temporary file + rename). Non-finite points are skipped
//! rather than drawn (a diverged loss must not break a report).

use plotters::backend::RGBPixel;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The vendored font (DejaVu Sans, Bitstream Vera licence).
static FONT: &[u8] = include_bytes!("../fonts/DejaVuSans.ttf");

/// Why a chart could not be drawn or written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("chart size {width}x{height} must be within 64..=4096 pixels")]
    Size { width: u32, height: u32 },
    #[error("cannot load the vendored font")]
    Font,
    #[error("drawing the chart: {0}")]
    Draw(String),
    #[error("encoding the PNG: {0}")]
    Encode(String),
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
}

/// One line of a chart.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Series {
    /// Legend entry.
    pub name: String,
    /// (x, y) points, drawn in the given order.
    pub points: Vec<(f64, f64)>,
    /// Optional shaded band as (x, low, high), e.g. a 95% interval.
    pub band: Option<Vec<(f64, f64, f64)>>,
}

impl Series {
    pub fn new(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            name: name.into(),
            points,
            band: None,
        }
    }

    /// With a shaded band (x, low, high).
    pub fn with_band(mut self, band: Vec<(f64, f64, f64)>) -> Self {
        self.band = Some(band);
        self
    }
}

/// A whole chart.
#[derive(Clone, Debug, PartialEq)]
pub struct Chart {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    /// Pixels.
    pub width: u32,
    pub height: u32,
    /// Fixed y range (e.g. 0..1 for rates); from the data when `None`.
    pub y_range: Option<(f64, f64)>,
}

impl Chart {
    pub fn new(title: impl Into<String>, x_label: impl Into<String>, y_label: impl Into<String>) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            series: Vec::new(),
            width: 900,
            height: 540,
            y_range: None,
        }
    }

    pub fn series(mut self, s: Series) -> Self {
        self.series.push(s);
        self
    }
}

/// Colours of the series, in order (cycled): the Tableau 10 palette, which
/// stays distinguishable in print and for common colour blindness.
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

fn register_font() -> Result<(), PlotError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_ok());
    if ok { Ok(()) } else { Err(PlotError::Font) }
}

/// (min, max) of finite values, padded so a flat series still has a range.
fn span(values: impl Iterator<Item = f64>, pad: f64) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 {
        let d = if lo.abs() > 1e-12 { lo.abs() * 0.1 } else { 0.5 };
        return (lo - d, hi + d);
    }
    let d = (hi - lo) * pad;
    (lo - d, hi + d)
}

/// Tick labels: integers without a fraction, others with up to 4
/// significant digits (no float noise such as 0.30000000000000004).
pub fn tick_label(v: f64) -> String {
    if v == v.round() && v.abs() < 1e9 {
        return format!("{}", v as i64);
    }
    let digits = (4 - v.abs().log10().ceil() as i32).clamp(0, 8) as usize;
    let s = format!("{v:.digits$}");
    let s = if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    };
    if s == "-0" { "0".into() } else { s }
}

fn draw_err<E: std::fmt::Debug>(e: E) -> PlotError {
    PlotError::Draw(format!("{e:?}"))
}

/// The chart as PNG bytes (8-bit RGB).
pub fn render_png(chart: &Chart) -> Result<Vec<u8>, PlotError> {
    let (w, h) = (chart.width, chart.height);
    if !(64..=4096).contains(&w) || !(64..=4096).contains(&h) {
        return Err(PlotError::Size { width: w, height: h });
    }
    register_font()?;
    let mut buf = vec![0u8; w as usize * h as usize * 3];
    draw(chart, &mut buf)?;
    encode_png(&buf, w, h)
}

fn draw(chart: &Chart, buf: &mut [u8]) -> Result<(), PlotError> {
    let (w, h) = (chart.width, chart.height);
    let backend = BitMapBackend::<RGBPixel>::with_buffer_and_format(buf, (w, h)).map_err(draw_err)?;
    let root = backend.into_drawing_area();
    root.fill(&WHITE).map_err(draw_err)?;
    let finite = |p: &(f64, f64)| p.0.is_finite() && p.1.is_finite();
    let xs = chart
        .series
        .iter()
        .flat_map(|s| s.points.iter().filter(|p| finite(p)).map(|p| p.0));
    let (x0, x1) = span(xs, 0.02);
    let (y0, y1) = match chart.y_range {
        Some((a, b)) if a.is_finite() && b.is_finite() && b > a => (a, b),
        _ => {
            let ys = chart.series.iter().flat_map(|s| {
                let pts = s.points.iter().filter(|p| finite(p)).map(|p| p.1);
                let band = s.band.iter().flatten().flat_map(|b| [b.1, b.2]);
                pts.chain(band)
            });
            let (lo, hi) = span(ys, 0.05);
            // Headroom for the legend (upper right), so it does not sit on
            // the lines: one legend row is about 8% of the plot height.
            let rows = chart.series.iter().filter(|s| !s.points.is_empty()).count() as f64;
            (lo, hi + (hi - lo) * 0.08 * rows)
        }
    };
    let mut ctx = ChartBuilder::on(&root)
        .caption(&chart.title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(draw_err)?;
    let fmt = |v: &f64| tick_label(*v);
    ctx.configure_mesh()
        .x_desc(chart.x_label.as_str())
        .y_desc(chart.y_label.as_str())
        .x_label_formatter(&fmt)
        .y_label_formatter(&fmt)
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 16))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(draw_err)?;
    // Bands first, so every line is drawn over every band.
    for (k, s) in chart.series.iter().enumerate() {
        let color = PALETTE[k % PALETTE.len()];
        if let Some(band) = &s.band {
            let band: Vec<&(f64, f64, f64)> = band
                .iter()
                .filter(|b| b.0.is_finite() && b.1.is_finite() && b.2.is_finite())
                .collect();
            if band.len() >= 2 {
                let mut poly: Vec<(f64, f64)> = band.iter().map(|b| (b.0, b.2)).collect();
                poly.extend(band.iter().rev().map(|b| (b.0, b.1)));
                ctx.draw_series(std::iter::once(Polygon::new(poly, color.mix(0.18).filled())))
                    .map_err(draw_err)?;
            }
        }
    }
    let mut labelled = false;
    for (k, s) in chart.series.iter().enumerate() {
        let color = PALETTE[k % PALETTE.len()];
        let pts: Vec<(f64, f64)> = s.points.iter().copied().filter(finite).collect();
        if pts.is_empty() {
            continue;
        }
        let style = color.stroke_width(2);
        ctx.draw_series(LineSeries::new(pts.clone(), style))
            .map_err(draw_err)?
            .label(s.name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
        // Markers, so single points and sparse curves (a validation metric
        // every few hundred steps) are visible.
        ctx.draw_series(pts.iter().map(|&p| Circle::new(p, 3, color.filled())))
            .map_err(draw_err)?;
        labelled = true;
    }
    if labelled {
        ctx.configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font(("sans-serif", 14))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .draw()
            .map_err(draw_err)?;
    }
    root.present().map_err(draw_err)?;
    Ok(())
}

fn encode_png(rgb: &[u8], w: u32, h: u32) -> Result<Vec<u8>, PlotError> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, w, h);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        // Fixed settings: the bytes must not depend on any default that an
        // encoder version might tune adaptively.
        enc.set_compression(png::Compression::Balanced);
        enc.set_filter(png::Filter::Sub);
        let mut writer = enc.write_header().map_err(|e| PlotError::Encode(e.to_string()))?;
        writer
            .write_image_data(rgb)
            .map_err(|e| PlotError::Encode(e.to_string()))?;
        writer.finish().map_err(|e| PlotError::Encode(e.to_string()))?;
    }
    Ok(out)
}

/// Writes `bytes` to `path` atomically (harness-core's one helper:
/// temporary file in the same folder, then rename), creating the folder.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), PlotError> {
    harness_core::fsio::write_atomic(path, bytes).map_err(|source| PlotError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Renders `chart` and writes it to `path` (atomically).
pub fn write_png(path: &Path, chart: &Chart) -> Result<(), PlotError> {
    write_atomic(path, &render_png(chart)?)
}

/// A learning curve: `series` against the training step, one line each
/// (training loss, validation metrics, episode returns, ...). Used by BC
/// training (`harness-learn`) and meant for the RL trainers too.
pub fn learning_curve_png(path: &Path, title: &str, series: &[Series]) -> Result<(), PlotError> {
    let mut chart = Chart::new(title, "step", "value");
    chart.series = series.to_vec();
    write_png(path, &chart)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Chart {
        Chart::new("Collision vs gap", "initial_gap (m)", "collision rate")
            .series(
                Series::new("idm", vec![(3.0, 0.4), (8.0, 0.2), (15.0, 0.05)]).with_band(vec![
                    (3.0, 0.3, 0.5),
                    (8.0, 0.12, 0.3),
                    (15.0, 0.01, 0.12),
                ]),
            )
            .series(Series::new(
                "constant_velocity",
                vec![(3.0, 0.7), (8.0, 0.5), (15.0, 0.3)],
            ))
    }

    #[test]
    fn same_chart_same_bytes_and_data_changes_them() {
        let a = render_png(&sample()).unwrap();
        let b = render_png(&sample()).unwrap();
        assert_eq!(a, b, "rendering is not deterministic");
        assert_eq!(&a[..8], b"\x89PNG\r\n\x1a\n");
        let mut other = sample();
        other.series[0].points[1].1 = 0.25;
        assert_ne!(a, render_png(&other).unwrap());
    }

    #[test]
    fn text_is_drawn() {
        // The same chart without a title must differ: the font renders.
        let a = render_png(&sample()).unwrap();
        let mut untitled = sample();
        untitled.title.clear();
        assert_ne!(a, render_png(&untitled).unwrap());
    }

    #[test]
    fn bad_input_is_not_a_panic() {
        let mut c = Chart::new("empty", "x", "y");
        assert!(render_png(&c).is_ok(), "no series");
        c.series
            .push(Series::new("nan", vec![(f64::NAN, 1.0), (1.0, f64::INFINITY)]));
        c.series.push(Series::new("flat", vec![(2.0, 3.0)]));
        assert!(render_png(&c).is_ok(), "non-finite and single points");
        c.width = 10;
        assert!(matches!(render_png(&c), Err(PlotError::Size { .. })));
    }

    #[test]
    fn learning_curve_writes_a_file() {
        let dir = std::env::temp_dir().join(format!("harness-plots-{}", std::process::id()));
        let path = dir.join("curve.png");
        let s = [
            Series::new("train loss", vec![(10.0, 3.0), (20.0, 2.0), (30.0, 1.5)]),
            Series::new("val minADE (m)", vec![(10.0, 2.5), (30.0, 1.2)]),
        ];
        learning_curve_png(&path, "BC", &s).unwrap();
        let first = std::fs::read(&path).unwrap();
        learning_curve_png(&path, "BC", &s).unwrap();
        assert_eq!(first, std::fs::read(&path).unwrap());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn tick_labels_are_short() {
        assert_eq!(tick_label(250.0), "250");
        assert_eq!(tick_label(0.30000000000000004), "0.3");
        assert_eq!(tick_label(-0.0), "0");
        assert_eq!(tick_label(0.125), "0.125");
    }
}
