//! Renders `config/excavator.dbc` from the tables in [`crate::spec`].
//!
//! The file in the repository is this function's output for
//! [`Addresses::DEFAULT`]; the test `tests/dbc.rs` fails when they differ,
//! and `cargo run -p can-io --example write_dbc` regenerates it.

use crate::addr::{Addresses, Node};
use crate::signal::SignalSpec;
use crate::spec::{Instance, INSTANCES};
use std::fmt::Write as _;

/// Formats a number the way a human would write it in a DBC: no exponent,
/// no float noise (`64000 * 0.00005` prints `3.2`).
pub fn num(x: f64) -> String {
    let s = format!("{x:.9}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".to_string()
    } else {
        s.to_string()
    }
}

fn receivers(inst: &Instance) -> String {
    let names: Vec<&str> = Node::ALL
        .iter()
        .filter(|n| inst.is_received_by(**n))
        .map(|n| n.dbc_name())
        .collect();
    if names.is_empty() {
        "Vector__XXX".to_string()
    } else {
        names.join(",")
    }
}

fn signal_line(out: &mut String, s: &SignalSpec, rx: &str) {
    let _ = writeln!(
        out,
        " SG_ {} : {}|{}@1{} ({},{}) [{}|{}] \"{}\" {}",
        s.name,
        s.start,
        s.len,
        if s.signed { '-' } else { '+' },
        num(s.factor),
        num(s.offset),
        num(s.min()),
        num(s.max()),
        s.unit,
        rx
    );
}

/// The DBC text for an address set.
pub fn render(addrs: &Addresses) -> String {
    let mut out = String::new();
    out.push_str("VERSION \"excavator-can 1\"\n\n");
    out.push_str("NS_ :\n\tCM_\n\tBA_DEF_\n\tBA_\n\tVAL_\n\tBA_DEF_DEF_\n\n");
    out.push_str("BS_:\n\n");
    let nodes: Vec<&str> = Node::ALL.iter().map(|n| n.dbc_name()).collect();
    let _ = writeln!(out, "BU_: {}\n", nodes.join(" "));
    for inst in &INSTANCES {
        let rx = receivers(inst);
        let _ = writeln!(
            out,
            "BO_ {} {}: {} {}",
            inst.id(addrs).as_raw() | 0x8000_0000,
            inst,
            crate::spec::DLC,
            inst.sender().dbc_name()
        );
        for s in inst.signals() {
            signal_line(&mut out, s, &rx);
        }
        out.push('\n');
    }
    out.push_str(
        "CM_ \"Excavator valve-controller bus. Generated from can-io/src/spec.rs by \
         `cargo run -p can-io --example write_dbc`; do not edit by hand. \
         29-bit J1939-layout IDs for the default addresses (runtime 0x10, ECUs 0x21..0x24). \
         E2E: byte 0 = CRC-8 SAE J1850 over data ID (little-endian) + bytes 1..7, \
         byte 1 bits 0..3 = alive counter.\";\n",
    );
    for inst in &INSTANCES {
        let id = inst.id(addrs).as_raw() | 0x8000_0000;
        let data_id = inst
            .data_id()
            .map(|d| format!(" E2E data ID 0x{d:04X}."))
            .unwrap_or_default();
        let _ = writeln!(out, "CM_ BO_ {id} \"{}.{data_id}\";", inst.kind.comment());
        for s in inst.signals() {
            let _ = writeln!(
                out,
                "CM_ SG_ {id} {} \"{}. Out of range on encode: {}.\";",
                s.name,
                s.comment,
                s.policy.as_str()
            );
        }
    }
    out.push_str("BA_DEF_ BO_ \"GenMsgCycleTime\" INT 0 65535;\n");
    out.push_str("BA_DEF_DEF_ \"GenMsgCycleTime\" 0;\n");
    for inst in &INSTANCES {
        let id = inst.id(addrs).as_raw() | 0x8000_0000;
        let _ = writeln!(
            out,
            "BA_ \"GenMsgCycleTime\" BO_ {id} {};",
            inst.kind.period_ms()
        );
    }
    for inst in &INSTANCES {
        let id = inst.id(addrs).as_raw() | 0x8000_0000;
        for s in inst.signals().iter().filter(|s| !s.choices.is_empty()) {
            let _ = write!(out, "VAL_ {id} {}", s.name);
            for (v, name) in s.choices.iter().rev() {
                let _ = write!(out, " {v} \"{name}\"");
            }
            out.push_str(" ;\n");
        }
    }
    out
}

/// The message/signal reference as Markdown (the table in can-io/README.md,
/// checked by `tests/dbc.rs`). One section per distinct signal table.
pub fn render_markdown(addrs: &Addresses) -> String {
    let mut out = String::new();
    let mut done: Vec<*const SignalSpec> = Vec::new();
    for inst in &INSTANCES {
        let table = inst.signals();
        if done.contains(&table.as_ptr()) {
            continue;
        }
        done.push(table.as_ptr());
        let same: Vec<&Instance> = INSTANCES
            .iter()
            .filter(|i| std::ptr::eq(i.signals().as_ptr(), table.as_ptr()) && i.kind == inst.kind)
            .collect();
        let j = inst.j1939(addrs);
        let _ = writeln!(
            out,
            "#### {} ({})\n",
            inst.kind.name(),
            same.iter()
                .map(|i| i.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
        let ids: Vec<String> = same
            .iter()
            .map(|i| {
                let d = i
                    .data_id()
                    .map(|d| format!(", data ID 0x{d:04X}"))
                    .unwrap_or_default();
                let rx: Vec<&str> = Node::ALL
                    .iter()
                    .filter(|n| i.is_received_by(**n))
                    .map(|n| n.dbc_name())
                    .collect();
                format!(
                    "`{:08X}` {i} ({} → {}{d})",
                    i.id(addrs).as_raw(),
                    i.sender().dbc_name(),
                    rx.join(", ")
                )
            })
            .collect();
        let _ =
            writeln!(
            out,
            "{}. Priority {}, PF 0x{:02X} ({}), period {}. IDs for the default addresses: {}.\n",
            inst.kind.comment(),
            j.priority,
            j.pf,
            if j.is_pdu1() { "PDU1, PS = destination" } else { "PDU2, PS = group extension" },
            match inst.kind.period_ms() {
                0 => "on event".to_string(),
                p => format!("{p} ms"),
            },
            ids.join("; ")
        );
        out.push_str(
            "| Signal | Bits | Factor | Offset | Unit | Range | Out of range | Description |\n",
        );
        out.push_str("|---|---|---|---|---|---|---|---|\n");
        for s in table {
            let choices = if s.choices.is_empty() {
                String::new()
            } else {
                format!(
                    " ({})",
                    s.choices
                        .iter()
                        .map(|(v, n)| format!("{v} {n}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            };
            let _ = writeln!(
                out,
                "| {} | {}\\|{}{} | {} | {} | {} | {} .. {} | {} | {}{} |",
                s.name,
                s.start,
                s.len,
                if s.signed { " s" } else { "" },
                num(s.factor),
                num(s.offset),
                if s.unit.is_empty() { "-" } else { s.unit },
                num(s.min()),
                num(s.max()),
                s.policy.as_str(),
                s.comment,
                choices
            );
        }
        out.push('\n');
    }
    out
}
