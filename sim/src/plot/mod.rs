//! PNG plots of the virtual lab with `plotters`: a trial (paths with time markers, opinion and attention over
//! time, as the paper's Fig. 2 bottom row), the deadlock grid (Fig. 7) with its path-length and min-distance
//! summaries (Figs. 8, 9), and the pitchfork (Fig. 4a/4b).
//!
//! The font (DejaVu Sans) is compiled in and registered with plotters' `ab_glyph` backend, so no fontconfig
//! and no system font is needed.

use crate::grid::{grid_stats, path_length_increase, GridRun, Lean, BETAS_DEG};
use crate::trial::TrialResult;
use onav_nav::bifurcation::{critical_attention, equilibria};
use plotters::prelude::*;
use plotters::style::full_palette::{DEEPORANGE, GREEN_700, GREY, INDIGO, ORANGE, PURPLE};
use std::path::Path;
use std::sync::Once;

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
        let bytes: &'static [u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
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

/// The trial plot: left the paths (robot red, humans blue, a dot every second, boxes at the start), right the
/// opinion z and the attention u over time.
pub fn trial_plot(result: &TrialResult, path: &Path) -> Result<(), PlotError> {
    register_font();
    let root = BitMapBackend::new(path, (1500, 700)).into_drawing_area();
    root.fill(&WHITE).pe()?;
    let root = root
        .titled(
            &format!("{} (seed {})", result.scenario, result.seed),
            (FONT, 26),
        )
        .pe()?;
    let (left, right) = root.split_horizontally(720);
    let (top, bottom) = right.split_vertically(330);

    let rows = &result.rows;
    let n_h = result.human_ids.len();
    let dt = if rows.len() > 1 {
        rows[1].t - rows[0].t
    } else {
        0.01
    };
    let per_second = ((1.0 / dt).round() as usize).max(1);
    let robot_pts: Vec<(f64, f64)> = rows.iter().map(|r| (r.x, r.y)).collect();
    // Frame the robot's path and the humans that come within 6 m of it.
    let (rx0, rx1, ry0, ry1) = robot_pts.iter().fold(
        (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ),
        |(a, b, c, d), &(x, y)| (a.min(x), b.max(x), c.min(y), d.max(y)),
    );
    let near = |x: f64, y: f64| x > rx0 - 6.0 && x < rx1 + 6.0 && y > ry0 - 6.0 && y < ry1 + 6.0;
    let human_pts = (0..rows.len())
        .flat_map(|i| (0..n_h).filter_map(move |k| result.human_position(i, k)))
        .map(|p| (p.x, p.y))
        .filter(|&(x, y)| near(x, y));
    let all = robot_pts
        .iter()
        .copied()
        .chain(human_pts)
        .chain([(result.goal.x, result.goal.y)]);
    let (xr, yr) = square_bounds(all, 0.6, 640.0, 600.0);

    let mut xy = ChartBuilder::on(&left)
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(55)
        .caption("paths (dots every 1 s)", (FONT, 20))
        .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
        .pe()?;
    xy.configure_mesh()
        .x_desc("x, m")
        .y_desc("y, m")
        .label_style((FONT, 15))
        .axis_desc_style((FONT, 17))
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .pe()?;
    for k in 0..n_h {
        let colour = human_colour(k, n_h);
        // Split into present stretches.
        let mut stretch: Vec<(f64, f64)> = Vec::new();
        let mut stretches = Vec::new();
        for i in 0..rows.len() {
            match result.human_position(i, k) {
                Some(p) => stretch.push((p.x, p.y)),
                None if !stretch.is_empty() => stretches.push(std::mem::take(&mut stretch)),
                None => {}
            }
        }
        if !stretch.is_empty() {
            stretches.push(stretch);
        }
        for (j, s) in stretches.iter().enumerate() {
            let thin = s.iter().step_by(5).chain(s.last()).copied();
            let series = xy
                .draw_series(LineSeries::new(thin, colour.stroke_width(2)))
                .pe()?;
            if k == 0 && j == 0 {
                series
                    .label(if n_h == 1 { "human" } else { "humans" })
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                    });
            }
            if let Some(&(x, y)) = s.first() {
                xy.draw_series([Rectangle::new(
                    [(x - 0.12, y - 0.12), (x + 0.12, y + 0.12)],
                    colour.stroke_width(2),
                )])
                .pe()?;
            }
        }
        let dots = (0..rows.len())
            .step_by(per_second)
            .filter_map(|i| result.human_position(i, k))
            .map(|p| Circle::new((p.x, p.y), 3, colour.filled()));
        xy.draw_series(dots).pe()?;
    }
    let thin = robot_pts.iter().step_by(5).chain(robot_pts.last()).copied();
    xy.draw_series(LineSeries::new(thin, ROBOT.stroke_width(3)))
        .pe()?
        .label("robot")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], ROBOT.stroke_width(3)));
    xy.draw_series(
        robot_pts
            .iter()
            .step_by(per_second)
            .map(|&p| Circle::new(p, 4, ROBOT.filled())),
    )
    .pe()?;
    xy.draw_series(
        robot_pts
            .iter()
            .enumerate()
            .step_by(2 * per_second)
            .skip(1)
            .map(|(i, &p)| {
                Text::new(
                    format!("{:.0}s", rows[i].t),
                    (p.0 + 0.08, p.1),
                    (FONT, 13).into_font(),
                )
            }),
    )
    .pe()?;
    let (sx, sy) = (result.start.x, result.start.y);
    xy.draw_series([Rectangle::new(
        [(sx - 0.15, sy - 0.15), (sx + 0.15, sy + 0.15)],
        ROBOT.stroke_width(2),
    )])
    .pe()?;
    let (gx, gy) = (result.goal.x, result.goal.y);
    xy.draw_series([Cross::new((gx, gy), 8, ROBOT.stroke_width(2))])
        .pe()?;
    xy.configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, 15))
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .pe()?;

    let t_end = rows.last().map_or(1.0, |r| r.t).max(dt);
    let z_max = rows.iter().map(|r| r.z.abs()).fold(0.0, f64::max).max(0.5) * 1.1;
    let mut zc = ChartBuilder::on(&top)
        .margin(15)
        .x_label_area_size(35)
        .y_label_area_size(80)
        .caption("opinion z (> 0: pass left)", (FONT, 20))
        .build_cartesian_2d(0.0..t_end, -z_max..z_max)
        .pe()?;
    zc.configure_mesh()
        .y_desc("z")
        .light_line_style(WHITE.mix(0.0))
        .label_style((FONT, 15))
        .axis_desc_style((FONT, 17))
        .draw()
        .pe()?;
    zc.draw_series(LineSeries::new(
        [(0.0, 0.0), (t_end, 0.0)],
        GREY.stroke_width(1),
    ))
    .pe()?;
    for run in runs(rows.iter().map(|r| (r.t, r.z)), 0.2 * z_max) {
        zc.draw_series(LineSeries::new(run, ROBOT.stroke_width(2)))
            .pe()?;
    }
    // The decision: the first tick with abs(z) > 0.1.
    if let Some(r) = rows
        .iter()
        .find(|r| r.z.abs() > onav_world::metrics::DECISION_Z)
    {
        zc.draw_series(DashedLineSeries::new(
            [(r.t, -z_max), (r.t, z_max)],
            5,
            5,
            GREY.stroke_width(2),
        ))
        .pe()?;
        zc.draw_series([Text::new(
            format!("abs(z) > 0.1 at {:.2} s", r.t),
            (r.t + 0.01 * t_end, 0.85 * z_max),
            (FONT, 15).into_font(),
        )])
        .pe()?;
    }
    zc.draw_series(
        rows.iter()
            .step_by(per_second)
            .map(|r| Circle::new((r.t, r.z), 3, ROBOT.filled())),
    )
    .pe()?;

    let u_star = critical_attention(result.params.d, result.params.alpha);
    let u_max = rows.iter().map(|r| r.u).fold(u_star, f64::max) * 1.1;
    let mut uc = ChartBuilder::on(&bottom)
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(80)
        .caption("attention u", (FONT, 20))
        .build_cartesian_2d(0.0..t_end, 0.0..u_max)
        .pe()?;
    uc.configure_mesh()
        .x_desc("t, s")
        .light_line_style(WHITE.mix(0.0))
        .y_desc("u")
        .label_style((FONT, 15))
        .axis_desc_style((FONT, 17))
        .draw()
        .pe()?;
    uc.draw_series(DashedLineSeries::new(
        [(0.0, u_star), (t_end, u_star)],
        8,
        6,
        GREY.stroke_width(2),
    ))
    .pe()?
    .label(format!("u* = d/alpha = {u_star:.3}"))
    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], GREY.stroke_width(2)));
    for (j, run) in runs(rows.iter().map(|r| (r.t, r.u)), 0.2 * u_max)
        .into_iter()
        .enumerate()
    {
        let series = uc
            .draw_series(LineSeries::new(run, ORANGE.stroke_width(2)))
            .pe()?;
        if j == 0 {
            series.label("u").legend(|(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], ORANGE.stroke_width(2))
            });
        }
    }
    uc.draw_series(
        rows.iter()
            .step_by(per_second)
            .map(|r| Circle::new((r.t, r.u), 3, ORANGE.filled())),
    )
    .pe()?;
    uc.configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, 15))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .pe()?;
    root.present().pe()?;
    Ok(())
}

