//! The figures of `excavator plan` as SVG (plotters' SVG backend), after the
//! paper's: Fig. 4a bucket tip path over the terrain with keypoints and
//! headings (`path`), Fig. 4b cost and violations per iteration
//! (`history`), the joint torques, velocities and pump flow with their
//! limits (`dynamics`), Fig. 5 fixed vs variable time (`fig5`) and Fig. 6
//! soft vs hard soil (`fig6`).

use std::path::Path;

use planner_core::params::{joint::NAMES, NJ};
use planner_core::terrain::DefaultTerrain;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use super::plan::PlanResult;

type Chart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;
type Area<'b> = DrawingArea<SVGBackend<'b>, plotters::coord::Shift>;

fn e<T: std::fmt::Display>(x: T) -> String {
    x.to_string()
}

const SOIL: RGBColor = RGBColor(205, 170, 125);
const TERRAIN: RGBColor = RGBColor(140, 90, 40);
const KEYPOINT: RGBColor = RGBColor(240, 140, 0);
const WAYPOINT: RGBColor = RGBColor(0, 150, 60);
const SWEPT: RGBColor = RGBColor(90, 140, 230);
const GRAY: RGBColor = RGBColor(130, 130, 130);
const HARD: RGBColor = RGBColor(0, 140, 70);

/// `[lo, hi]` of the finite values, padded by 8 %.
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

/// Widens one of the ranges so that a metre is as long along r as along z
/// on a plotting area of `w` x `h` pixels.
fn equal_aspect(r: (f64, f64), z: (f64, f64), w: f64, h: f64) -> ((f64, f64), (f64, f64)) {
    let scale = ((r.1 - r.0) / w).max((z.1 - z.0) / h);
    let (rc, zc) = ((r.0 + r.1) / 2.0, (z.0 + z.1) / 2.0);
    (
        (rc - scale * w / 2.0, rc + scale * w / 2.0),
        (zc - scale * h / 2.0, zc + scale * h / 2.0),
    )
}

/// What a plan contributes to a scene.
struct Layer<'a> {
    plan: &'a PlanResult,
    color: RGBColor,
    label: String,
    /// Waypoint dots, swept area, initial path.
    detail: bool,
    /// Annotate each segment with its interval.
    intervals: bool,
    /// Mark the deepest waypoint with its depth.
    depth: bool,
}

/// The side view: terrain, dig zone, and the layers' tip paths, keypoints
/// and heading arrows, at equal scale in r and z.
fn scene(area: &Area<'_>, caption: &str, layers: &[Layer<'_>]) -> Result<(), String> {
    let (w, h) = area.dim_in_pixel();
    let pts = layers.iter().flat_map(|l| {
        let init = if l.detail {
            &l.plan.initial_tip[..]
        } else {
            &[]
        };
        l.plan
            .series
            .tip
            .iter()
            .chain(init)
            .chain(l.plan.marks.iter().map(|m| &m.tip))
    });
    let r = range(pts.clone().map(|p| p[0]));
    let z = range(pts.map(|p| p[1]).chain([0.0]));
    let (r, z) = equal_aspect(
        (r.0 - 0.3, r.1 + 0.3),
        (z.0 - 0.3, z.1 + 0.3),
        w as f64 - 90.0,
        h as f64 - 100.0,
    );
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(r.0..r.1, z.0..z.1)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc("r (m)")
        .y_desc("z (m)")
        .light_line_style(WHITE)
        .draw()
        .map_err(e)?;
    let first = layers.first().map(|l| l.plan);
    if let Some(p) = first {
        draw_terrain(&mut chart, p, r, z)?;
    }
    for l in layers {
        draw_layer(&mut chart, l, (r.1 - r.0).min(z.1 - z.0))?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(e)?;
    Ok(())
}

fn draw_terrain(
    chart: &mut Chart<'_, '_>,
    p: &PlanResult,
    r: (f64, f64),
    z: (f64, f64),
) -> Result<(), String> {
    let Ok(terrain) = DefaultTerrain::new(&p.terrain) else {
        return Ok(());
    };
    let n = 400;
    let surface: Vec<(f64, f64)> = (0..=n)
        .map(|i| {
            let x = r.0 + (r.1 - r.0) * i as f64 / n as f64;
            (x, terrain.height(x))
        })
        .collect();
    let mut soil = surface.clone();
    soil.push((r.1, z.0));
    soil.push((r.0, z.0));
    chart
        .draw_series(std::iter::once(Polygon::new(soil, SOIL.mix(0.35).filled())))
        .map_err(e)?;
    chart
        .draw_series(LineSeries::new(surface, TERRAIN.stroke_width(2)))
        .map_err(e)?
        .label("terrain")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], TERRAIN.stroke_width(2)));
    for zr in p.dig_zone {
        chart
            .draw_series(DashedLineSeries::new(
                vec![(zr, z.0), (zr, z.1)],
                6,
                5,
                GRAY.stroke_width(1),
            ))
            .map_err(e)?;
    }
    chart
        .draw_series(std::iter::once(Text::new(
            "dig zone",
            (p.dig_zone[0], z.1 - 0.04 * (z.1 - z.0)),
            ("sans-serif", 13).into_font().color(&GRAY),
        )))
        .map_err(e)?;
    Ok(())
}

