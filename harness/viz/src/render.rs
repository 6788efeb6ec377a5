//! PNG bird's-eye views of a scene or an episode, drawn with plotters'
//! bitmap backend in pixel coordinates (no chart, no text: the default
//! `ttf` feature would need system fonts). What is drawn: lanes, road
//! lines, road edges, crosswalks; the log ghost trail of the ego; the
//! ego's simulated trail; every box at the chosen step (red while in
//! contact with the ego); the log ghost box; collision markers (red rings
//! where a contact begins) and offroad markers (orange dots). The view is a
//! square around the ego's trail and its log, so every picture is framed
//! the same way for the same episode; the PNG encoder is deterministic.

use crate::VizError;
use crate::record::contacts_at;
use crate::trace::EpisodeTrace;
use harness_core::{MapFeatureKind, ObjectType, Scene, StepRecord, Trajectories};
use plotters::prelude::*;
use std::path::Path;

/// Picture size and the step whose boxes are drawn.
#[derive(Clone, Copy, Debug)]
pub struct RenderOptions {
    pub width: u32,
    pub height: u32,
    /// Scene step of the boxes (default: the last step of the episode, or
    /// the current index for a scene alone).
    pub step: Option<usize>,
    /// Half the side of the view in metres, centred on the ego at `step`
    /// (default: the whole ego trail and its log, framed as a square).
    pub focus: Option<f64>,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            width: 800,
            height: 800,
            step: None,
            focus: None,
        }
    }
}

/// World -> pixel mapping of a square view.
struct View {
    cx: f64,
    cy: f64,
    scale: f64,
    w: f64,
    h: f64,
}

impl View {
    fn px(&self, p: [f64; 2]) -> (i32, i32) {
        // Clamp so far-away map points do not overflow i32 or cost long rasterising.
        let x = (0.5 * self.w + (p[0] - self.cx) * self.scale).clamp(-4000.0, 4000.0);
        let y = (0.5 * self.h - (p[1] - self.cy) * self.scale).clamp(-4000.0, 4000.0);
        (x.round() as i32, y.round() as i32)
    }
}

fn valid_xy(traj: &Trajectories, i: usize, from: usize, to: usize) -> Vec<[f64; 2]> {
    (from..to.min(traj.num_steps))
        .filter(|&t| traj.is_valid(i, t))
        .map(|t| [traj.x[traj.idx(i, t)], traj.y[traj.idx(i, t)]])
        .collect()
}

fn rgb(c: (f64, f64, f64)) -> RGBColor {
    RGBColor((c.0 * 255.0) as u8, (c.1 * 255.0) as u8, (c.2 * 255.0) as u8)
}

fn role_color(kind: ObjectType, ego: bool) -> RGBColor {
    if ego {
        return RGBColor(25, 110, 240);
    }
    match kind {
        ObjectType::Vehicle => RGBColor(120, 120, 130),
        ObjectType::Pedestrian => RGBColor(250, 150, 25),
        ObjectType::Cyclist => RGBColor(210, 90, 210),
        ObjectType::Other => RGBColor(90, 90, 90),
    }
}

/// Draws `scene` (and, when given, the episode `trace` on it) into a PNG at
/// `path`.
pub fn render_png(
    scene: &Scene,
    trace: Option<&EpisodeTrace>,
    opts: &RenderOptions,
    path: &Path,
) -> Result<(), VizError> {
    let p = path.display().to_string();
    if let Some(dir) = path.parent()
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir).map_err(|e| VizError::Io {
            path: p.clone(),
            message: format!("cannot create folder: {e}"),
        })?;
    }
    let buf = draw(scene, trace.map(|t| (&t.states, t.steps.as_slice())), opts, &p)?;
    write_png(&buf, opts.width, opts.height, path)
}

