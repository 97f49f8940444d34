//! The deadlock grid's figures: the 3x3 grid of paths (the paper's Fig. 7), the path-length
//! increase (Fig. 8) and the mean minimum distance (Fig. 9).

use super::{
    register_font, square_bounds, star, OrPlotError, PlotError, BETA30, BETA45, FONT, HUMAN, ROBOT,
};
use crate::grid::GridEntry;
use crate::grid::{grid_stats, path_length_increase, GridRun, Lean, BETAS_DEG, COLLISION_RADIUS_M};
use plotters::prelude::*;
use plotters::style::full_palette::{GREEN_700, GREY, INDIGO};
use std::path::Path;

fn label_of(rb: Lean, h: Lean) -> String {
    format!("{}{}", rb.as_str(), h.as_str())
}

/// A shade of `base` for seed number `k` of `n`: from the colour itself to a darker one, so each
/// seed's line can be told apart where they part.
fn seed_shade(base: RGBColor, k: usize, n: usize) -> RGBColor {
    let f = if n > 1 {
        k as f64 / (n - 1) as f64
    } else {
        0.0
    };
    let dark = |c: u8| (f64::from(c) * (1.0 - 0.55 * f)).round() as u8;
    RGBColor(dark(base.0), dark(base.1), dark(base.2))
}

/// The 3x3 grid of paths (rows: robot bias L, U, R; columns: human L, U, R), both betas in each
/// panel, one line per seed (a shade each), axes in metres at equal scale, the goal a star.
pub fn grid_plot(run: &GridRun, path: &Path) -> Result<(), PlotError> {
    register_font();
    let root = BitMapBackend::new(path, (1500, 1800)).into_drawing_area();
    root.fill(&WHITE).pe()?;
    let root = root
        .titled(
            "deadlock grid: robot orange (β = π/4) and purple (β = π/6), one shade per seed; human blue; goal ★",
            (FONT, 22),
        )
        .pe()?;
    let panels = root.split_evenly((3, 3));
    let seeds: Vec<u64> = {
        let mut v: Vec<u64> = run.entries.iter().map(|e| e.seed).collect();
        v.sort_unstable();
        v.dedup();
        v
    };
    for (p, area) in panels.iter().enumerate() {
        let (rb, h) = (Lean::ALL[p / 3], Lean::ALL[p % 3]);
        let (w, ht) = area.dim_in_pixel();
        // Equal metres per pixel over the plotting area (margins and label areas taken off).
        let (xr, yr) = square_bounds(
            [(-2.6, -1.2), (2.6, 7.3)].into_iter(),
            0.0,
            f64::from(w) - 20.0 - 55.0,
            f64::from(ht) - 20.0 - 45.0 - 30.0,
        );
        let mut chart = ChartBuilder::on(area)
            .margin(10)
            .x_label_area_size(45)
            .y_label_area_size(55)
            .caption(
                format!(
                    "{}  (robot bias {}, human {})",
                    label_of(rb, h),
                    rb.as_str(),
                    h.as_str()
                ),
                (FONT, 19),
            )
            .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
            .pe()?;
        chart
            .configure_mesh()
            .x_desc("x, m")
            .y_desc("y, m")
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 14))
            .light_line_style(WHITE.mix(0.0))
            .draw()
            .pe()?;
        for (entry, paths) in run.entries.iter().zip(&run.paths) {
            if entry.robot_bias != rb || entry.human != h {
                continue;
            }
            let base = if entry.beta_deg == BETAS_DEG[0] {
                BETA45
            } else {
                BETA30
            };
            let k = seeds.iter().position(|s| *s == entry.seed).unwrap_or(0);
            chart
                .draw_series(LineSeries::new(
                    paths.human.iter().copied(),
                    HUMAN.mix(0.35).stroke_width(1),
                ))
                .pe()?;
            chart
                .draw_series(LineSeries::new(
                    paths.robot.iter().copied(),
                    seed_shade(base, k, seeds.len()).stroke_width(2),
                ))
                .pe()?;
        }
        chart
            .draw_series([
                Rectangle::new([(-0.15, -0.15), (0.15, 0.15)], ROBOT.stroke_width(2)),
                Rectangle::new([(-0.15, 5.95), (0.15, 6.25)], HUMAN.stroke_width(2)),
            ])
            .pe()?;
        chart
            .draw_series([Polygon::new(star((0.0, 6.1), 0.22), ROBOT.filled())])
            .pe()?;
    }
    root.present().pe()?;
    Ok(())
}