fn arrow(from: [f64; 2], dir: [f64; 2], len: f64) -> Vec<Vec<(f64, f64)>> {
    let n = (dir[0] * dir[0] + dir[1] * dir[1]).sqrt().max(1e-12);
    let d = [dir[0] / n, dir[1] / n];
    let end = (from[0] + len * d[0], from[1] + len * d[1]);
    let head = |a: f64| {
        let (s, c) = a.sin_cos();
        let back = [-(c * d[0] - s * d[1]), -(s * d[0] + c * d[1])];
        (end.0 + 0.3 * len * back[0], end.1 + 0.3 * len * back[1])
    };
    vec![
        vec![(from[0], from[1]), end],
        vec![head(0.45), end, head(-0.45)],
    ]
}

fn draw_layer(chart: &mut Chart<'_, '_>, l: &Layer<'_>, span: f64) -> Result<(), String> {
    let p = l.plan;
    let color = l.color;
    if l.detail && p.marks.len() >= 5 {
        let abcd: Vec<(f64, f64)> = [0, 1, 2, 4]
            .iter()
            .map(|&i| (p.marks[i].tip[0], p.marks[i].tip[1]))
            .collect();
        chart
            .draw_series(std::iter::once(Polygon::new(abcd, SWEPT.mix(0.3).filled())))
            .map_err(e)?
            .label(format!(
                "swept area a-b-c-d (V = {:.3} m^3)",
                p.swept_volume
            ))
            .legend(|(x, y)| {
                Rectangle::new([(x, y - 5), (x + 18, y + 5)], SWEPT.mix(0.3).filled())
            });
        chart
            .draw_series(DashedLineSeries::new(
                p.initial_tip.iter().map(|t| (t[0], t[1])),
                6,
                4,
                GRAY.stroke_width(2),
            ))
            .map_err(e)?
            .label("initial tip path")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], GRAY.stroke_width(2)));
    }
    chart
        .draw_series(LineSeries::new(
            p.series.tip.iter().map(|t| (t[0], t[1])),
            color.stroke_width(2),
        ))
        .map_err(e)?
        .label(l.label.clone())
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
    if l.detail {
        chart
            .draw_series(
                p.series
                    .tip
                    .iter()
                    .map(|t| Circle::new((t[0], t[1]), 2, WAYPOINT.filled())),
            )
            .map_err(e)?
            .label("waypoints")
            .legend(|(x, y)| Circle::new((x + 9, y), 2, WAYPOINT.filled()));
    }
    if l.depth {
        let terrain = DefaultTerrain::new(&p.terrain).ok();
        let deepest = terrain.as_ref().and_then(|t| {
            let depth = |q: &[f64; 2]| t.height(q[0]) - q[1];
            p.series
                .tip
                .iter()
                .max_by(|a, b| depth(a).total_cmp(&depth(b)))
                .map(|q| (t, q))
        });
        if let Some((terrain, deep)) = deepest {
            let top = terrain.height(deep[0]);
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(deep[0], top), (deep[0], deep[1])],
                    4,
                    3,
                    color.stroke_width(2),
                ))
                .map_err(e)?;
            chart
                .draw_series(std::iter::once(
                    EmptyElement::at((deep[0], deep[1]))
                        + TriangleMarker::new((0, 0), 6, color.filled())
                        + Text::new(
                            format!("{:.3} m", top - deep[1]),
                            (6, 6),
                            ("sans-serif", 14).into_font().color(&color),
                        ),
                ))
                .map_err(e)?;
        }
    }
    let len = 0.12 * span;
    for (i, m) in p.marks.iter().enumerate() {
        chart
            .draw_series(
                arrow(m.tip, m.heading, len)
                    .into_iter()
                    .map(|seg| PathElement::new(seg, RED.stroke_width(2))),
            )
            .map_err(e)?;
        chart
            .draw_series([
                Circle::new((m.tip[0], m.tip[1]), 6, KEYPOINT.filled()),
                Circle::new((m.tip[0], m.tip[1]), 6, color.stroke_width(1)),
            ])
            .map_err(e)?;
        chart
            .draw_series(std::iter::once(
                EmptyElement::at((m.tip[0], m.tip[1]))
                    + Text::new(format!("k{i}"), (8, -18), ("sans-serif", 14).into_font()),
            ))
            .map_err(e)?;
        if l.intervals && i + 1 < p.marks.len() {
            let n = &p.marks[i + 1];
            let mid = ((m.tip[0] + n.tip[0]) / 2.0, (m.tip[1] + n.tip[1]) / 2.0);
            chart
                .draw_series(std::iter::once(
                    EmptyElement::at(mid)
                        + Text::new(
                            format!("T{} = {:.2} s", i + 1, n.time - m.time),
                            (6, 4),
                            ("sans-serif", 13).into_font().color(&color),
                        ),
                ))
                .map_err(e)?;
        }
    }
    // Legend entries for the keypoint and heading marks (drawn once).
    if l.detail {
        chart
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
            .map_err(e)?
            .label("keypoints k0..k6")
            .legend(|(x, y)| Circle::new((x + 9, y), 5, KEYPOINT.filled()));
        chart
            .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())
            .map_err(e)?
            .label("heading d_h")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RED.stroke_width(2)));
    }
    Ok(())
}

