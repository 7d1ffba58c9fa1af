//! Helpers shared by the integration tests in `tests/tests/`.
pub mod alloc;
pub mod plan;

use std::path::PathBuf;
use std::process::Command;

/// The repository root.
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .canonicalize()
        .expect("repository root")
}

/// Whether a missing peer (Python, a PyPI package) must fail the test
/// (`EXCAVATOR_REQUIRE_PEERS=1`, set by CI) instead of skipping it.
pub fn peers_required() -> bool {
    std::env::var("EXCAVATOR_REQUIRE_PEERS").is_ok_and(|v| v == "1")
}

/// The Python interpreter with the peer packages: `$EXCAVATOR_PYTHON`, else
/// the repository's `.venv` (made by `tools/setup`).
pub fn python() -> PathBuf {
    std::env::var_os("EXCAVATOR_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo_root().join(".venv/bin/python"))
}

/// Checks that `python()` can import `modules`. Returns false (after
/// printing why) when the peer is missing and peers are not required;
/// panics when they are.
pub fn peer_available(modules: &[&str]) -> bool {
    let py = python();
    let probe = format!("import {}", modules.join(", "));
    let ok = Command::new(&py)
        .args(["-c", &probe])
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    if !ok {
        let msg = format!(
            "peer missing: `{} -c '{probe}'` failed; run tools/setup (or set EXCAVATOR_PYTHON)",
            py.display()
        );
        if peers_required() {
            panic!("{msg} (EXCAVATOR_REQUIRE_PEERS=1)");
        }
        eprintln!("SKIPPED: {msg}");
    }
    ok
}

/// A scratch directory under `target/` for files the tests write.
pub fn scratch_dir(name: &str) -> PathBuf {
    let dir = repo_root().join("target").join("test-scratch").join(name);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}
