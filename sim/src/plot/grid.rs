//! The deadlock grid's figures: the 3x3 grid of paths (the paper's Fig. 7), the path-length
//! increase (Fig. 8) and the mean minimum distance (Fig. 9).

use super::{register_font, OrPlotError, PlotError, BETA30, BETA45, FONT, HUMAN, ROBOT};
use crate::grid::{grid_stats, path_length_increase, GridRun, Lean, BETAS_DEG, COLLISION_RADIUS_M};
use plotters::prelude::*;
use plotters::style::full_palette::{GREEN_700, GREY, INDIGO};
use std::path::Path;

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
    let r = COLLISION_RADIUS_M;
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