fn title(p: &PlanResult) -> String {
    format!(
        "{} - {} mode, pump flow {}: {}, J = {:.4e} N^2 m^2 s, {:.2} s, {}",
        p.scenario,
        match p.options.mode {
            planner_core::trajectory::InterpolationMode::Paper => "paper",
            planner_core::trajectory::InterpolationMode::Smooth => "smooth",
        },
        if p.options.pump_flow { "on" } else { "off" },
        p.outcome.status,
        p.outcome.torque_cost,
        p.total_time(),
        if p.feasible() {
            "feasible"
        } else {
            "NOT feasible"
        },
    )
}

fn finish(root: &Area<'_>, path: &Path) -> Result<(), String> {
    root.present()
        .map_err(|x| format!("{}: {x}", path.display()))
}

/// Fig. 4a: the bucket tip path over the terrain.
pub fn path(p: &PlanResult, out: &Path) -> Result<(), String> {
    let root = SVGBackend::new(out, (1200, 800)).into_drawing_area();
    root.fill(&WHITE).map_err(e)?;
    scene(
        &root,
        &title(p),
        &[Layer {
            plan: p,
            color: BLUE,
            label: format!("planned tip path (max depth {:.3} m)", p.max_depth),
            detail: true,
            intervals: false,
            depth: false,
        }],
    )
    .map_err(|x| format!("{}: {x}", out.display()))?;
    finish(&root, out)
}

