//! PNG plots of the virtual lab with `plotters`, one module per figure, each depending on the data it
//! draws (never the other way round):
//! - [`trial`]: a trial (paths with time markers, opinion and attention over time, as the paper's
//!   Fig. 2 bottom row), [`trial_plot`];
//! - [`grid`]: the deadlock grid (Fig. 7) with its path-length and min-distance summaries (Figs. 8,
//!   9), [`grid_plot`], [`path_length_plot`], [`min_distance_plot`];
//! - [`bifurcation`]: the pitchfork (Fig. 4a/4b), [`pitchfork_plot`];
//! - [`sweep`]: the heat map of where the robot adapts to the human, [`sweep_plot`].
//!
//! This module holds what they share: the error, the font, the colours, the axis helpers. The font
//! (DejaVu Sans) is compiled in and registered with plotters' `ab_glyph` backend, so no fontconfig
//! and no system font is needed.

use plotters::prelude::*;
use plotters::style::full_palette::{DEEPORANGE, PURPLE};
use std::sync::Once;

pub mod bifurcation;
pub mod grid;
pub mod sweep;
pub mod trial;

pub use bifurcation::pitchfork_plot;
pub use grid::{grid_plot, min_distance_plot, path_length_plot};
pub use sweep::sweep_plot;
pub use trial::trial_plot;

/// A plot that could not be drawn or written.
#[derive(Debug, thiserror::Error)]
#[error("plot: {0}")]
pub struct PlotError(String);

trait OrPlotError<T> {
    fn pe(self) -> Result<T, PlotError>;
}

impl<T, E: std::fmt::Display> OrPlotError<T> for Result<T, E> {
    fn pe(self) -> Result<T, PlotError> {
        self.map_err(|e| PlotError(e.to_string()))
    }
}

const FONT: &str = "sans-serif";
static REGISTER: Once = Once::new();

fn register_font() {
    REGISTER.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../../../assets/fonts/DejaVuSans.ttf");
        for style in [FontStyle::Normal, FontStyle::Bold] {
            // A bad font would only leave labels out; the plots themselves still draw.
            let _ = plotters::style::register_font(FONT, style, bytes);
        }
    });
}

const ROBOT: RGBColor = RGBColor(200, 30, 30);
const HUMAN: RGBColor = RGBColor(30, 80, 200);
/// beta = pi/4 (the paper's orange).
const BETA45: RGBColor = DEEPORANGE;
/// beta = pi/6 (the paper's purple).
const BETA30: RGBColor = PURPLE;

fn human_colour(k: usize, n: usize) -> RGBColor {
    if n <= 1 {
        HUMAN
    } else {
        let p = Palette99::pick(k + 4).to_rgba();
        RGBColor(p.0, p.1, p.2)
    }
}

/// Splits a time series where it jumps by more than `max_jump` (a reset or a focal switch), so thick lines
/// draw no spikes across the jump.
fn runs(points: impl Iterator<Item = (f64, f64)>, max_jump: f64) -> Vec<Vec<(f64, f64)>> {
    let mut out: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
    for p in points {
        let last = out.last_mut().and_then(|r| r.last().copied());
        if last.is_some_and(|l: (f64, f64)| (p.1 - l.1).abs() > max_jump) {
            out.push(Vec::new());
        }
        if let Some(r) = out.last_mut() {
            r.push(p);
        }
    }
    out.retain(|r| !r.is_empty());
    out
}

/// A five-pointed star of outer radius `r` (data units) at `c`: the paper's goal marker.
fn star(c: (f64, f64), r: f64) -> Vec<(f64, f64)> {
    (0..10)
        .map(|k| {
            let a = core::f64::consts::FRAC_PI_2 + k as f64 * core::f64::consts::PI / 5.0;
            let rr = if k % 2 == 0 { r } else { 0.4 * r };
            (c.0 + rr * a.cos(), c.1 + rr * a.sin())
        })
        .collect()
}

/// An arrowhead of length `len` (data units) at `tip`, pointing along `dir` (equal-aspect axes).
fn arrowhead(tip: (f64, f64), dir: (f64, f64), len: f64) -> Option<Vec<(f64, f64)>> {
    let n = (dir.0 * dir.0 + dir.1 * dir.1).sqrt();
    if n < 1e-9 {
        return None;
    }
    let (ux, uy) = (dir.0 / n, dir.1 / n);
    let back = (tip.0 - ux * len, tip.1 - uy * len);
    let w = 0.45 * len;
    Some(vec![
        tip,
        (back.0 - uy * w, back.1 + ux * w),
        (back.0 + uy * w, back.1 - ux * w),
    ])
}

/// Arrowheads along a path every `every` points, pointing the way it goes.
fn arrows_along(points: &[(f64, f64)], every: usize, len: f64) -> Vec<Vec<(f64, f64)>> {
    let mut out = Vec::new();
    let mut i = every / 2;
    while i + 1 < points.len() && i >= 1 {
        let (a, b) = (points[i - 1], points[i + 1]);
        if let Some(head) = arrowhead(points[i], (b.0 - a.0, b.1 - a.1), len) {
            out.push(head);
        }
        i += every.max(1);
    }
    out
}

/// The symlog transform of a non-negative quantity, log10(1 + v): linear near 0, logarithmic
/// from about 1, so zero, the critical u* and the thousands all show.
fn symlog(v: f64) -> f64 {
    (1.0 + v.max(0.0)).log10()
}

/// Equal-aspect bounds around a set of points, fitted to a `w` x `h` pixel area.
fn square_bounds(
    points: impl Iterator<Item = (f64, f64)>,
    pad: f64,
    w: f64,
    h: f64,
) -> ((f64, f64), (f64, f64)) {
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for (x, y) in points {
        if x.is_finite() && y.is_finite() {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    if !x0.is_finite() {
        (x0, x1, y0, y1) = (-1.0, 1.0, -1.0, 1.0);
    }
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let mut sx = 0.5 * (x1 - x0) + pad;
    let mut sy = 0.5 * (y1 - y0) + pad;
    // Equal metres per pixel on both axes.
    if sx / w > sy / h {
        sy = sx * h / w;
    } else {
        sx = sy * w / h;
    }
    ((cx - sx, cx + sx), (cy - sy, cy + sy))
}
