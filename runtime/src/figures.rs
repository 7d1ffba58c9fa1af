//! The demo's SVG figures: the terrain before and after every cycle with
//! the planned and the executed (plant) bucket-tip paths, and per cycle the
//! paper's Fig. 7 (planned vs plant joint angles and torques, hil-sim's
//! plot).

use std::path::Path;

use planner_core::kinematics::{forward_kinematics, plane_coordinates, tip_position};
use planner_core::model::{Data, Model};
use planner_core::terrain::DefaultTerrain;
use plotters::prelude::*;

use crate::evaluate::DigTracking;
use crate::planner::CyclePlan;

/// One cycle's curves for the terrain figure.
#[derive(Debug, Clone)]
pub struct CycleCurves {
    /// Cycle.
    pub cycle: u32,
    /// The ground the cycle's motion ran over ([`crate::cycle::CycleRecord::ground`]),
    /// (r, z): for a fallback the ground as it was then, not the older one
    /// its plan was made on.
    pub terrain: Vec<(f64, f64)>,
    /// Planned tip path, (r, z).
    pub planned: Vec<(f64, f64)>,
    /// Plant tip path during the dig, (r, z).
    pub executed: Vec<(f64, f64)>,
}

impl CycleCurves {
    /// Cycle `cycle`'s curves: `plan`'s tip path (sampled at 401 instants)
    /// over `ground`, and the plant's tip during the dig from `tracking`.
    pub fn of(
        cycle: u32,
        plan: &CyclePlan,
        ground: &DefaultTerrain,
        tracking: &DigTracking,
        model: &Model,
        data: &mut Data,
    ) -> Self {
        Self {
            cycle,
            terrain: ground.points().iter().map(|p| (p[0], p[1])).collect(),
            planned: planned_path(plan, model, data),
            executed: tracking
                .report
                .samples
                .iter()
                .map(|s| (s.tip_plant[0], s.tip_plant[1]))
                .collect(),
        }
    }
}

/// `plan`'s bucket-tip path, (r, z); empty when its trajectory cannot be built.
fn planned_path(plan: &CyclePlan, model: &Model, data: &mut Data) -> Vec<(f64, f64)> {
    let Ok(traj) = plan.trajectory() else {
        return Vec::new();
    };
    let total = traj.total_time();
    (0..=400)
        .filter_map(|i| {
            let (q, _, _) = traj.sample(total * i as f64 / 400.0).ok()?;
            forward_kinematics(model, data, &q).ok()?;
            let [r, z] = plane_coordinates(&tip_position(data));
            Some((r, z))
        })
        .collect()
}

fn bounds(curves: &[CycleCurves], last_terrain: &[(f64, f64)]) -> (f64, f64, f64, f64) {
    let pts = curves
        .iter()
        .flat_map(|c| c.planned.iter().chain(c.executed.iter()))
        .chain(last_terrain.iter())
        .filter(|p| p.0.is_finite() && p.1.is_finite());
    let (mut r0, mut r1, mut z0, mut z1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in pts {
        r0 = r0.min(p.0);
        r1 = r1.max(p.0);
        z0 = z0.min(p.1);
        z1 = z1.max(p.1);
    }
    if r0 > r1 {
        return (0.0, 10.0, -2.0, 2.0);
    }
    (r0 - 0.5, r1 + 0.5, z0 - 0.3, z1 + 0.3)
}

/// Terrain profiles and tip paths of every cycle in one plot.
pub fn terrain_figure(
    path: &Path,
    curves: &[CycleCurves],
    final_terrain: &[(f64, f64)],
) -> Result<(), String> {
    let err = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    let root = SVGBackend::new(path, (1200, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (r0, r1, z0, z1) = bounds(curves, final_terrain);
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Dig cycles: terrain (thin), planned tip path (solid), plant tip path (dashed)",
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(r0..r1, z0..z1)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc("r (m)")
        .y_desc("z (m)")
        .draw()
        .map_err(|e| err(&e))?;
    let clip = |v: &[(f64, f64)]| -> Vec<(f64, f64)> {
        v.iter().map(|&(r, z)| (r.clamp(r0, r1), z)).collect()
    };
    for (i, c) in curves.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        chart
            .draw_series(LineSeries::new(clip(&c.terrain), color.stroke_width(1)))
            .map_err(|e| err(&e))?;
        chart
            .draw_series(LineSeries::new(c.planned.clone(), color.stroke_width(2)))
            .map_err(|e| err(&e))?
            .label(format!("cycle {}", c.cycle))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
        chart
            .draw_series(DashedLineSeries::new(
                c.executed.clone(),
                6,
                4,
                color.stroke_width(1),
            ))
            .map_err(|e| err(&e))?;
    }
    chart
        .draw_series(LineSeries::new(clip(final_terrain), BLACK.stroke_width(2)))
        .map_err(|e| err(&e))?
        .label("terrain after the last cycle")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK.stroke_width(2)));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}