/// Fig. 4b: torque cost and the largest violation of every family that was
/// ever violated, per SQP iteration.
pub fn history(p: &PlanResult, out: &Path) -> Result<(), String> {
    let inner = || -> Result<(), String> {
        let root = SVGBackend::new(out, (1100, 900)).into_drawing_area();
        root.fill(&WHITE).map_err(e)?;
        let root = root.titled(&title(p), ("sans-serif", 18)).map_err(e)?;
        let (top, bottom) = root.split_vertically(380);
        let h = &p.history;
        let n = h.len().max(1) as f64;
        let x = -0.5..(n - 0.5);
        let (lo, hi) = range(h.iter().map(|r| r.cost));
        let mut c = ChartBuilder::on(&top)
            .caption("torque cost J per iteration", ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(80)
            .build_cartesian_2d(x.clone(), lo..hi)
            .map_err(e)?;
        c.configure_mesh()
            .x_desc("iteration")
            .y_desc("J (N^2 m^2 s)")
            .y_label_formatter(&|v| format!("{v:.3e}"))
            .draw()
            .map_err(e)?;
        c.draw_series(LineSeries::new(
            h.iter().enumerate().map(|(i, r)| (i as f64, r.cost)),
            BLUE.stroke_width(2),
        ))
        .map_err(e)?
        .label("J")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLUE.stroke_width(2)));
        c.draw_series(h.iter().enumerate().map(|(i, r)| {
            let style = if r.accepted {
                BLUE.filled()
            } else {
                RED.stroke_width(2)
            };
            Circle::new((i as f64, r.cost), 4, style)
        }))
        .map_err(e)?
        .label("step accepted (filled) / rejected (red)")
        .legend(|(x, y)| Circle::new((x + 9, y), 4, BLUE.filled()));
        c.configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(e)?;

        let floor = 1e-9;
        let families: Vec<usize> = (0..planner_core::constraints::N_FAMILIES)
            .filter(|&f| h.iter().any(|r| r.max_violation[f] > floor))
            .collect();
        let vmax = h
            .iter()
            .flat_map(|r| r.max_violation.iter().copied())
            .filter(|v| v.is_finite())
            .fold(floor * 10.0, f64::max);
        let mut c = ChartBuilder::on(&bottom)
            .caption(
                "largest violation per family (family units; below 1e-9 drawn at 1e-9)",
                ("sans-serif", 16),
            )
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(80)
            .build_cartesian_2d(x, (floor..vmax * 3.0).log_scale())
            .map_err(e)?;
        c.configure_mesh()
            .x_desc("iteration")
            .y_desc("max violation")
            .y_label_formatter(&|v| format!("{v:.0e}"))
            .draw()
            .map_err(e)?;
        for (k, &f) in families.iter().enumerate() {
            let fam = planner_core::constraints::Family::ALL[f];
            let color = Palette99::pick(k).to_rgba();
            c.draw_series(LineSeries::new(
                h.iter()
                    .enumerate()
                    .map(|(i, r)| (i as f64, r.max_violation[f].max(floor))),
                color.stroke_width(2),
            ))
            .map_err(e)?
            .label(format!("{} ({})", fam.name(), fam.unit()))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
        }
        if !families.is_empty() {
            c.configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()
                .map_err(e)?;
        }
        finish(&root, out)
    };
    inner().map_err(|x| format!("{}: {x}", out.display()))
}

fn limit_lines(
    c: &mut Chart<'_, '_>,
    t_end: f64,
    limits: &[f64],
    color: RGBColor,
) -> Result<(), String> {
    for &l in limits {
        c.draw_series(DashedLineSeries::new(
            vec![(0.0, l), (t_end, l)],
            8,
            5,
            color.stroke_width(1),
        ))
        .map_err(e)?;
    }
    Ok(())
}

fn keypoint_lines(c: &mut Chart<'_, '_>, p: &PlanResult, y: (f64, f64)) -> Result<(), String> {
    for m in &p.marks {
        c.draw_series(LineSeries::new(
            vec![(m.time, y.0), (m.time, y.1)],
            GRAY.mix(0.5).stroke_width(1),
        ))
        .map_err(e)?;
    }
    Ok(())
}