/// The per-seed path length increase of beta = pi/4 over pi/6 (the trials paired by seed), per
/// configuration: (robot bias, human, least, most), percent.
fn seed_increases(entries: &[GridEntry]) -> Vec<(Lean, Lean, f64, f64)> {
    let mut out = Vec::new();
    for rb in Lean::ALL {
        for h in Lean::ALL {
            let of = |beta: f64| {
                entries
                    .iter()
                    .filter(|e| e.robot_bias == rb && e.human == h && e.beta_deg == beta)
                    .map(|e| (e.seed, e.metrics.path_length_m))
                    .collect::<Vec<_>>()
            };
            let (a, b) = (of(BETAS_DEG[0]), of(BETAS_DEG[1]));
            let incs: Vec<f64> = a
                .iter()
                .filter_map(|(s, pa)| {
                    b.iter()
                        .find(|(t, _)| t == s)
                        .map(|(_, pb)| 100.0 * (pa - pb) / pb)
                })
                .collect();
            if !incs.is_empty() {
                let lo = incs.iter().copied().fold(f64::INFINITY, f64::min);
                let hi = incs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                out.push((rb, h, lo, hi));
            }
        }
    }
    out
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
    let spread = seed_increases(&run.entries);
    let top = spread
        .iter()
        .map(|x| x.3)
        .chain(inc.iter().map(|x| x.2))
        .fold(1.0, f64::max)
        * 1.2;
    let bottom = spread
        .iter()
        .map(|x| x.2)
        .chain(inc.iter().map(|x| x.2))
        .fold(0.0, f64::min)
        * 1.2
        - 0.5;
    let root = BitMapBackend::new(path, (1000, 600)).into_drawing_area();
    root.fill(&WHITE).pe()?;
    let mut chart = ChartBuilder::on(&root)
        .margin(20)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .caption(
            "path length increase, β = π/4 over π/6 (bars: range over the seeds, paired)",
            (FONT, 22),
        )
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
            .draw_series(
                spread
                    .iter()
                    .enumerate()
                    .filter(|(_, x)| x.0 == rb)
                    .map(|(i, x)| {
                        PathElement::new(
                            vec![(i as i32, x.2), (i as i32, x.3)],
                            colour.mix(0.6).stroke_width(3),
                        )
                    }),
            )
            .pe()?;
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
        .position(SeriesLabelPosition::LowerRight)
        .draw()
        .pe()?;
    root.present().pe()?;
    Ok(())
}

/// Fig. 9: the mean minimum robot-human distance per configuration and beta, dotted lines linking
/// the same beta and robot bias, and bars from the least to the most over the seeds.
pub fn min_distance_plot(run: &GridRun, path: &Path) -> Result<(), PlotError> {
    register_font();
    let stats = grid_stats(&run.entries);
    let top = run
        .entries
        .iter()
        .filter_map(|e| e.metrics.min_distance_m)
        .filter(|v| v.is_finite())
        .fold(1.0, f64::max)
        * 1.15;
    let root = BitMapBackend::new(path, (1000, 600)).into_drawing_area();
    root.fill(&WHITE).pe()?;
    let mut chart = ChartBuilder::on(&root)
        .margin(20)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .caption(
            "mean minimum robot-human distance (bars: range over the seeds)",
            (FONT, 22),
        )
        .build_cartesian_2d(-1f64..9f64, 0.0..top)
        .pe()?;
    chart
        .configure_mesh()
        .x_labels(11)
        .x_label_formatter(&|x| {
            let i = x.round();
            if (x - i).abs() < 1e-6 {
                config_axis_label(i as i32)
            } else {
                String::new()
            }
        })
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
            [(-1.0, r), (9.0, r)],
            6,
            6,
            ROBOT.stroke_width(1),
        ))
        .pe()?
        .label("collision radius")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], ROBOT.stroke_width(1)));
    for (b, beta) in BETAS_DEG.into_iter().enumerate() {
        let colour = [BETA45, BETA30][b];
        let dx = if b == 0 { -0.1 } else { 0.1 };
        for (g, rb) in Lean::ALL.into_iter().enumerate() {
            let mut pts = Vec::new();
            for (j, h) in Lean::ALL.into_iter().enumerate() {
                let x = (g * 3 + j) as f64 + dx;
                if let Some(s) = stats
                    .iter()
                    .find(|s| s.robot_bias == rb && s.human == h && s.beta_deg == beta)
                {
                    pts.push((x, s.mean_min_distance_m));
                }
                let d: Vec<f64> = run
                    .entries
                    .iter()
                    .filter(|e| e.robot_bias == rb && e.human == h && e.beta_deg == beta)
                    .filter_map(|e| e.metrics.min_distance_m)
                    .collect();
                if !d.is_empty() {
                    let lo = d.iter().copied().fold(f64::INFINITY, f64::min);
                    let hi = d.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                    chart
                        .draw_series([PathElement::new(
                            vec![(x, lo), (x, hi)],
                            colour.mix(0.7).stroke_width(3),
                        )])
                        .pe()?;
                }
            }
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
                    .label(if b == 0 { "β = π/4" } else { "β = π/6" })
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