fn label_of(rb: Lean, h: Lean) -> String {
    format!("{}{}", rb.as_str(), h.as_str())
}

/// The 3x3 grid of paths (rows: robot bias L, U, R; columns: human L, U, R), both betas in each panel.
pub fn grid_plot(run: &GridRun, path: &Path) -> Result<(), PlotError> {
    register_font();
    let root = BitMapBackend::new(path, (1500, 1650)).into_drawing_area();
    root.fill(&WHITE).pe()?;
    let root = root
        .titled(
            "deadlock grid: robot orange (β = π/4) and purple (β = π/6), human blue; panel = robot bias, human",
            (FONT, 22),
        )
        .pe()?;
    let panels = root.split_evenly((3, 3));
    for (p, area) in panels.iter().enumerate() {
        let (rb, h) = (Lean::ALL[p / 3], Lean::ALL[p % 3]);
        let mut chart = ChartBuilder::on(area)
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(40)
            .caption(
                format!(
                    "{}  (robot bias {}, human {})",
                    label_of(rb, h),
                    rb.as_str(),
                    h.as_str()
                ),
                (FONT, 19),
            )
            .build_cartesian_2d(-3.0..3.0, -1.5..7.0)
            .pe()?;
        chart
            .configure_mesh()
            .label_style((FONT, 13))
            .light_line_style(WHITE.mix(0.0))
            .draw()
            .pe()?;
        for (entry, paths) in run.entries.iter().zip(&run.paths) {
            if entry.robot_bias != rb || entry.human != h {
                continue;
            }
            let colour = if entry.beta_deg == BETAS_DEG[0] {
                BETA45
            } else {
                BETA30
            };
            chart
                .draw_series(LineSeries::new(
                    paths.human.iter().copied(),
                    HUMAN.mix(0.5).stroke_width(1),
                ))
                .pe()?;
            chart
                .draw_series(LineSeries::new(
                    paths.robot.iter().copied(),
                    colour.mix(0.8).stroke_width(2),
                ))
                .pe()?;
        }
        chart
            .draw_series([
                Rectangle::new([(-0.15, -0.15), (0.15, 0.15)], ROBOT.stroke_width(2)),
                Rectangle::new([(-0.15, 5.95), (0.15, 6.25)], HUMAN.stroke_width(2)),
            ])
            .pe()?;
    }
    root.present().pe()?;
    Ok(())
}

