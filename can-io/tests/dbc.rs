//! `config/excavator.dbc` against the signal tables: parsed with the
//! `can-dbc` crate (an independent parser) and compared field by field, and
//! compared textually with the renderer's output so the file cannot be
//! hand-edited away from the code.

use can_dbc::{ByteOrder, Dbc, MessageId, NumericValue, ValueType};
use can_io::{Addresses, Node, INSTANCES};
use std::path::Path;

fn dbc_text() -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/excavator.dbc");
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn num(v: &NumericValue) -> f64 {
    match v {
        NumericValue::Uint(u) => *u as f64,
        NumericValue::Int(i) => *i as f64,
        NumericValue::Double(d) => *d,
    }
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0)
}

#[test]
fn dbc_file_is_the_rendered_table() {
    let rendered = can_io::dbc::render(&Addresses::DEFAULT);
    assert!(
        dbc_text() == rendered,
        "config/excavator.dbc differs from can-io's tables; regenerate with \
         `cargo run -p can-io --example write_dbc` and review the diff"
    );
}

#[test]
fn can_dbc_parses_the_file_and_it_matches_the_tables() {
    let text = dbc_text();
    let dbc = Dbc::try_from(text.as_str()).unwrap_or_else(|e| panic!("can-dbc: {e:?}"));
    let addrs = Addresses::DEFAULT;
    assert_eq!(dbc.messages.len(), INSTANCES.len(), "message count");
    let nodes: Vec<&str> = dbc.nodes.iter().map(|n| n.0.as_str()).collect();
    let expected_nodes: Vec<&str> = Node::ALL.iter().map(|n| n.dbc_name()).collect();
    assert_eq!(nodes, expected_nodes);
    for inst in INSTANCES {
        let id = MessageId::Extended(inst.id(&addrs).as_raw());
        let msg = dbc
            .messages
            .iter()
            .find(|m| m.id == id)
            .unwrap_or_else(|| panic!("{inst}: id {id:?} missing from the DBC"));
        assert_eq!(msg.name, inst.to_string());
        assert_eq!(msg.size, 8, "{inst}");
        assert_eq!(
            msg.transmitter.as_deref(),
            Some(inst.sender().dbc_name()),
            "{inst}"
        );
        assert_eq!(
            msg.signals.len(),
            inst.signals().len(),
            "{inst}: signal count"
        );
        let receivers: Vec<String> = Node::ALL
            .iter()
            .filter(|n| inst.is_received_by(**n))
            .map(|n| n.dbc_name().to_string())
            .collect();
        for s in inst.signals() {
            let d = msg
                .signals
                .iter()
                .find(|d| d.name == s.name)
                .unwrap_or_else(|| panic!("{inst}.{} missing", s.name));
            let what = format!("{inst}.{}", s.name);
            assert_eq!(d.start_bit, u64::from(s.start), "{what} start");
            assert_eq!(d.size, u64::from(s.len), "{what} size");
            assert_eq!(d.byte_order, ByteOrder::LittleEndian, "{what}");
            let vt = if s.signed {
                ValueType::Signed
            } else {
                ValueType::Unsigned
            };
            assert_eq!(d.value_type, vt, "{what} sign");
            assert!(
                close(d.factor, s.factor),
                "{what} factor {} vs {}",
                d.factor,
                s.factor
            );
            assert!(close(d.offset, s.offset), "{what} offset");
            assert!(
                close(num(&d.min), s.min()),
                "{what} min {:?} vs {}",
                d.min,
                s.min()
            );
            assert!(
                close(num(&d.max), s.max()),
                "{what} max {:?} vs {}",
                d.max,
                s.max()
            );
            assert_eq!(d.unit, s.unit, "{what} unit");
            assert_eq!(d.receivers, receivers, "{what} receivers");
            let comment = dbc.signal_comment(id, s.name).unwrap_or_default();
            assert!(
                comment.contains(s.policy.as_str()),
                "{what}: comment lacks the policy: {comment}"
            );
            let vals = dbc
                .value_descriptions_for_signal(id, s.name)
                .unwrap_or_default();
            let mut vals: Vec<(i64, &str)> = vals
                .iter()
                .map(|v| (v.id, v.description.as_str()))
                .collect();
            vals.sort();
            assert_eq!(vals, s.choices.to_vec(), "{what} VAL_");
        }
        if let Some(data_id) = inst.data_id() {
            let c = dbc.message_comment(id).unwrap_or_default();
            assert!(
                c.contains(&format!("E2E data ID 0x{data_id:04X}")),
                "{inst}: {c}"
            );
        }
    }
}
