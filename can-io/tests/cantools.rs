//! Encodes every message at minimum, maximum and random values with can-io,
//! then decodes the frames with Python `cantools` and `config/excavator.dbc`
//! (tests/python/dbc_check.py) and compares every signal.
//!
//! Interpreter: `$EXCAVATOR_PYTHON`, default `<repo>/.venv/bin/python`
//! (created by `tools/setup`). Missing interpreter or cantools: skipped with
//! a message, or a failure when `EXCAVATOR_REQUIRE_PEERS=1`.

mod common;

use can_io::{encode, Addresses, INSTANCES};
use common::{samples, skip, Rng};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

const RANDOM_PER_MESSAGE: usize = 50;

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn python() -> Result<PathBuf, String> {
    let py = std::env::var_os("EXCAVATOR_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo_root().join(".venv/bin/python"));
    let out = Command::new(&py)
        .args(["-c", "import cantools; print(cantools.__version__)"])
        .output()
        .map_err(|e| {
            format!(
                "python interpreter {} not runnable ({e}); run tools/setup or set EXCAVATOR_PYTHON",
                py.display()
            )
        })?;
    if !out.status.success() {
        return Err(format!(
            "{} cannot import cantools; run tools/setup: {}",
            py.display(),
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    Ok(py)
}

#[test]
fn cantools_decodes_every_message_like_can_io() {
    let py = match python() {
        Ok(p) => p,
        Err(why) => return skip("cantools_decodes_every_message_like_can_io", &why),
    };
    let addrs = Addresses::DEFAULT;
    let mut rng = Rng(0xDBC);
    let mut text = String::new();
    let mut frames = 0;
    for inst in INSTANCES {
        for (msg, chosen) in samples(inst, RANDOM_PER_MESSAGE, &mut rng) {
            let frame = encode(&msg, &addrs).unwrap_or_else(|e| panic!("{inst}: {e}"));
            let values: Vec<String> = chosen
                .iter()
                .map(|(name, raw)| {
                    let s = inst.signals().iter().find(|s| s.name == *name).unwrap();
                    format!("{name}={}", s.phys_from_raw_f64(*raw))
                })
                .collect();
            let data: String = frame.data8().iter().map(|b| format!("{b:02x}")).collect();
            writeln!(
                text,
                "{inst} {:08x} {data} {}",
                frame.raw_id(),
                values.join(",")
            )
            .unwrap();
            frames += 1;
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("frames.txt");
    std::fs::write(&path, text).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/dbc_check.py");
    let dbc = repo_root().join("config/excavator.dbc");
    let out = Command::new(&py)
        .arg(&script)
        .arg(&dbc)
        .arg(&path)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}");
    assert!(
        out.status.success(),
        "dbc_check.py failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains(&format!("dbc_check: {frames} frames")),
        "script did not check all {frames} frames: {stdout}"
    );
}
