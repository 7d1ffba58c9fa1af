//! `excavator demo`: the main job in one process. The onboard runtime
//! (streaming thread, supervisor, SQP replanning loop) and the hil-sim
//! plant with its four valve ECUs on the in-process bus dig N cycles on the
//! reference machine, the terrain lowered after each; a progress line while
//! it runs, then one table row per cycle and SVG figures in a folder.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use excavator_config::Config;
use planner_core::model::{Data, Model};
use planner_core::params::SoilSmoothing;
use planner_core::soil::bucket_soil;
use serde_json::{json, Value};

use super::run::{cycle_rows, inproc_session, plan_time_us, stream_json, Recording};
use crate::cycle::CycleRecord;
use crate::evaluate::{cycle_tracking, executed_plan, DigTracking};
use crate::figures::{terrain_figure, CycleCurves};
use crate::planner::{Alternative, CyclePlan};

/// `excavator demo` arguments.
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Dig cycles.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..=100))]
    cycles: u32,
    /// Write the per-cycle results as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Record the whole bus in candump format to this file.
    #[arg(long)]
    can_log: Option<PathBuf>,
    /// Folder for the SVG figures.
    #[arg(long, default_value = "target/demo")]
    out: PathBuf,
    /// Also publish on iceoryx2 (for `excavator monitor`).
    #[arg(long)]
    ipc: bool,
    /// With --ipc: `<prefix>/plan|state|status` instead of runtime.toml's names.
    #[arg(long)]
    ipc_prefix: Option<String>,
}

struct Progress {
    start: Instant,
    tty: bool,
}

impl Progress {
    fn show(&self, s: &str) {
        let t = self.start.elapsed().as_secs_f64();
        if self.tty {
            eprint!("\r\x1b[K[{t:6.1} s] {s}");
        } else {
            eprintln!("[{t:6.1} s] {s}");
        }
    }

    fn done(&self) {
        if self.tty {
            eprintln!();
        }
    }
}

fn fmt_opt(v: Option<f64>, scale: f64, prec: usize) -> String {
    v.map_or("-".into(), |x| format!("{:.prec$}", x * scale))
}

