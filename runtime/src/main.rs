//! `excavator`: the onboard process of the autonomous excavator.
//!
//! Subcommands live in [`cli`]; each is a thin shell over planner-core and
//! the config loader. Start with `excavator --help`.

#[cfg(test)]
mod alloc_count;
mod clearance;
mod cli;
mod cycle;
mod evaluate;
mod figures;
mod ipc;
mod log;
mod onboard;
mod plan_payload;
mod planner;
mod planner_guard;
mod plant_thread;
mod stop_flag;
mod stream;
mod supervisor;
mod transfer;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    match cli::run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