fn config_axis_label(i: i32) -> String {
    if (0..9).contains(&i) {
        label_of(Lean::ALL[i as usize / 3], Lean::ALL[i as usize % 3])
    } else {
        String::new()
    }
}

/// Fig. 8: the percent increase of the mean path length for beta = pi/4 over pi/6, per configuration, dotted
/// lines linking the same robot bias.
pub fn path_length_plot(run: &GridRun, path: &Path) -> Result<(), PlotError> {
    register_font();
    let inc = path_length_increase(&grid_stats(&run.entries));
    let top = inc.iter().map(|x| x.2).fold(1.0, f64::max) * 1.2;
    let bottom = inc.iter().map(|x| x.2).fold(0.0, f64::min) * 1.2 - 0.5;
    let root = BitMapBackend::new(path, (1000, 600)).into_drawing_area();
    root.fill(&WHITE).pe()?;
    let mut chart = ChartBuilder::on(&root)
        .margin(20)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .caption("path length increase, beta = pi/4 vs pi/6", (FONT, 24))
        .build_cartesian_2d(-1i32..9i32, bottom..top)
        .pe()?;
    chart
        .configure_mesh()
        .x_labels(11)
        .x_label_formatter(&|i| config_axis_label(*i))
        .x_desc("configuration (robot bias, human)")
        .y_desc("increase, %")
        .light_line_style(WHITE.mix(0.0))
        .label_style((FONT, 16))
        .axis_desc_style((FONT, 18))
        .draw()
        .pe()?;
    chart
        .draw_series(LineSeries::new([(-1, 0.0), (9, 0.0)], GREY.stroke_width(1)))
        .pe()?;
    for (g, rb) in Lean::ALL.into_iter().enumerate() {
        let pts: Vec<(i32, f64)> = inc
            .iter()
            .enumerate()
            .filter(|(_, x)| x.0 == rb)
            .map(|(i, x)| (i as i32, x.2))
            .collect();
        let colour = [BETA45, INDIGO, GREEN_700][g];
        chart
            .draw_series(DashedLineSeries::new(
                pts.clone(),
                4,
                5,
                colour.stroke_width(2),
            ))
            .pe()?;
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 6, colour.filled())))
            .pe()?
            .label(format!("robot bias {}", rb.as_str()))
            .legend(move |(x, y)| Circle::new((x + 10, y), 6, colour.filled()));
        chart
            .draw_series(pts.iter().map(|&(i, v)| {
                EmptyElement::at((i, v))
                    + Text::new(format!("{v:+.1}%"), (10, -18), (FONT, 15).into_font())
            }))
            .pe()?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, 16))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .pe()?;
    root.present().pe()?;
    Ok(())
}