/// Runs `demo`.
pub fn run(config: &Config, a: DemoArgs) -> Result<(), String> {
    let mut rt = config.runtime().map_err(|e| e.to_string())?;
    super::run::apply_prefix(&mut rt, a.ipc_prefix.as_deref());
    let scenario = config
        .scenario(&rt.planner.scenario)
        .map_err(|e| format!("runtime.toml planner.scenario: {e}"))?;
    std::fs::create_dir_all(&a.out).map_err(|e| format!("--out {}: {e}", a.out.display()))?;
    let report = super::JsonReport::create_if(a.json.as_deref(), "--json")?;
    let progress = Progress {
        start: Instant::now(),
        tty: std::io::stderr().is_terminal(),
    };
    let total = a.cycles;
    let mut show = |s: &str| progress.show(&format!("{s}  ({total} cycles)"));
    let (session, plant, can_lines) = inproc_session(
        config,
        &rt,
        &scenario,
        a.cycles,
        a.ipc,
        Recording {
            can_log: a.can_log.as_deref(),
            plant_samples: true,
        },
        &mut show,
        None,
    )?;
    progress.done();

    let model = Model::new(&config.machine).map_err(|e| format!("{e:?}"))?;
    let (soil, elements) = bucket_soil(
        &config.machine,
        scenario.params.soil,
        SoilSmoothing::default(),
    )
    .map_err(|e| e.to_string())?;
    let mut data = Data::new(&model);
    let records = &session.cycles.cycles;
    let loop_rows = cycle_rows(&session);
    let mut rows: Vec<Value> = Vec::new();
    let mut curves = Vec::new();
    let mut digs = 0usize;
    println!(
        "\n{:>5} {:>5} {:<16} {:>8} {:>9} {:>5} {:>11} {:>9} {:>9} {:>9} {:>27} {:>6} {:>6}",
        "cycle",
        "warm",
        "status",
        "feasible",
        "plan ms",
        "iter",
        "J (N2m2s)",
        "swept m3",
        "dug m3",
        "tip mm",
        "torque NRMS sw/bo/st/bu",
        "misses",
        "events"
    );
    for (i, c) in records.iter().enumerate() {
        let p = c.plan.as_ref();
        let run_plan = executed_plan(records, i);
        // Judged against the ground the motion ran over (a fallback's is
        // the current one, not its plan's), as its feed-forward was.
        let tracking: Option<DigTracking> = cycle_tracking(
            records,
            i,
            session.start_ns,
            &plant.samples,
            &model,
            &soil,
            &elements,
        );
        let volume = if c.dig.is_some() {
            digs += 1;
            plant.cycles.get(digs - 1).map(|r| r.volume)
        } else {
            None
        };
        if let (Some(plan), Some(ground), Some(tr)) = (run_plan, &c.ground, &tracking) {
            let fig = a.out.join(format!("cycle{}_fig7.svg", c.cycle));
            hil_sim::plot::fig7(
                &tr.report,
                &fig,
                &format!(
                    "Cycle {}: planned vs plant joint angles and torques",
                    c.cycle
                ),
            )?;
            curves.push(CycleCurves::of(
                c.cycle, plan, ground, tr, &model, &mut data,
            ));
        }
        println!(
            "{:>5} {:>5} {:<16} {:>8} {:>9} {:>5} {:>11} {:>9} {:>9} {:>9} {:>27} {:>6} {:>6}",
            c.cycle,
            p.map_or("-".into(), |p| p.warm.to_string()),
            p.map_or(
                c.failure
                    .as_ref()
                    .map_or("failed".into(), |f| f.message.clone()),
                |p| p.status.to_string()
            ),
            p.map_or("-".into(), |p| p.feasible.to_string()),
            fmt_opt(plan_time_us(c).map(|t| t as f64), 1e-3, 1),
            p.map_or("-".into(), |p| p.iterations.to_string()),
            p.map_or("-".into(), |p| format!("{:.4e}", p.torque_cost)),
            fmt_opt(p.map(|p| p.swept_volume), 1.0, 3),
            fmt_opt(volume, 1.0, 3),
            fmt_opt(tracking.as_ref().map(|t| t.tip_rms), 1e3, 1),
            tracking.as_ref().map_or("-".into(), |t| {
                t.torque_nrms
                    .iter()
                    .map(|x| format!("{x:.2}"))
                    .collect::<Vec<_>>()
                    .join("/")
            }),
            c.dig.map_or("-".into(), |d| d.deadline_misses.to_string()),
            c.events.len(),
        );
        for line in p
            .and_then(comparison_line)
            .into_iter()
            .chain(cycle_notes(c))
        {
            println!("{:>5} {line}", "");
        }
        // The loop's row (as `run` prints it) and what the plant measured.
        let mut row = loop_rows[i].clone();
        if let Value::Object(fields) = &mut row {
            fields.extend([
                (
                    "executed_plan_of_cycle".into(),
                    json!(run_plan.map(|p| p.cycle)),
                ),
                (
                    "solve_time_ms".into(),
                    json!(p.map(|p| p.solve_time_us as f64 * 1e-3)),
                ),
                ("volume_dug_m3".into(), json!(volume)),
                (
                    "tracking_rms_m".into(),
                    json!(tracking.as_ref().map(|t| t.tip_rms)),
                ),
                (
                    "tracking_max_m".into(),
                    json!(tracking.as_ref().map(|t| t.tip_max)),
                ),
                (
                    "torque_nrms".into(),
                    json!(tracking.as_ref().map(|t| t.torque_nrms.to_vec())),
                ),
            ]);
        }
        rows.push(row);
    }
    let final_terrain: Vec<(f64, f64)> = session
        .cycles
        .terrain
        .points()
        .iter()
        .map(|p| (p[0], p[1]))
        .collect();
    let terrain_svg = a.out.join("terrain.svg");
    terrain_figure(&terrain_svg, &curves, &final_terrain)?;
    let s = &session.stream;
    println!(
        "\nstreaming: {} periods, {} deadline misses, period error p50 {:.0} us p99 {:.0} us max {:.0} us; setpoint write p50 {:.0} us; final state {}",
        s.periods, s.deadline_misses, s.period_error_us[0], s.period_error_us[1], s.period_error_us[2],
        s.write_latency_us[0], s.final_state.name()
    );
    println!(
        "plant: {} ticks, {} late; figures in {} (terrain.svg, cycle<k>_fig7.svg){}",
        plant.ticks,
        plant.late_ticks,
        a.out.display(),
        can_lines.map_or(String::new(), |n| format!("; {n} CAN frames logged"))
    );
    if let Some(why) = &session.cycles.stopped {
        println!("stopped early: {why}");
    }
    let doc = json!({
        "scenario": scenario.name,
        "rate_hz": rt.stream.rate_hz,
        "cycles": rows,
        "final_terrain_m": session.cycles.terrain.points().to_vec(),
        "stream": stream_json(&session),
        "plant": {"ticks": plant.ticks, "late_ticks": plant.late_ticks, "max_pressure_pa": plant.max_pressure, "relief_steps": plant.relief_steps},
        "stopped": session.cycles.stopped,
        "figures": a.out.display().to_string(),
        "can_log_frames": can_lines,
    });
    if let Some(r) = report {
        r.write(&doc)?;
    }
    match &session.cycles.stopped {
        Some(why) => Err(format!("demo stopped early: {why}")),
        None => Ok(()),
    }
}

