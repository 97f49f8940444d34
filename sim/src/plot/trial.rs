//! The trial plot (the paper's Fig. 2 bottom row): the paths with a dot every second, and the
//! opinion and attention over time.

use super::{
    human_colour, register_font, runs, square_bounds, OrPlotError, PlotError, FONT, ROBOT,
};
use crate::trial::TrialResult;
use onav_nav::bifurcation::critical_attention;
use plotters::prelude::*;
use plotters::style::full_palette::{GREY, ORANGE};
use std::path::Path;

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
