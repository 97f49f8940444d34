//! The benchmark's PNG plots with `plotters`: the percentile distribution of wake-up lateness
//! (HdrHistogram style: log x axis of 1/(1-percentile) labelled in percent, log y in
//! microseconds), loop against the bare-timer baseline and `cyclictest`; lateness over time; and
//! the what-if figure (paths, opinion and attention, logged beside what-if).
//!
//! The font (DejaVu Sans, as the sim's plots) is compiled in and registered with plotters'
//! `ab_glyph` backend, so no fontconfig or system font is needed.

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;

/// A plot that could not be drawn or written.
#[derive(Debug, thiserror::Error)]
#[error("plot {path}: {detail}")]
pub struct PlotError {
    /// The file.
    pub path: String,
    /// What failed.
    pub detail: String,
}

const FONT: &str = "sans-serif";
static REGISTER: Once = Once::new();

fn register_font() {
    REGISTER.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
        for style in [FontStyle::Normal, FontStyle::Bold] {
            // A bad font would only leave labels out; the plot itself still draws.
            let _ = plotters::style::register_font(FONT, style, bytes);
        }
    });
}

/// One named curve of `(x, y)` points.
pub struct Series<'a> {
    /// Legend text.
    pub name: &'a str,
    /// Points.
    pub points: &'a [(f64, f64)],
    /// Colour.
    pub colour: RGBColor,
}

/// The loop's colour.
pub const LOOP: RGBColor = RGBColor(200, 30, 30);
/// The baseline's colour.
pub const BASELINE: RGBColor = RGBColor(30, 80, 200);
/// cyclictest's colour.
pub const CYCLICTEST: RGBColor = RGBColor(40, 150, 60);
/// A fourth colour (hop, input-to-command).
pub const OTHER: RGBColor = RGBColor(140, 90, 10);

fn err(path: &Path) -> impl Fn(String) -> PlotError + '_ {
    move |detail| PlotError {
        path: path.display().to_string(),
        detail,
    }
}

/// Percentile plot: each series is `(1/(1-q), value ns)`; drawn in microseconds.
pub fn latency_plot(title: &str, series: &[Series<'_>], path: &Path) -> Result<(), PlotError> {
    register_font();
    let e = err(path);
    let root = BitMapBackend::new(path, (1100, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let x_max = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .fold(10.0f64, f64::max)
        .max(1e3)
        * 1.5;
    let ys = || {
        series
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.1 / 1000.0))
            .filter(|y| *y > 0.0)
    };
    let y_min = ys().fold(1.0, f64::min).max(0.01) * 0.8;
    let y_max = ys().fold(1.0f64, f64::max) * 1.5;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, (FONT, 24))
        .margin(20)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d((1.0f64..x_max).log_scale(), (y_min..y_max).log_scale())
        .map_err(|x| e(x.to_string()))?;
    chart
        .configure_mesh()
        .x_desc("percentile")
        .y_desc("latency, us")
        .label_style((FONT, 16))
        .x_label_formatter(&|x| {
            let q = 100.0 * (1.0 - 1.0 / x);
            if q < 99.0 {
                format!("{q:.0}%")
            } else {
                let digits = (-(1.0 - q / 100.0).log10()).round() as usize;
                format!("{q:.*}%", digits.saturating_sub(2))
            }
        })
        .y_label_formatter(&|y| format!("{y}"))
        .draw()
        .map_err(|x| e(x.to_string()))?;
    for s in series {
        let colour = s.colour;
        chart
            .draw_series(LineSeries::new(
                s.points
                    .iter()
                    .filter(|p| p.1 > 0.0)
                    .map(|p| (p.0, p.1 / 1000.0)),
                colour.stroke_width(2),
            ))
            .map_err(|x| e(x.to_string()))?
            .label(s.name)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(3))
            });
    }
    chart
        .configure_series_labels()
        .label_font((FONT, 16))
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|x| e(x.to_string()))?;
    root.present().map_err(|x| e(x.to_string()))?;
    Ok(())
}