/// Lines on how a cycle's planning went where the row alone would
/// mislead: a cold retry (the row shows the retry, with both attempts'
/// time) and a fallback (the row shows the plan that did not run).
fn cycle_notes(c: &CycleRecord) -> Vec<String> {
    let mut lines = Vec::new();
    if let Some(why) = &c.retry {
        lines.push(format!("cold retry after the {why}"));
    }
    if let Some(k) = c.fallback {
        lines.push(format!("ran the plan of cycle {k} again"));
    }
    lines
}

/// One line on a compared replan: both plans' costs and which one runs.
fn comparison_line(p: &CyclePlan) -> Option<String> {
    let kind = |warm: bool| if warm { "warm replan" } else { "cold plan" };
    Some(match p.alternative.as_ref()? {
        Alternative::Planned(o) => format!(
            "compared: {} J {:.4e} (runs) against {} J {:.4e} ({})",
            kind(p.warm),
            p.torque_cost,
            kind(o.warm),
            o.torque_cost,
            if o.valid() { "valid" } else { "not valid" }
        ),
        Alternative::Failed(f) => format!("compared: no cold plan ({})", f.message),
    })
}

#[cfg(test)]
mod tests {
    use super::{cycle_notes, CycleRecord};

    fn record(retry: Option<&str>, fallback: Option<u32>) -> CycleRecord {
        CycleRecord {
            cycle: 4,
            plan: None,
            fallback,
            rejected: None,
            failure: None,
            retry: retry.map(String::from),
            motion: None,
            ground: None,
            dig: None,
            area_dug: 0.0,
            events: Vec::new(),
        }
    }

    #[test]
    fn a_retried_cycle_that_fell_back_says_both() {
        let c = record(Some("warm start iteration_limit (feasible false)"), Some(3));
        assert_eq!(
            cycle_notes(&c),
            [
                "cold retry after the warm start iteration_limit (feasible false)",
                "ran the plan of cycle 3 again"
            ]
        );
        assert!(cycle_notes(&record(None, None)).is_empty());
    }
}