/// Joint torques and velocities (one row per joint) and the pump flow over
/// time, with their limits dashed and the keypoint times as thin lines.
pub fn dynamics(p: &PlanResult, out: &Path) -> Result<(), String> {
    let inner = || -> Result<(), String> {
        let root = SVGBackend::new(out, (1400, 1400)).into_drawing_area();
        root.fill(&WHITE).map_err(e)?;
        let root = root.titled(&title(p), ("sans-serif", 18)).map_err(e)?;
        let (upper, lower) = root.split_vertically(1080);
        let cells = upper.split_evenly((NJ, 2));
        let s = &p.series;
        let t_end = s.time.last().copied().unwrap_or(1.0).max(1e-3);
        for j in 0..NJ {
            for col in 0..2 {
                let (what, unit, data, limit): (&str, &str, Vec<(f64, f64)>, f64) = if col == 0 {
                    (
                        "torque",
                        "kN m",
                        s.time
                            .iter()
                            .zip(&s.tau)
                            .filter_map(|(t, tau)| tau.map(|tau| (*t, tau[j] / 1e3)))
                            .collect(),
                        p.limits[j].torque_max / 1e3,
                    )
                } else {
                    (
                        "velocity",
                        "rad/s",
                        s.time.iter().zip(&s.qd).map(|(t, v)| (*t, v[j])).collect(),
                        p.limits[j].velocity_max,
                    )
                };
                let y = range(data.iter().map(|d| d.1).chain([limit, -limit]));
                let mut c = ChartBuilder::on(&cells[2 * j + col])
                    .caption(format!("{} {what}", NAMES[j]), ("sans-serif", 15))
                    .margin(8)
                    .x_label_area_size(36)
                    .y_label_area_size(60)
                    .build_cartesian_2d(0.0..t_end, y.0..y.1)
                    .map_err(e)?;
                c.configure_mesh()
                    .x_desc("t (s)")
                    .y_desc(unit)
                    .light_line_style(WHITE)
                    .draw()
                    .map_err(e)?;
                keypoint_lines(&mut c, p, y)?;
                limit_lines(&mut c, t_end, &[limit, -limit], RED)?;
                c.draw_series(LineSeries::new(data, BLUE.stroke_width(2)))
                    .map_err(e)?;
            }
        }
        let flow: Vec<(f64, f64)> = s
            .time
            .iter()
            .zip(&s.pump)
            .map(|(t, f)| (*t, f * 1e3))
            .collect();
        let lim = p.pump_flow_max * 1e3;
        let y = range(flow.iter().map(|d| d.1).chain([0.0, lim]));
        let mut c = ChartBuilder::on(&lower)
            .caption(
                format!(
                    "pump flow (limit {:.1} l/s, {})",
                    lim,
                    if p.options.pump_flow {
                        "imposed"
                    } else {
                        "not imposed"
                    }
                ),
                ("sans-serif", 15),
            )
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..t_end, y.0..y.1)
            .map_err(e)?;
        c.configure_mesh()
            .x_desc("t (s)")
            .y_desc("l/s")
            .light_line_style(WHITE)
            .draw()
            .map_err(e)?;
        keypoint_lines(&mut c, p, y)?;
        limit_lines(&mut c, t_end, &[lim], RED)?;
        c.draw_series(LineSeries::new(flow, BLUE.stroke_width(2)))
            .map_err(e)?;
        finish(&root, out)
    };
    inner().map_err(|x| format!("{}: {x}", out.display()))
}

fn torque_norm(p: &PlanResult) -> Vec<(f64, f64)> {
    p.series
        .time
        .iter()
        .zip(&p.series.tau)
        .filter_map(|(t, tau)| {
            tau.map(|tau| (*t, tau.iter().map(|x| x * x).sum::<f64>().sqrt() / 1e3))
        })
        .collect()
}