/// Lateness over time: each series is `(t s, lateness ns)`; drawn as points in microseconds.
pub fn timeline_plot(title: &str, series: &[Series<'_>], path: &Path) -> Result<(), PlotError> {
    register_font();
    let e = err(path);
    let root = BitMapBackend::new(path, (1100, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let all = || series.iter().flat_map(|s| s.points.iter());
    let t_max = all().map(|p| p.0).fold(1e-3f64, f64::max);
    let y_min = all()
        .map(|p| p.1 / 1000.0)
        .filter(|y| *y > 0.0)
        .fold(1.0, f64::min)
        .max(0.01)
        * 0.8;
    let y_max = all().map(|p| p.1 / 1000.0).fold(1.0f64, f64::max) * 1.5;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, (FONT, 24))
        .margin(20)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d(0.0..t_max * 1.02, (y_min..y_max).log_scale())
        .map_err(|x| e(x.to_string()))?;
    chart
        .configure_mesh()
        .x_desc("time since start, s")
        .y_desc("lateness, us")
        .label_style((FONT, 16))
        .draw()
        .map_err(|x| e(x.to_string()))?;
    for s in series {
        let colour = s.colour;
        chart
            .draw_series(
                s.points
                    .iter()
                    .filter(|p| p.1 > 0.0)
                    .map(|p| Circle::new((p.0, p.1 / 1000.0), 1, colour.filled())),
            )
            .map_err(|x| e(x.to_string()))?
            .label(s.name)
            .legend(move |(x, y)| Circle::new((x + 10, y), 4, colour.filled()));
    }
    chart
        .configure_series_labels()
        .label_font((FONT, 16))
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|x| e(x.to_string()))?;
    root.present().map_err(|x| e(x.to_string()))?;
    Ok(())
}

/// A human's path: its body id and `(t, x, y)` points.
pub type HumanPath = (u32, Vec<(f64, f64, f64)>);

/// What [`whatif_plot`] draws: each run's `(t, x, y, z, u)` per tick, each human's path, the
/// goal.
pub struct WhatIfSeries<'a> {
    /// The logged run.
    pub logged: &'a [(f64, f64, f64, f64, f64)],
    /// The what-if run.
    pub whatif: &'a [(f64, f64, f64, f64, f64)],
    /// The humans' logged paths.
    pub humans: &'a [HumanPath],
    /// The goal `[x, y]`.
    pub goal: [f64; 2],
}

/// The logged run's colour in the what-if plot.
pub const LOGGED: RGBColor = RGBColor(30, 80, 200);
/// The what-if run's colour.
pub const WHATIF: RGBColor = RGBColor(200, 30, 30);
/// The humans' colour.
pub const HUMANS: RGBColor = RGBColor(120, 120, 120);

