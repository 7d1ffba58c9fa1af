//! `CommandPayload`: an operator's command on `excavator/command`, the one
//! topic the onboard process subscribes to (`excavator command` publishes it).

use iceoryx2::prelude::ZeroCopySend;

/// `CommandPayload::command`: what the operator asks of the supervisor.
pub mod operator {
    /// A controlled stop, then hold (Ready or Active -> Hold).
    pub const STOP: u32 = 1;
    /// Leave Hold (Hold -> Ready), refused while a fault condition lasts.
    pub const RESUME: u32 = 2;
    /// Leave Fault, or EStop once released (-> Init, self test again).
    pub const RESET: u32 = 3;
    /// Names indexed by the command value (0 is not a command).
    pub const NAMES: [&str; 4] = ["none", "stop", "resume", "reset"];

    /// The value of a command's name.
    pub fn from_name(name: &str) -> Option<u32> {
        NAMES
            .iter()
            .position(|n| *n == name)
            .filter(|&i| i > 0)
            .map(|i| i as u32)
    }
}

/// One operator command; size 16 bytes, alignment 8.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("excavator::CommandPayload")]
pub struct CommandPayload {
    /// @0 u64: publisher's sequence number, +1 per sample.
    pub sequence: u64,
    /// @8 u32: the command, [`operator`].
    pub command: u32,
    /// @12 u32: process id of the sender (for the log).
    pub sender_pid: u32,
}

impl super::Topic for CommandPayload {
    // A command is for the process listening when it is sent: one that
    // starts later must not act on it.
    const HISTORY: usize = 0;

    fn service(names: &super::ServiceNames) -> &str {
        &names.command
    }
    fn sequence(&self) -> u64 {
        self.sequence
    }
}

const _: () = {
    use core::mem::{align_of, offset_of, size_of};
    assert!(size_of::<CommandPayload>() == 16);
    assert!(align_of::<CommandPayload>() == 8);
    assert!(offset_of!(CommandPayload, sequence) == 0);
    assert!(offset_of!(CommandPayload, command) == 8);
    assert!(offset_of!(CommandPayload, sender_pid) == 12);
};
