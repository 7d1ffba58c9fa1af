//! `excavator command stop|resume|reset`: an operator's command to a running
//! `excavator run`, over iceoryx2 (`excavator/command`). It reads the
//! supervisor's state from `excavator/state` before and after, and says
//! whether the supervisor acted on the command or refused it.

use std::time::{Duration, Instant};

use clap::{Args, ValueEnum};
use excavator_config::Config;

use crate::ipc::{operator, supervisor, CommandPayload, Ipc};

/// What the operator asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum OperatorCommand {
    /// A controlled stop, then hold.
    Stop,
    /// Leave Hold (refused while a fault condition lasts).
    Resume,
    /// Leave Fault, or an emergency stop once it is released; the supervisor self-tests again.
    Reset,
}

impl OperatorCommand {
    fn value(self) -> u32 {
        match self {
            OperatorCommand::Stop => operator::STOP,
            OperatorCommand::Resume => operator::RESUME,
            OperatorCommand::Reset => operator::RESET,
        }
    }

    /// Whether the supervisor in state `s` is where the command leads, or
    /// past it: nothing to send.
    fn nothing_to_do(self, s: u8) -> bool {
        match self {
            OperatorCommand::Stop => s >= supervisor::HOLD,
            OperatorCommand::Resume | OperatorCommand::Reset => {
                s == supervisor::READY || s == supervisor::ACTIVE
            }
        }
    }

    /// Whether the supervisor, in state `s` after the command, did what was asked.
    fn done_in(self, s: u8) -> bool {
        match self {
            OperatorCommand::Stop => s == supervisor::HOLD,
            OperatorCommand::Resume => s == supervisor::READY || s == supervisor::ACTIVE,
            OperatorCommand::Reset => s <= supervisor::ACTIVE,
        }
    }
}

/// `excavator command` arguments.
#[derive(Debug, Args)]
pub struct CommandArgs {
    /// The command.
    #[arg(value_enum)]
    command: OperatorCommand,
    /// Use `<prefix>/state|command` instead of runtime.toml's names.
    #[arg(long)]
    ipc_prefix: Option<String>,
    /// How long to wait for the runtime's state and then for the supervisor to act, ms.
    #[arg(long, default_value_t = 3000, value_parser = clap::value_parser!(u64).range(1..=600_000))]
    timeout_ms: u64,
}

fn state_name(s: u8) -> &'static str {
    supervisor::NAMES
        .get(usize::from(s))
        .copied()
        .unwrap_or("unknown")
}

/// Runs `command`.
pub fn run(config: &Config, a: CommandArgs) -> Result<(), String> {
    let mut rt = config.runtime().map_err(|e| e.to_string())?;
    super::run::apply_prefix(&mut rt, a.ipc_prefix.as_deref());
    let names = crate::onboard::service_names(&rt);
    let ipc = Ipc::with_names(names.clone()).map_err(|e| e.to_string())?;
    let states = ipc.state_subscriber().map_err(|e| e.to_string())?;
    let timeout = Duration::from_millis(a.timeout_ms);
    let until = Instant::now() + timeout;
    // The supervisor refuses every command during its self test (nothing
    // moves then): a command waits for the test to end.
    let mut seen = None;
    let before = loop {
        if let Some(s) = states
            .receive_timeout(Duration::from_millis(50))
            .map_err(|e| e.to_string())?
        {
            seen = Some(s.supervisor_state);
            if s.supervisor_state != supervisor::INIT {
                break s.supervisor_state;
            }
        }
        if Instant::now() > until {
            return Err(match seen {
                Some(s) => format!(
                    "supervisor still {} after {} ms: no {} sent",
                    state_name(s),
                    a.timeout_ms,
                    operator::NAMES[a.command.value() as usize]
                ),
                None => format!(
                    "no runtime publishes on {} (waited {} ms): nothing to command",
                    names.state, a.timeout_ms
                ),
            });
        }
    };
    let name = operator::NAMES[a.command.value() as usize];
    if a.command.nothing_to_do(before) {
        println!(
            "supervisor {}: nothing to {name}, not sent",
            state_name(before)
        );
        return Ok(());
    }
    let commands = ipc.command_publisher().map_err(|e| e.to_string())?;
    let delivered = commands
        .publish(&CommandPayload {
            sequence: 1,
            command: a.command.value(),
            sender_pid: std::process::id(),
        })
        .map_err(|e| e.to_string())?;
    if delivered == 0 {
        return Err(format!(
            "no runtime listens on {}: {name} not delivered",
            names.command
        ));
    }
    let until = Instant::now() + timeout;
    let mut now = before;
    while Instant::now() < until {
        if let Some(s) = states
            .receive_timeout(Duration::from_millis(50))
            .map_err(|e| e.to_string())?
        {
            now = s.supervisor_state;
            if a.command.done_in(now) {
                println!(
                    "supervisor {} -> {} ({name})",
                    state_name(before),
                    state_name(now)
                );
                return Ok(());
            }
        }
    }
    Err(format!(
        "supervisor still {} {} ms after {name}: refused (a fault condition is active, the \
         emergency stop is not released, or {name} does not apply in {}; the runtime's log says which)",
        state_name(now),
        a.timeout_ms,
        state_name(now)
    ))
}
