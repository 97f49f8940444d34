//! The pitchfork of the opinion dynamics (the paper's Fig. 4a/4b): equilibria over attention,
//! stable and unstable branches.

use super::{register_font, OrPlotError, PlotError, FONT, HUMAN, ROBOT};
use onav_nav::bifurcation::{critical_attention, equilibria};
use plotters::prelude::*;
use plotters::style::full_palette::GREY;
use std::path::Path;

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