/// Fig. 9: the mean minimum robot-human distance per configuration and beta, dotted lines linking the same beta
/// and robot bias.
pub fn min_distance_plot(run: &GridRun, path: &Path) -> Result<(), PlotError> {
    register_font();
    let stats = grid_stats(&run.entries);
    let top = stats
        .iter()
        .map(|s| s.mean_min_distance_m)
        .filter(|v| v.is_finite())
        .fold(1.0, f64::max)
        * 1.2;
    let root = BitMapBackend::new(path, (1000, 600)).into_drawing_area();
    root.fill(&WHITE).pe()?;
    let mut chart = ChartBuilder::on(&root)
        .margin(20)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .caption("mean minimum robot-human distance", (FONT, 24))
        .build_cartesian_2d(-1i32..9i32, 0.0..top)
        .pe()?;
    chart
        .configure_mesh()
        .x_labels(11)
        .x_label_formatter(&|i| config_axis_label(*i))
        .x_desc("configuration (robot bias, human)")
        .y_desc("min distance, m")
        .light_line_style(WHITE.mix(0.0))
        .label_style((FONT, 16))
        .axis_desc_style((FONT, 18))
        .draw()
        .pe()?;
    let r = crate::grid::COLLISION_RADIUS_M;
    chart
        .draw_series(DashedLineSeries::new(
            [(-1, r), (9, r)],
            6,
            6,
            ROBOT.stroke_width(1),
        ))
        .pe()?
        .label("collision radius")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], ROBOT.stroke_width(1)));
    for (b, beta) in BETAS_DEG.into_iter().enumerate() {
        let colour = [BETA45, BETA30][b];
        for (g, rb) in Lean::ALL.into_iter().enumerate() {
            let pts: Vec<(i32, f64)> = Lean::ALL
                .into_iter()
                .enumerate()
                .filter_map(|(j, h)| {
                    stats
                        .iter()
                        .find(|s| s.robot_bias == rb && s.human == h && s.beta_deg == beta)
                        .map(|s| ((g * 3 + j) as i32, s.mean_min_distance_m))
                })
                .collect();
            chart
                .draw_series(DashedLineSeries::new(
                    pts.clone(),
                    4,
                    5,
                    colour.stroke_width(2),
                ))
                .pe()?;
            let series = chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 6, colour.filled())))
                .pe()?;
            if g == 0 {
                series
                    .label(if b == 0 { "beta = pi/4" } else { "beta = pi/6" })
                    .legend(move |(x, y)| Circle::new((x + 10, y), 6, colour.filled()));
            }
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, 16))
        .position(SeriesLabelPosition::LowerRight)
        .draw()
        .pe()?;
    root.present().pe()?;
    Ok(())
}

/// Which branch of the pitchfork an equilibrium is on.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Branch {
    Lower,
    Middle,
    Upper,
}