/// The what-if figure: left, the robot's path logged and what-if with the humans' paths (equal
/// aspect, the goal marked, a dot every second); right, the opinion z and the attention u (log
/// axis) over time, both runs.
pub fn whatif_plot(title: &str, s: &WhatIfSeries<'_>, path: &Path) -> Result<(), PlotError> {
    register_font();
    let e = err(path);
    let root = BitMapBackend::new(path, (1500, 760)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let root = root
        .titled(title, (FONT, 22))
        .map_err(|x| e(x.to_string()))?;
    let (left, right) = root.split_horizontally(760);
    let (top, bottom) = right.split_vertically(370);

    // Paths, equal aspect.
    let xy = || {
        s.logged
            .iter()
            .chain(s.whatif.iter())
            .map(|p| (p.1, p.2))
            .chain(
                s.humans
                    .iter()
                    .flat_map(|(_, h)| h.iter().map(|p| (p.1, p.2))),
            )
            .chain(std::iter::once((s.goal[0], s.goal[1])))
    };
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (x, y) in xy() {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    let span = (x1 - x0).max(y1 - y0).max(1.0) + 1.0;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let mut chart = ChartBuilder::on(&left)
        .caption("paths (a dot every second)", (FONT, 18))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(
            cx - span / 2.0..cx + span / 2.0,
            cy - span / 2.0..cy + span / 2.0,
        )
        .map_err(|x| e(x.to_string()))?;
    chart
        .configure_mesh()
        .x_desc("x, m")
        .y_desc("y, m")
        .label_style((FONT, 14))
        .draw()
        .map_err(|x| e(x.to_string()))?;
    for (i, (_, h)) in s.humans.iter().enumerate() {
        let series = chart
            .draw_series(LineSeries::new(
                h.iter().map(|p| (p.1, p.2)),
                HUMANS.stroke_width(2),
            ))
            .map_err(|x| e(x.to_string()))?;
        if i == 0 {
            series.label("humans (logged)").legend(|(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], HUMANS.stroke_width(2))
            });
        }
    }
    for (name, run, colour) in [("logged", s.logged, LOGGED), ("what-if", s.whatif, WHATIF)] {
        // A point every 2 cm at most: the bitmap backend draws a thick line segment by
        // segment, and a path of millimetre segments comes out notched.
        let mut points: Vec<(f64, f64)> = Vec::new();
        for p in run {
            let far = points
                .last()
                .is_none_or(|l| (l.0 - p.1).hypot(l.1 - p.2) >= 0.02);
            if far {
                points.push((p.1, p.2));
            }
        }
        if let Some(last) = run.last() {
            points.push((last.1, last.2));
        }
        chart
            .draw_series(LineSeries::new(points, colour.stroke_width(3)))
            .map_err(|x| e(x.to_string()))?
            .label(format!("robot, {name}"))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(3))
            });
        // A dot every whole second.
        let mut next = 0.0;
        let dots: Vec<(f64, f64)> = run
            .iter()
            .filter(|p| {
                let due = p.0 >= next;
                if due {
                    next = p.0.floor() + 1.0;
                }
                due
            })
            .map(|p| (p.1, p.2))
            .collect();
        chart
            .draw_series(dots.into_iter().map(|p| Circle::new(p, 3, colour.filled())))
            .map_err(|x| e(x.to_string()))?;
    }
    chart
        .draw_series(std::iter::once(Cross::new(
            (s.goal[0], s.goal[1]),
            9,
            BLACK.stroke_width(3),
        )))
        .map_err(|x| e(x.to_string()))?
        .label("goal")
        .legend(|(x, y)| Cross::new((x + 10, y), 6, BLACK.stroke_width(2)));
    chart
        .configure_series_labels()
        .label_font((FONT, 14))
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|x| e(x.to_string()))?;

    // z and u over time.
    let t_max = s
        .logged
        .iter()
        .chain(s.whatif.iter())
        .map(|p| p.0)
        .fold(1.0f64, f64::max);
    // z on a symmetric log axis, sign(z) log10(1 + |z|): it reaches the thousands with
    // first-order attention, and what matters is near 0 (the decision) as much as its size.
    let symlog = |z: f64| z.signum() * (1.0 + z.abs()).log10();
    let z_max = s
        .logged
        .iter()
        .chain(s.whatif.iter())
        .map(|p| symlog(p.3).abs())
        .fold(1.0f64, f64::max)
        * 1.05;
    let mut z = ChartBuilder::on(&top)
        .caption("opinion z (> 0: pass left; symmetric log axis)", (FONT, 18))
        .margin(15)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..t_max, -z_max..z_max)
        .map_err(|x| e(x.to_string()))?;
    z.configure_mesh()
        .x_desc("t, s")
        .label_style((FONT, 14))
        .y_label_formatter(&|y: &f64| {
            let v = y.signum() * (10f64.powf(y.abs()) - 1.0);
            if v.abs() >= 10.0 {
                // Two significant digits (999.0 reads as 1000).
                let mag = 10f64.powf(v.abs().log10().floor() - 1.0);
                format!("{:.0}", (v / mag).round() * mag)
            } else {
                format!("{v:.1}")
            }
        })
        .draw()
        .map_err(|x| e(x.to_string()))?;
    // u on a log axis: it spans 0 to the thousands with first-order attention.
    const U_FLOOR: f64 = 1e-3;
    let u_max = s
        .logged
        .iter()
        .chain(s.whatif.iter())
        .map(|p| p.4)
        .fold(1.0f64, f64::max)
        * 2.0;
    let mut u = ChartBuilder::on(&bottom)
        .caption("attention u (log axis)", (FONT, 18))
        .margin(15)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..t_max, (U_FLOOR..u_max).log_scale())
        .map_err(|x| e(x.to_string()))?;
    u.configure_mesh()
        .x_desc("t, s")
        .label_style((FONT, 14))
        .draw()
        .map_err(|x| e(x.to_string()))?;
    for (name, run, colour) in [("logged", s.logged, LOGGED), ("what-if", s.whatif, WHATIF)] {
        z.draw_series(LineSeries::new(
            run.iter().map(|p| (p.0, symlog(p.3))),
            colour.stroke_width(2),
        ))
        .map_err(|x| e(x.to_string()))?
        .label(name)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(3)));
        u.draw_series(LineSeries::new(
            run.iter().map(|p| (p.0, p.4.max(U_FLOOR))),
            colour.stroke_width(2),
        ))
        .map_err(|x| e(x.to_string()))?;
    }
    z.configure_series_labels()
        .label_font((FONT, 14))
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|x| e(x.to_string()))?;
    root.present().map_err(|x| e(x.to_string()))?;
    Ok(())
}
