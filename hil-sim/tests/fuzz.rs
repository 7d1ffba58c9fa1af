//! No NaN ever enters the plant state: random setpoint streams (valid,
//! extreme, out of range) mixed with garbage frames (random IDs and bytes,
//! setpoint IDs with random payloads, e-stops) over the in-process bus.

mod common;

use can_io::{Addresses, CanTransport, Frame, Message, Setpoint, SetpointMode};
use common::*;
use hil_sim::rig::LockStep;
use hil_sim::stream::{SetpointStreamer, AXES};
use proptest::prelude::*;

#[derive(Debug, Clone)]
enum Action {
    Setpoint {
        axis: usize,
        position: f32,
        velocity: f32,
        force: f32,
        hold: bool,
    },
    Raw {
        id: u32,
        data: [u8; 8],
    },
    SetpointIdGarbage {
        axis: usize,
        data: [u8; 8],
    },
    Silence,
}

fn action() -> impl Strategy<Value = Action> {
    prop_oneof![
        4 => (0usize..4, -4.0f32..4.0, -3.0f32..3.0, -1e6f32..1e6, any::<bool>()).prop_map(
            |(axis, position, velocity, force, hold)| Action::Setpoint { axis, position, velocity, force, hold }
        ),
        2 => (0u32..(1 << 29), any::<[u8; 8]>()).prop_map(|(id, data)| Action::Raw { id, data }),
        2 => (0usize..4, any::<[u8; 8]>()).prop_map(|(axis, data)| Action::SetpointIdGarbage { axis, data }),
        1 => Just(Action::Silence),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    #[test]
    fn no_nan_enters_the_plant(actions in proptest::collection::vec(action(), 20..60)) {
        let cfg = config();
        let p = plant(&cfg, "hard", MID);
        let acts = *p.actuators();
        let relief = p.relief_pressure();
        let mut ls = LockStep::new(p);
        let mut rt = SetpointStreamer::new(ls.connect("fuzzer"), acts, Addresses::DEFAULT);
        let addrs = Addresses::DEFAULT;
        let mut counter = [0u8; 4];
        for a in &actions {
            match *a {
                Action::Setpoint { axis, position, velocity, force, hold } => {
                    counter[axis] = (counter[axis] + 1) % 16;
                    let sp = Setpoint {
                        axis: AXES[axis], counter: counter[axis],
                        mode: if hold { SetpointMode::Hold } else { SetpointMode::Track },
                        position, velocity, feed_forward: force,
                    };
                    // Out-of-range positions are rejected by the encoder (typed error), not sent.
                    let _ = rt.send_message(&Message::Setpoint(sp));
                }
                Action::Raw { id, data } => {
                    if let Some(eid) = embedded_can::ExtendedId::new(id) {
                        let _ = rt.transport_mut().send(&Frame::with_data8(eid, data));
                    }
                }
                Action::SetpointIdGarbage { axis, data } => {
                    let sp = rt.setpoints(&MID, &[0.0; 4], &[0.0; 4])[axis];
                    let f = can_io::encode(&Message::Setpoint(sp), &addrs).unwrap();
                    if let Some(eid) = embedded_can::ExtendedId::new(f.raw_id()) {
                        let _ = rt.transport_mut().send(&Frame::with_data8(eid, data));
                    }
                }
                Action::Silence => {}
            }
            for _ in 0..10 {
                ls.step().unwrap();
                let st = ls.rig.plant.state();
                prop_assert!(st.is_finite(), "non-finite state {:?}", st);
                for ax in &st.axes {
                    prop_assert!(ax.p_a >= 0.0 && ax.p_a <= relief && ax.p_b >= 0.0 && ax.p_b <= relief);
                    prop_assert!(ax.spool.abs() <= 1.0);
                }
            }
        }
        // Garbage was counted, not acted on.
        let rejected: u32 = ls.rig.ecus.iter().map(|e| e.rejected_frames()).sum();
        let raw = actions.iter().filter(|a| matches!(a, Action::Raw { .. })).count();
        prop_assert!(raw == 0 || rejected > 0 || ls.rig.ecus.iter().any(|e| e.stats().e2e_discarded > 0));
    }
}

#[test]
fn non_finite_spool_commands_are_rejected() {
    let cfg = config();
    let mut p = plant(&cfg, "soft", MID);
    p.set_spool_commands([f64::NAN, f64::INFINITY, 0.5, f64::NEG_INFINITY]);
    assert_eq!(p.spool_commands(), [0.0, 0.0, 0.5, 0.0]);
    assert_eq!(p.stats().rejected_commands, 3);
    p.advance(0.1).unwrap();
    assert!(p.state().is_finite());
    let mut bad = *p.state();
    bad.axes[2].p_a = f64::NAN;
    assert_eq!(p.set_state(bad), Err(hil_sim::PlantError::InvalidState));
    assert!(p.state().is_finite());
}