/// Fig. 4: the equilibria of dz/dt = -d z + u tanh(alpha z + b) for u from 0 to 3 u*, stable solid (blue),
/// unstable dashed (red), u* marked.
pub fn pitchfork_plot(d: f64, alpha: f64, b: f64, path: &Path) -> Result<(), PlotError> {
    register_font();
    let u_star = critical_attention(d, alpha);
    let u_end = 3.0 * u_star;
    const N: usize = 600;
    // (u, branch, z, stable) samples.
    let mut samples: Vec<Vec<(f64, Branch, f64, bool)>> = Vec::with_capacity(N + 1);
    for i in 0..=N {
        let u = u_end * i as f64 / N as f64;
        let eq = equilibria(u, b, d, alpha);
        let s = eq.as_slice();
        let tagged = match s.len() {
            3 => vec![
                (Branch::Lower, s[0]),
                (Branch::Middle, s[1]),
                (Branch::Upper, s[2]),
            ],
            2 => vec![(Branch::Lower, s[0]), (Branch::Upper, s[1])],
            1 => {
                let br = if b > 0.0 {
                    Branch::Upper
                } else if b < 0.0 {
                    Branch::Lower
                } else {
                    Branch::Middle
                };
                vec![(br, s[0])]
            }
            _ => vec![],
        };
        samples.push(
            tagged
                .into_iter()
                .map(|(br, e)| (u, br, e.z, e.stable))
                .collect(),
        );
    }
    let z_max = samples
        .iter()
        .flatten()
        .map(|s| s.2.abs())
        .fold(1.0, f64::max)
        * 1.1;

    let root = BitMapBackend::new(path, (900, 650)).into_drawing_area();
    root.fill(&WHITE).pe()?;
    let mut chart = ChartBuilder::on(&root)
        .margin(20)
        .x_label_area_size(50)
        .y_label_area_size(60)
        .caption(
            format!("pitchfork of dz/dt = -d z + u tanh(alpha z + b): d = {d}, alpha = {alpha}, b = {b}"),
            (FONT, 20),
        )
        .build_cartesian_2d(0.0..u_end, -z_max..z_max)
        .pe()?;
    chart
        .configure_mesh()
        .x_desc("attention u")
        .y_desc("equilibrium opinion z")
        .label_style((FONT, 16))
        .axis_desc_style((FONT, 18))
        .draw()
        .pe()?;
    let stable_style = HUMAN.stroke_width(3);
    let unstable_style = ROBOT.stroke_width(3);
    for br in [Branch::Lower, Branch::Middle, Branch::Upper] {
        // Runs of consecutive samples on this branch with one stability.
        let mut run: Vec<(f64, f64)> = Vec::new();
        let mut run_stable = true;
        let mut flush = |run: &mut Vec<(f64, f64)>, stable: bool| -> Result<(), PlotError> {
            if run.len() >= 2 {
                if stable {
                    chart
                        .draw_series(LineSeries::new(run.clone(), stable_style))
                        .pe()?;
                } else {
                    chart
                        .draw_series(DashedLineSeries::new(run.clone(), 10, 8, unstable_style))
                        .pe()?;
                }
            }
            run.clear();
            Ok(())
        };
        for s in &samples {
            match s.iter().find(|e| e.1 == br) {
                Some(&(u, _, z, stable)) => {
                    if !run.is_empty() && stable != run_stable {
                        let last = run[run.len() - 1];
                        flush(&mut run, run_stable)?;
                        run.push(last);
                    }
                    run_stable = stable;
                    run.push((u, z));
                }
                None => flush(&mut run, run_stable)?,
            }
        }
        flush(&mut run, run_stable)?;
    }
    chart
        .draw_series(DashedLineSeries::new(
            [(u_star, -z_max), (u_star, z_max)],
            4,
            6,
            GREY.stroke_width(2),
        ))
        .pe()?;
    chart
        .draw_series([Text::new(
            format!("u* = d/alpha = {u_star}"),
            (u_star + 0.02 * u_end, 0.9 * z_max),
            (FONT, 17).into_font(),
        )])
        .pe()?;
    // Legend entries.
    chart
        .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
        .pe()?
        .label("stable")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 25, y)], stable_style));
    chart
        .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
        .pe()?
        .label("unstable")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 25, y)], unstable_style));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, 16))
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .pe()?;
    root.present().pe()?;
    Ok(())
}
