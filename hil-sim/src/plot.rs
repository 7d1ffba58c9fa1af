//! The paper's Fig. 7 for a tracking run: planned vs simulated joint angles
//! (left column) and torques (right column) over time, one row per joint,
//! as SVG (plotters' SVG backend).

use std::path::Path;

use planner_core::params::{joint::NAMES, NJ};
use plotters::prelude::*;

use crate::tracking::TrackingReport;

type Series = Vec<(f64, f64)>;

fn range(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = v.fold((f64::MAX, f64::MIN), |(lo, hi), x| {
        if x.is_finite() {
            (lo.min(x), hi.max(x))
        } else {
            (lo, hi)
        }
    });
    if lo > hi {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.08).max(1e-3 * hi.abs().max(1.0));
    (lo - pad, hi + pad)
}

/// Writes the figure to `path`; `title` heads it.
pub fn fig7(report: &TrackingReport, path: &Path, title: &str) -> Result<(), String> {
    let err = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    let root = SVGBackend::new(path, (1400, 1500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let root = root
        .titled(title, ("sans-serif", 22))
        .map_err(|e| err(&e))?;
    let cells = root.split_evenly((NJ, 2));
    let t_end = report.samples.last().map(|s| s.t).unwrap_or(1.0).max(1e-3);
    for j in 0..NJ {
        for col in 0..2 {
            let area = &cells[2 * j + col];
            let (name, unit, plan, sim): (&str, &str, Series, Series) = if col == 0 {
                (
                    "angle",
                    "rad",
                    report.samples.iter().map(|s| (s.t, s.q_plan[j])).collect(),
                    report.samples.iter().map(|s| (s.t, s.q_plant[j])).collect(),
                )
            } else {
                (
                    "torque",
                    "kN m",
                    report
                        .samples
                        .iter()
                        .map(|s| (s.t, s.tau_plan[j] / 1e3))
                        .collect(),
                    report
                        .samples
                        .iter()
                        .map(|s| (s.t, s.tau_plant[j] / 1e3))
                        .collect(),
                )
            };
            let (lo, hi) = range(plan.iter().chain(sim.iter()).map(|p| p.1));
            let mut chart = ChartBuilder::on(area)
                .caption(format!("{} {name}", NAMES[j]), ("sans-serif", 16))
                .margin(8)
                .x_label_area_size(30)
                .y_label_area_size(60)
                .build_cartesian_2d(0.0..t_end, lo..hi)
                .map_err(|e| err(&e))?;
            chart
                .configure_mesh()
                .x_desc("t (s)")
                .y_desc(unit)
                .light_line_style(WHITE)
                .draw()
                .map_err(|e| err(&e))?;
            chart
                .draw_series(LineSeries::new(plan, BLUE.stroke_width(2)))
                .map_err(|e| err(&e))?
                .label("planned")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLUE));
            chart
                .draw_series(LineSeries::new(sim, RED.stroke_width(1)))
                .map_err(|e| err(&e))?
                .label("simulated")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RED));
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(|e| err(&e))?;
        }
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}