/// Fig. 5 (Exp II): tip paths of the fixed-time and the variable-time plan
/// (intervals annotated on the latter) and their torque norms over time.
pub fn fig5(fixed: &PlanResult, variable: &PlanResult, out: &Path) -> Result<(), String> {
    let inner = || -> Result<(), String> {
        let root = SVGBackend::new(out, (1700, 750)).into_drawing_area();
        root.fill(&WHITE).map_err(e)?;
        let root = root
            .titled(
                &format!(
                    "Exp II: fixed time (J = {:.4e}, {:.2} s) vs variable time (J = {:.4e}, {:.2} s), N^2 m^2 s",
                    fixed.outcome.torque_cost,
                    fixed.total_time(),
                    variable.outcome.torque_cost,
                    variable.total_time()
                ),
                ("sans-serif", 18),
            )
            .map_err(e)?;
        let (left, right) = root.split_horizontally(850);
        scene(
            &left,
            "(a) bucket tip paths",
            &[
                Layer {
                    plan: fixed,
                    color: BLUE,
                    label: format!("fixed time ({})", fixed.scenario),
                    detail: false,
                    intervals: false,
                    depth: false,
                },
                Layer {
                    plan: variable,
                    color: MAGENTA,
                    label: format!("variable time ({})", variable.scenario),
                    detail: false,
                    intervals: true,
                    depth: false,
                },
            ],
        )?;
        let a = torque_norm(fixed);
        let b = torque_norm(variable);
        let t_end = fixed.total_time().max(variable.total_time()).max(1e-3);
        let y = range(a.iter().chain(&b).map(|d| d.1).chain([0.0]));
        let mut c = ChartBuilder::on(&right)
            .caption("(b) joint torque norm |tau| over time", ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..t_end * 1.02, y.0..y.1 * 1.1)
            .map_err(e)?;
        c.configure_mesh()
            .x_desc("t (s)")
            .y_desc("|tau| (kN m)")
            .light_line_style(WHITE)
            .draw()
            .map_err(e)?;
        let y_top = y.1 * 1.1;
        for (i, m) in variable.marks.iter().enumerate() {
            c.draw_series(DashedLineSeries::new(
                vec![(m.time, y.0), (m.time, y_top)],
                5,
                4,
                MAGENTA.mix(0.6).stroke_width(1),
            ))
            .map_err(e)?;
            if let Some(n) = variable.marks.get(i + 1) {
                c.draw_series(std::iter::once(Text::new(
                    format!("T{}={:.2}", i + 1, n.time - m.time),
                    (m.time + 0.05, y_top - 0.04 * (y_top - y.0)),
                    ("sans-serif", 12).into_font().color(&MAGENTA),
                )))
                .map_err(e)?;
            }
        }
        c.draw_series(LineSeries::new(a, BLUE.stroke_width(2)))
            .map_err(e)?
            .label("fixed time")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLUE.stroke_width(2)));
        c.draw_series(LineSeries::new(b, MAGENTA.stroke_width(2)))
            .map_err(e)?
            .label("variable time (keypoint times dashed)")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], MAGENTA.stroke_width(2)));
        c.configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(e)?;
        finish(&root, out)
    };
    inner().map_err(|x| format!("{}: {x}", out.display()))
}

/// Fig. 6 (Exp III): soft- and hard-soil tip paths over the terrain.
pub fn fig6(soft: &PlanResult, hard: &PlanResult, out: &Path) -> Result<(), String> {
    let inner = || -> Result<(), String> {
        let root = SVGBackend::new(out, (1200, 800)).into_drawing_area();
        root.fill(&WHITE).map_err(e)?;
        scene(
            &root,
            &format!(
                "Exp III: soft soil (max depth {:.3} m, J = {:.3e}) vs hard soil (max depth {:.3} m, J = {:.3e})",
                soft.max_depth, soft.outcome.torque_cost, hard.max_depth, hard.outcome.torque_cost
            ),
            &[
                Layer {
                    plan: soft,
                    color: BLUE,
                    label: format!("soft soil ({}), max depth {:.3} m", soft.scenario, soft.max_depth),
                    detail: false,
                    intervals: false,
                    depth: true,
                },
                Layer {
                    plan: hard,
                    color: HARD,
                    label: format!("hard soil ({}), max depth {:.3} m", hard.scenario, hard.max_depth),
                    detail: false,
                    intervals: false,
                    depth: true,
                },
            ],
        )?;
        finish(&root, out)
    };
    inner().map_err(|x| format!("{}: {x}", out.display()))
}