/// Draws `scene` with the simulated `states` of an episode in progress (or
/// finished) and its step records (may be empty) into a row-major RGB
/// buffer of `opts.height x opts.width x 3` bytes: the frames of
/// `harness.VecEnv.render()`, drawn exactly as `render_png` draws.
pub fn render_rgb(
    scene: &Scene,
    states: &Trajectories,
    steps: &[StepRecord],
    opts: &RenderOptions,
) -> Result<Vec<u8>, VizError> {
    draw(scene, Some((states, steps)), opts, "frame")
}

fn draw(
    scene: &Scene,
    trace: Option<(&Trajectories, &[StepRecord])>,
    opts: &RenderOptions,
    p: &str,
) -> Result<Vec<u8>, VizError> {
    let draw_err = |e: String| VizError::Draw {
        path: p.to_string(),
        message: e,
    };
    if opts.width < 16 || opts.height < 16 || opts.width > 8192 || opts.height > 8192 {
        return Err(draw_err(format!(
            "size {}x{} out of 16..=8192",
            opts.width, opts.height
        )));
    }
    let ego = scene.sdc;
    let t0 = scene.current_index;
    let last = scene.num_steps().saturating_sub(1);
    let states = trace.map_or(&scene.log, |t| t.0);
    let step = opts.step.unwrap_or(if trace.is_some() { last } else { t0 }).min(last);

    // Frame: the ego's trail and its log, plus a margin, as a square.
    let ego_trail = valid_xy(states, ego, t0, step + 1);
    let log_trail = valid_xy(&scene.log, ego, 0, scene.num_steps());
    let sim_full = valid_xy(states, ego, t0, scene.num_steps());
    let mut pts: Vec<[f64; 2]> = log_trail.iter().chain(&sim_full).copied().collect();
    if pts.is_empty() {
        pts.push([0.0, 0.0]);
    }
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for q in &pts {
        x0 = x0.min(q[0]);
        x1 = x1.max(q[0]);
        y0 = y0.min(q[1]);
        y1 = y1.max(q[1]);
    }
    let mut half = (0.5 * (x1 - x0).max(y1 - y0) + 20.0).max(30.0);
    let (mut cx, mut cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    if let Some(f) = opts.focus.filter(|f| f.is_finite() && *f > 1.0)
        && states.is_valid(ego, step)
    {
        let s = states.state(ego, step);
        (cx, cy, half) = (s.x, s.y, f);
    }
    let (w, h) = (opts.width as f64, opts.height as f64);
    let view = View {
        cx,
        cy,
        scale: w.min(h) / (2.0 * half),
        w,
        h,
    };
    let lw = |m: f64| ((m * view.scale).round() as u32).max(1);

    // Draw into memory, then encode with the png crate (plotters' own file
    // encoder would pull the image crate).
    let mut buf = vec![0u8; 3 * (opts.width * opts.height) as usize];
    let root = BitMapBackend::with_buffer(&mut buf, (opts.width, opts.height)).into_drawing_area();
    let e = |x: DrawingAreaErrorKind<_>| draw_err(format!("{x:?}"));
    root.fill(&RGBColor(236, 236, 232)).map_err(e)?;
    let path_of = |line: &[[f64; 2]]| line.iter().map(|q| view.px(*q)).collect::<Vec<_>>();

    // Map: crosswalks below, then lanes, lines, edges.
    for m in scene.map.iter().filter(|m| m.kind == MapFeatureKind::Crosswalk) {
        if m.points.len() >= 3 {
            root.draw(&Polygon::new(path_of(&m.points), RGBColor(250, 250, 245).filled()))
                .map_err(e)?;
        }
    }
    for m in &scene.map {
        if m.points.len() < 2 {
            continue;
        }
        use MapFeatureKind::*;
        let style = match m.kind {
            k if k.is_lane() => RGBColor(170, 185, 210).stroke_width(1),
            k if k.is_road_edge() => BLACK.stroke_width(lw(0.3).max(2)),
            RoadLineBrokenSingleYellow
            | RoadLineBrokenDoubleYellow
            | RoadLineSolidSingleYellow
            | RoadLineSolidDoubleYellow
            | RoadLinePassingDoubleYellow => RGBColor(220, 170, 20).stroke_width(1),
            Crosswalk => RGBColor(150, 150, 150).stroke_width(1),
            SpeedBump | Driveway | StopSign => continue,
            _ => RGBColor(130, 130, 130).stroke_width(1),
        };
        let mut pts = path_of(&m.points);
        if m.kind == Crosswalk {
            pts.push(pts[0]);
        }
        root.draw(&PathElement::new(pts, style)).map_err(e)?;
    }

    // Trails: the log ghost (green) under the simulated ego (blue).
    if log_trail.len() >= 2 {
        root.draw(&PathElement::new(
            path_of(&log_trail),
            RGBColor(40, 170, 70).stroke_width(lw(0.4).max(2)),
        ))
        .map_err(e)?;
    }
    if trace.is_some() && ego_trail.len() >= 2 {
        root.draw(&PathElement::new(
            path_of(&ego_trail),
            RGBColor(25, 110, 240).stroke_width(lw(0.4).max(2)),
        ))
        .map_err(e)?;
    }

    // Boxes at the chosen step.
    let hit = contacts_at(scene, states, step);
    for (i, o) in scene.objects.iter().enumerate() {
        if !states.is_valid(i, step) {
            continue;
        }
        let s = states.state(i, step);
        // Zero-size objects (logged so, never colliding) drawn at a typical size.
        let (length, width) = o.display_size();
        let b = harness_core::geometry::OrientedBox::new(s.x, s.y, length, width, s.yaw);
        let mut poly = path_of(&b.corners());
        let fill = if hit[i] {
            RGBColor(240, 30, 25)
        } else {
            role_color(o.kind, i == ego)
        };
        root.draw(&Polygon::new(poly.clone(), fill.filled())).map_err(e)?;
        poly.push(poly[0]);
        root.draw(&PathElement::new(poly, BLACK.stroke_width(1))).map_err(e)?;
    }
    if trace.is_some() && scene.log.is_valid(ego, step) {
        let b = scene.log_box(ego, step);
        let mut poly = path_of(&b.corners());
        poly.push(poly[0]);
        root.draw(&PathElement::new(poly, RGBColor(40, 170, 70).stroke_width(2)))
            .map_err(e)?;
    }

    // Markers from the step records: where a contact begins, where offroad.
    if let Some((_, steps)) = trace {
        let r = (lw(1.2) as i32).clamp(3, 12);
        let mut was_overlap = false;
        for s in steps {
            let at = view.px([s.x, s.y]);
            if s.offroad {
                root.draw(&Circle::new(at, (r / 2).max(2), rgb((1.0, 0.55, 0.0)).filled()))
                    .map_err(e)?;
            }
            if s.overlap && !was_overlap {
                root.draw(&Circle::new(at, r, RGBColor(240, 30, 25).stroke_width(2)))
                    .map_err(e)?;
            }
            was_overlap = s.overlap;
        }
    }
    root.present().map_err(e)?;
    drop(root);
    Ok(buf)
}

/// Encodes an RGB buffer as PNG at `path` (fixed settings: deterministic
/// in any build).
fn write_png(rgb: &[u8], width: u32, height: u32, path: &Path) -> Result<(), VizError> {
    let p = path.display().to_string();
    let err = |m: String| VizError::Io {
        path: p.clone(),
        message: m,
    };
    // Encoded in memory, then written atomically (temporary name + rename).
    let mut bytes = Vec::new();
    let mut enc = png::Encoder::new(&mut bytes, width, height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    // fdeflate, not flate2: flate2's backend (miniz_oxide or zlib-rs) is
    // chosen by workspace-wide feature unification, so its bytes could
    // differ between `-p harness-viz` and workspace builds.
    enc.set_compression(png::Compression::Fast);
    let mut w = enc.write_header().map_err(|e| err(e.to_string()))?;
    w.write_image_data(rgb).map_err(|e| err(e.to_string()))?;
    w.finish().map_err(|e| err(e.to_string()))?;
    harness_core::fsio::write_atomic(path, &bytes).map_err(|e| err(format!("cannot write: {e}")))
}
