//! The CasADi + IPOPT peer (tools/peers/ipopt_plan.py) states the same NLP:
//! its cost and every constraint family at the scenarios' initial
//! trajectories match `excavator check`, and its own NLP rows judge every
//! family violated exactly where the checker does on 12 probe plans per
//! scenario (`--selfcheck`, ~20 s with a release binary). The IPOPT solves
//! themselves take minutes and are run by hand (README).
use std::process::Command;

#[test]
fn ipopt_peer_states_the_same_nlp() {
    if !excavator_tests::peer_available(&["casadi", "numpy"]) {
        return;
    }
    let root = excavator_tests::repo_root();
    let out = Command::new(excavator_tests::python())
        .arg(root.join("tools/peers/ipopt_plan.py"))
        .args(["--selfcheck", "--scenario", "all"])
        .env("EXCAVATOR_BIN", env!("CARGO_BIN_EXE_excavator"))
        .current_dir(&root)
        .output()
        .expect("python runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "selfcheck failed:\n{stdout}\n{stderr}"
    );
    println!("{stdout}");
}
