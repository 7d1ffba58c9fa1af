//! `excavator monitor`: subscribes to `excavator/plan`, `excavator/state`
//! and `excavator/status` and shows the live state in the terminal,
//! redrawn in place. It flags sequence numbers that never arrived (lost:
//! a gap the subscriber buffer did not hold, or a publisher restart) and
//! stale data (no new sample for longer than `--stale-ms`).

use std::io::Write;
use std::time::{Duration, Instant};

use clap::Args;
use excavator_config::Config;
use serde_json::json;

use crate::ipc::{
    e2e, plan_status, supervisor, Ipc, PlanPayload, ServiceNames, StatePayload, StatusPayload,
    Subscriber, Topic, E2E_STREAMS,
};

/// `excavator monitor` arguments.
#[derive(Debug, Args)]
pub struct MonitorArgs {
    /// Service-name prefix (default: the names in runtime.toml).
    #[arg(long)]
    prefix: Option<String>,
    /// Screen refresh period, ms.
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(10..=10_000))]
    refresh_ms: u64,
    /// State or status older than this is flagged STALE, ms.
    #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u64).range(1..=600_000))]
    stale_ms: u64,
    /// Stop after this many refreshes, at least 1 (default: until Ctrl-C).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    count: Option<u64>,
    /// Print one JSON summary at the end instead of the live screen.
    #[arg(long)]
    json: bool,
}

/// What one topic's subscriber has seen.
struct Track<T: Topic> {
    sub: Subscriber<T>,
    last: Option<T>,
    at: Option<Instant>,
}

impl<T: Topic> Track<T> {
    fn new(sub: Subscriber<T>) -> Self {
        Self {
            sub,
            last: None,
            at: None,
        }
    }

    fn poll(&mut self) -> Result<(), String> {
        if let Some(s) = self.sub.receive().map_err(|e| e.to_string())? {
            self.last = Some(*s);
            self.at = Some(Instant::now());
        }
        Ok(())
    }

    fn age(&self) -> Option<Duration> {
        self.at.map(|t| t.elapsed())
    }

    fn flags(&self, stale: Duration) -> String {
        let mut f = Vec::new();
        match self.age() {
            None => f.push("NO DATA".to_string()),
            Some(a) if a > stale => f.push(format!("STALE {:.1} s", a.as_secs_f64())),
            _ => {}
        }
        if self.sub.lost() > 0 {
            f.push(format!("MISSING {} seq", self.sub.lost()));
        }
        if self.sub.rewinds() > 0 {
            f.push(format!("REWOUND {}", self.sub.rewinds()));
        }
        if f.is_empty() {
            "ok".into()
        } else {
            f.join(", ")
        }
    }

    fn summary(&self, stale: Duration) -> serde_json::Value {
        json!({
            "received": self.sub.received(),
            "last_sequence": self.last.map(|s| s.sequence()),
            "missing": self.sub.lost(),
            "rewinds": self.sub.rewinds(),
            "stale": self.age().is_none_or(|a| a > stale),
        })
    }
}

fn status_name(s: u8) -> &'static str {
    match s {
        plan_status::SOLVED => "solved",
        plan_status::MAX_ITERATIONS => "max iterations",
        plan_status::TIME_LIMIT => "time limit",
        plan_status::INFEASIBLE => "infeasible",
        plan_status::NUMERICAL_ERROR => "numerical error",
        _ => "not solved",
    }
}

fn fmt4(v: &[f64; 4], scale: f64, prec: usize) -> String {
    v.iter()
        .map(|x| format!("{:>9.prec$}", x * scale))
        .collect::<Vec<_>>()
        .join(" ")
}

/// `feedback_age_us` as the screen shows it, ms; `never` before every
/// axis has reported (the payload's `u64::MAX`), not an 18-digit age.
fn fmt_age_ms(age_us: u64) -> String {
    if age_us == StatePayload::FEEDBACK_AGE_NEVER {
        format!("{:>6}", "never")
    } else {
        format!("{:>6.1}", age_us as f64 * 1e-3)
    }
}

