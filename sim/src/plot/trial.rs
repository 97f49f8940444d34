//! The trial plot (the paper's Fig. 2 bottom row and Fig. 5): the paths with a dot every second
//! and an arrow the way each mover goes, the goal a red star, and the opinion (as tanh z, which
//! is what turns the robot: its heading offset is beta tanh z) and the attention on a symlog axis
//! with the critical u* marked, so zero, u* and the thousands of the first-order attention all
//! show.

use super::{
    arrows_along, human_colour, register_font, runs, square_bounds, star, symlog, OrPlotError,
    PlotError, FONT, ROBOT,
};
use crate::trial::TrialResult;
use onav_nav::bifurcation::critical_attention;
use plotters::prelude::*;
use plotters::style::full_palette::{GREY, ORANGE, TEAL};
use std::path::Path;

/// The attention's tick values on the symlog axis, up to `max`, with u* among them.
fn attention_ticks(max: f64, u_star: f64) -> Vec<f64> {
    let gap = 0.06 * symlog(max);
    let mut ticks = vec![u_star];
    for v in [
        0.0, 0.5, 1.0, 2.0, 10.0, 100.0, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8,
    ] {
        if v <= max && ticks.iter().all(|t| (symlog(*t) - symlog(v)).abs() > gap) {
            ticks.push(v);
        }
    }
    ticks.sort_by(f64::total_cmp);
    ticks
}

/// The trial plot: left the paths (robot red, humans blue, a dot every second, an arrow every two,
/// boxes at the start, the goal a star), right tanh of the opinion and the attention over time.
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
    // Markers sized to the frame.
    let unit = (xr.1 - xr.0) / 160.0;

    let mut xy = ChartBuilder::on(&left)
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(55)
        .caption(
            "paths (dots every 1 s, arrows the way each goes)",
            (FONT, 20),
        )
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
                    [
                        (x - 2.0 * unit, y - 2.0 * unit),
                        (x + 2.0 * unit, y + 2.0 * unit),
                    ],
                    colour.stroke_width(2),
                )])
                .pe()?;
            }
            xy.draw_series(
                arrows_along(s, 2 * per_second, 3.0 * unit)
                    .into_iter()
                    .map(|head| Polygon::new(head, colour.filled())),
            )
            .pe()?;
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
        arrows_along(&robot_pts, 2 * per_second, 3.5 * unit)
            .into_iter()
            .map(|head| Polygon::new(head, ROBOT.filled())),
    )
    .pe()?;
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
                    (p.0 + 1.5 * unit, p.1),
                    (FONT, 13).into_font(),
                )
            }),
    )
    .pe()?;
    let (sx, sy) = (result.start.x, result.start.y);
    xy.draw_series([Rectangle::new(
        [
            (sx - 2.5 * unit, sy - 2.5 * unit),
            (sx + 2.5 * unit, sy + 2.5 * unit),
        ],
        ROBOT.stroke_width(2),
    )])
    .pe()?;
    let goal = (result.goal.x, result.goal.y);
    xy.draw_series([Polygon::new(star(goal, 4.0 * unit), ROBOT.filled())])
        .pe()?
        .label("goal")
        .legend(|(x, y)| Polygon::new(star_px((x + 10, y), 7), ROBOT.filled()));
    xy.configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, 15))
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .pe()?;

    let t_end = rows.last().map_or(1.0, |r| r.t).max(dt);
    let mut zc = ChartBuilder::on(&top)
        .margin(15)
        .x_label_area_size(35)
        .y_label_area_size(80)
        .caption(
            "opinion, tanh z (> 0: pass left; the heading offset is beta tanh z)",
            (FONT, 20),
        )
        .build_cartesian_2d(0.0..t_end, -1.1..1.1)
        .pe()?;
    zc.configure_mesh()
        .y_desc("tanh z")
        .y_label_formatter(&|v: &f64| format!("{:.1}", if v.abs() < 1e-9 { 0.0 } else { *v }))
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
    for run in runs(rows.iter().map(|r| (r.t, r.z.tanh())), 0.5) {
        zc.draw_series(LineSeries::new(run, TEAL.stroke_width(2)))
            .pe()?;
    }
    // The decision: the first tick with abs(z) > 0.1.
    if let Some(r) = rows
        .iter()
        .find(|r| r.z.abs() > onav_world::metrics::DECISION_Z)
    {
        zc.draw_series(DashedLineSeries::new(
            [(r.t, -1.1), (r.t, 1.1)],
            5,
            5,
            GREY.stroke_width(2),
        ))
        .pe()?;
        zc.draw_series([Text::new(
            format!("abs(z) > 0.1 at {:.2} s", r.t),
            (r.t + 0.01 * t_end, 0.95),
            (FONT, 15).into_font(),
        )])
        .pe()?;
    }
    zc.draw_series(
        rows.iter()
            .step_by(per_second)
            .map(|r| Circle::new((r.t, r.z.tanh()), 3, TEAL.filled())),
    )
    .pe()?;

    let u_star = critical_attention(result.params.d, result.params.alpha);
    let u_max = rows.iter().map(|r| r.u).fold(2.0 * u_star, f64::max);
    let ticks = attention_ticks(u_max, u_star);
    let y_top = symlog(u_max) * 1.05;
    let mut uc = ChartBuilder::on(&bottom)
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(80)
        .caption("attention u (symlog axis: log10(1 + u))", (FONT, 20))
        .build_cartesian_2d(0.0..t_end, 0.0..y_top)
        .pe()?;
    uc.configure_mesh()
        .x_desc("t, s")
        .light_line_style(WHITE.mix(0.0))
        .y_labels(0)
        .y_desc("u (symlog)")
        .label_style((FONT, 15))
        .axis_desc_style((FONT, 17))
        .draw()
        .pe()?;
    // The symlog ticks: a light line and its value at the left edge.
    for v in &ticks {
        let y = symlog(*v);
        uc.draw_series(LineSeries::new(
            [(0.0, y), (t_end, y)],
            GREY.mix(0.35).stroke_width(1),
        ))
        .pe()?;
        let label = if (*v - u_star).abs() < 1e-12 {
            format!("u* = {u_star}")
        } else if *v >= 1000.0 {
            format!("{v:.0e}")
        } else {
            format!("{v}")
        };
        uc.draw_series([Text::new(
            label,
            (0.005 * t_end, y + 0.012 * y_top),
            (FONT, 13).into_font().color(&BLACK.mix(0.7)),
        )])
        .pe()?;
    }
    uc.draw_series(DashedLineSeries::new(
        [(0.0, symlog(u_star)), (t_end, symlog(u_star))],
        8,
        6,
        GREY.stroke_width(2),
    ))
    .pe()?
    .label(format!(
        "u* = d/alpha = {u_star:.3}: above it, deadlock is unstable"
    ))
    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], GREY.stroke_width(2)));
    for (j, run) in runs(rows.iter().map(|r| (r.t, symlog(r.u))), 0.1)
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
            .map(|r| Circle::new((r.t, symlog(r.u)), 3, ORANGE.filled())),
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

/// A star in pixels, for a legend.
fn star_px(c: (i32, i32), r: i32) -> Vec<(i32, i32)> {
    star((f64::from(c.0), f64::from(c.1)), f64::from(r))
        .into_iter()
        .map(|(x, y)| (x.round() as i32, (2.0 * f64::from(c.1) - y).round() as i32))
        .collect()
}
