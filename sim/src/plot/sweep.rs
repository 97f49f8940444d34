//! The sweep's heat map: for each beta a panel, the human's bearing angle across and its onset
//! down, each cell coloured by what most of its trials did (adapt, keep the bias, collide) and
//! labelled with how many adapted.

use super::{register_font, OrPlotError, PlotError, FONT};
use crate::sweep::{Outcome, SweepRun};
use plotters::prelude::*;
use plotters::style::full_palette::{GREEN_600, GREY_400, ORANGE_600, RED_600};
use std::path::Path;

fn colour(o: Outcome) -> RGBColor {
    match o {
        Outcome::Adapt => GREEN_600,
        Outcome::Keep => ORANGE_600,
        Outcome::Collide => RED_600,
        Outcome::Other => GREY_400,
    }
}

/// The heat map (see the module docs).
pub fn sweep_plot(run: &SweepRun, path: &Path) -> Result<(), PlotError> {
    register_font();
    let betas = run.betas();
    let width = 760 * betas.len().max(1) as u32;
    let root = BitMapBackend::new(path, (width, 720)).into_drawing_area();
    root.fill(&WHITE).pe()?;
    let root = root
        .titled(
            &format!(
                "{}: where the robot adapts to the human (green), keeps its bias (orange) or collides (red); label = adapted/trials",
                run.config
            ),
            (FONT, 20),
        )
        .pe()?;
    let panels = root.split_evenly((1, betas.len().max(1)));
    for (area, beta) in panels.iter().zip(&betas) {
        let cells: Vec<_> = run.cells.iter().filter(|c| c.beta_deg == *beta).collect();
        let step = |vals: Vec<f64>| -> (f64, f64, f64) {
            let mut v = vals;
            v.sort_by(f64::total_cmp);
            v.dedup();
            let s = if v.len() > 1 { v[1] - v[0] } else { 1.0 };
            (v[0], v[v.len() - 1], s)
        };
        let (a0, a1, da) = step(cells.iter().map(|c| c.bear_deg).collect());
        let (o0, o1, d_o) = step(cells.iter().map(|c| c.onset_s).collect());
        let mut chart = ChartBuilder::on(area)
            .margin(15)
            .x_label_area_size(50)
            .y_label_area_size(60)
            .caption(format!("β = {beta}°"), (FONT, 20))
            .build_cartesian_2d(
                (a0 - da / 2.0)..(a1 + da / 2.0),
                (o1 + d_o / 2.0)..(o0 - d_o / 2.0),
            )
            .pe()?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("human's bearing angle off the course, °")
            .y_desc("onset of the bearing, s")
            .label_style((FONT, 15))
            .axis_desc_style((FONT, 17))
            .draw()
            .pe()?;
        chart
            .draw_series(cells.iter().map(|c| {
                let share = c.adapt.max(c.keep).max(c.collide) as f64 / c.trials.max(1) as f64;
                let fill = colour(c.majority()).mix(0.35 + 0.65 * share);
                Rectangle::new(
                    [
                        (c.bear_deg - da / 2.0, c.onset_s - d_o / 2.0),
                        (c.bear_deg + da / 2.0, c.onset_s + d_o / 2.0),
                    ],
                    fill.filled(),
                )
            }))
            .pe()?;
        chart
            .draw_series(cells.iter().map(|c| {
                Rectangle::new(
                    [
                        (c.bear_deg - da / 2.0, c.onset_s - d_o / 2.0),
                        (c.bear_deg + da / 2.0, c.onset_s + d_o / 2.0),
                    ],
                    WHITE.stroke_width(1),
                )
            }))
            .pe()?;
        chart
            .draw_series(cells.iter().map(|c| {
                EmptyElement::at((c.bear_deg, c.onset_s))
                    + Text::new(
                        format!("{}/{}", c.adapt, c.trials),
                        (-12, -7),
                        (FONT, 13).into_font(),
                    )
            }))
            .pe()?;
    }
    root.present().pe()?;
    Ok(())
}