fn screen(
    plan: &Track<PlanPayload>,
    state: &Track<StatePayload>,
    status: &Track<StatusPayload>,
    stale: Duration,
    names: &ServiceNames,
) -> String {
    let mut o = String::new();
    o.push_str("excavator monitor  (Ctrl-C to quit)\n\n");
    o.push_str(&format!("{:<20} [{}]\n", names.state, state.flags(stale)));
    if let Some(s) = &state.last {
        let sup = supervisor::NAMES
            .get(s.supervisor_state as usize)
            .copied()
            .unwrap_or("?");
        o.push_str(&format!(
            "  seq {:>8}  t {:>9.3} s  supervisor {:<6}  feedback age {} ms  tracking {:>7.1} mm\n",
            s.sequence,
            s.time_s,
            sup.to_uppercase(),
            fmt_age_ms(s.feedback_age_us),
            s.tracking_error * 1e3
        ));
        o.push_str("                      swing      boom     stick    bucket\n");
        o.push_str(&format!(
            "  setpoint q (rad) {}\n",
            fmt4(&s.setpoint_q, 1.0, 4)
        ));
        o.push_str(&format!(
            "  feedback q (rad) {}\n",
            fmt4(&s.feedback_q, 1.0, 4)
        ));
        o.push_str(&format!(
            "  setpoint qd      {}\n",
            fmt4(&s.setpoint_qd, 1.0, 4)
        ));
        o.push_str(&format!(
            "  torque (kN m)    {}\n",
            fmt4(&s.setpoint_tau, 1e-3, 1)
        ));
    }
    o.push_str(&format!(
        "\n{:<20} [{}]\n",
        names.plan,
        plan.flags(Duration::MAX)
    ));
    if let Some(p) = &plan.last {
        o.push_str(&format!(
            "  seq {:>4}  cycle {:>3}  {}  feasible {}  cost {:.4e}  T {:.2} s  V {:.3} m^3  {} it  {:.1} ms\n",
            p.sequence,
            p.cycle,
            status_name(p.status),
            if p.feasible == 1 { "yes" } else { "NO" },
            p.torque_cost,
            p.total_time,
            p.swept_volume,
            p.iterations,
            p.solve_time_us as f64 * 1e-3
        ));
    }
    o.push_str(&format!(
        "\n{:<20} [{}]\n",
        names.status,
        status.flags(stale)
    ));
    if let Some(s) = &status.last {
        o.push_str(&format!(
            "  plans cold {} (last {:.1} ms, max {:.1})  warm {} (last {:.1} ms, mean {:.1}, max {:.1})  retried {} (last {:.1} ms, max {:.1})\n",
            s.cold_plans,
            s.cold_plan_time_us[0] as f64 * 1e-3,
            s.cold_plan_time_us[2] as f64 * 1e-3,
            s.warm_plans,
            s.warm_plan_time_us[0] as f64 * 1e-3,
            s.warm_plan_time_us[1] as f64 * 1e-3,
            s.warm_plan_time_us[2] as f64 * 1e-3,
            s.retried_plans,
            s.retried_plan_time_us[0] as f64 * 1e-3,
            s.retried_plan_time_us[2] as f64 * 1e-3,
        ));
        o.push_str(&format!(
            "  periods {}  deadline misses {}  period error p50 {:.0} us  p99 {:.0} us  max {:.0} us\n",
            s.periods, s.deadline_misses, s.period_error_p50_us, s.period_error_p99_us, s.period_error_max_us
        ));
        let errors: u64 = (0..E2E_STREAMS)
            .map(|r| s.e2e[r][e2e::CRC_ERROR] + s.e2e[r][e2e::REPEATED] + s.e2e[r][e2e::TIMEOUT])
            .sum();
        let ok: u64 = (0..E2E_STREAMS).map(|r| s.e2e[r][e2e::OK]).sum();
        o.push_str(&format!(
            "  E2E ok {ok}  errors {errors} (crc + repeated + timeout)\n"
        ));
        o.push_str("  jitter histogram (bin i: [2^(i-1), 2^i) us):");
        for c in s.jitter_histogram {
            o.push_str(&format!(" {c}"));
        }
        o.push('\n');
    }
    o
}

/// Runs `monitor`.
pub fn run(config: &Config, a: MonitorArgs) -> Result<(), String> {
    let names = match &a.prefix {
        Some(p) => ServiceNames::with_prefix(p),
        None => {
            let rt = config.runtime().map_err(|e| e.to_string())?;
            crate::onboard::service_names(&rt)
        }
    };
    let ipc = Ipc::with_names(names.clone()).map_err(|e| e.to_string())?;
    let mut plan = Track::new(ipc.plan_subscriber().map_err(|e| e.to_string())?);
    let mut state = Track::new(ipc.state_subscriber().map_err(|e| e.to_string())?);
    let mut status = Track::new(ipc.status_subscriber().map_err(|e| e.to_string())?);
    let stale = Duration::from_millis(a.stale_ms);
    let refresh = Duration::from_millis(a.refresh_ms);
    let mut n = 0u64;
    let mut out = std::io::stdout().lock();
    loop {
        plan.poll()?;
        state.poll()?;
        status.poll()?;
        if !a.json {
            // Home the cursor and clear: the screen is redrawn in place.
            let text = screen(&plan, &state, &status, stale, &names);
            if write!(out, "\x1b[H\x1b[2J{text}")
                .and_then(|_| out.flush())
                .is_err()
            {
                return Ok(()); // closed pipe
            }
        }
        n += 1;
        if a.count.is_some_and(|c| n >= c) {
            break;
        }
        if !ipc.wait(refresh) {
            break; // Ctrl-C
        }
    }
    if a.json {
        drop(out);
        let v = json!({
            "plan": plan.summary(Duration::MAX),
            "state": state.summary(stale),
            "status": status.summary(stale),
            "last_state": state.last.map(|s| json!({
                "sequence": s.sequence,
                "time_s": s.time_s,
                "supervisor": supervisor::NAMES.get(s.supervisor_state as usize).copied().unwrap_or("?"),
            })),
            "last_plan": plan.last.map(|p| json!({
                "sequence": p.sequence, "cycle": p.cycle, "feasible": p.feasible == 1,
                "torque_cost": p.torque_cost,
            })),
        });
        super::print_json(&v)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(flatten)]
        monitor: super::MonitorArgs,
    }

    #[test]
    fn a_count_of_zero_refreshes_is_refused() {
        let parse = |count: &str| Cli::try_parse_from(["monitor", "--count", count]);
        assert!(parse("0").is_err());
        assert_eq!(parse("1").expect("1 refresh").monitor.count, Some(1));
    }

    #[test]
    fn a_feedback_age_of_never_reads_never() {
        assert_eq!(super::fmt_age_ms(u64::MAX), " never");
        assert_eq!(super::fmt_age_ms(12_345), "  12.3");
        assert_eq!(super::fmt_age_ms(0), "   0.0");
    }
}
