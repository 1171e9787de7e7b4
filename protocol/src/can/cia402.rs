//! The CiA 402 drive state machine ("power drive system" FSA) as data and functions.
//!
//! Both sides use it: the master ([`next_controlword_to_enable`], [`Command`]) and a drive
//! ([`apply_controlword`], [`State::statusword_bits`]).

/// The statusword (0x6041), bit by bit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Statusword(pub u16);

impl Statusword {
    pub const READY_TO_SWITCH_ON: u16 = 1 << 0;
    pub const SWITCHED_ON: u16 = 1 << 1;
    pub const OPERATION_ENABLED: u16 = 1 << 2;
    pub const FAULT: u16 = 1 << 3;
    pub const VOLTAGE_ENABLED: u16 = 1 << 4;
    /// Active low: 0 means a quick stop is active.
    pub const QUICK_STOP: u16 = 1 << 5;
    pub const SWITCH_ON_DISABLED: u16 = 1 << 6;
    pub const WARNING: u16 = 1 << 7;
    pub const REMOTE: u16 = 1 << 9;
    pub const TARGET_REACHED: u16 = 1 << 10;
    pub const INTERNAL_LIMIT: u16 = 1 << 11;

    /// The state the statusword reports, or `None` for a bit pattern CiA 402 does not define.
    pub fn state(self) -> Option<State> {
        State::from_statusword(self.0)
    }
    pub fn fault(self) -> bool {
        self.0 & Self::FAULT != 0
    }
    pub fn warning(self) -> bool {
        self.0 & Self::WARNING != 0
    }
    pub fn target_reached(self) -> bool {
        self.0 & Self::TARGET_REACHED != 0
    }
}

/// The controlword (0x6040), bit by bit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Controlword(pub u16);

impl Controlword {
    pub const SWITCH_ON: u16 = 1 << 0;
    pub const ENABLE_VOLTAGE: u16 = 1 << 1;
    /// Active low: 0 requests a quick stop.
    pub const QUICK_STOP: u16 = 1 << 2;
    pub const ENABLE_OPERATION: u16 = 1 << 3;
    pub const FAULT_RESET: u16 = 1 << 7;
    pub const HALT: u16 = 1 << 8;

    pub fn fault_reset(self) -> bool {
        self.0 & Self::FAULT_RESET != 0
    }
    pub fn halt(self) -> bool {
        self.0 & Self::HALT != 0
    }
    /// The device control command this word encodes (CiA 402 Table "device control commands";
    /// bits marked "x" there are ignored; the table covers every word). Fault reset (bit 7) is an
    /// edge, see [`apply_controlword`].
    pub fn command(self) -> Command {
        let c = self.0;
        if c & 0x0002 == 0 {
            Command::DisableVoltage // xxxx xx0x
        } else if c & 0x0006 == 0x0002 {
            Command::QuickStop // xxxx x01x
        } else if c & 0x0007 == 0x0006 {
            Command::Shutdown // xxxx x110
        } else if c & 0x0008 == 0 {
            Command::SwitchOn // xxxx 0111 (also "disable operation")
        } else {
            Command::EnableOperation // xxxx 1111
        }
    }
}

/// CiA 402 drive states.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum State {
    NotReadyToSwitchOn,
    SwitchOnDisabled,
    ReadyToSwitchOn,
    SwitchedOn,
    OperationEnabled,
    QuickStopActive,
    FaultReactionActive,
    Fault,
}

impl State {
    pub const ALL: [State; 8] = [
        State::NotReadyToSwitchOn,
        State::SwitchOnDisabled,
        State::ReadyToSwitchOn,
        State::SwitchedOn,
        State::OperationEnabled,
        State::QuickStopActive,
        State::FaultReactionActive,
        State::Fault,
    ];

    /// Decode the state from a statusword (masks 0x4F / 0x6F as in CiA 402).
    pub fn from_statusword(sw: u16) -> Option<State> {
        match sw & 0x4F {
            0x00 => return Some(State::NotReadyToSwitchOn),
            0x40 => return Some(State::SwitchOnDisabled),
            0x0F => return Some(State::FaultReactionActive),
            0x08 => return Some(State::Fault),
            _ => {}
        }
        match sw & 0x6F {
            0x21 => Some(State::ReadyToSwitchOn),
            0x23 => Some(State::SwitchedOn),
            0x27 => Some(State::OperationEnabled),
            0x07 => Some(State::QuickStopActive),
            _ => None,
        }
    }

    /// The state bits of the statusword a drive reports in this state (bits 0-3, 5, 6; the
    /// voltage-enabled bit 4 is added by the drive when its power stage has voltage).
    pub const fn statusword_bits(self) -> u16 {
        match self {
            State::NotReadyToSwitchOn => 0x00,
            State::SwitchOnDisabled => 0x40,
            State::ReadyToSwitchOn => 0x21,
            State::SwitchedOn => 0x23,
            State::OperationEnabled => 0x27,
            State::QuickStopActive => 0x07,
            State::FaultReactionActive => 0x0F,
            State::Fault => 0x08,
        }
    }

    /// Whether the drive's power stage follows a set-point (only in operation enabled).
    pub const fn is_enabled(self) -> bool {
        matches!(self, State::OperationEnabled)
    }

    pub const fn name(self) -> &'static str {
        match self {
            State::NotReadyToSwitchOn => "not ready to switch on",
            State::SwitchOnDisabled => "switch on disabled",
            State::ReadyToSwitchOn => "ready to switch on",
            State::SwitchedOn => "switched on",
            State::OperationEnabled => "operation enabled",
            State::QuickStopActive => "quick stop active",
            State::FaultReactionActive => "fault reaction active",
            State::Fault => "fault",
        }
    }
}

/// Device control commands (CiA 402).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Command {
    /// 0x0006
    Shutdown,
    /// 0x0007
    SwitchOn,
    /// 0x000F (also "switch on + enable operation" from ready to switch on)
    EnableOperation,
    /// 0x0007 from operation enabled
    DisableOperation,
    /// 0x0000
    DisableVoltage,
    /// 0x0002
    QuickStop,
    /// 0x0080: the rising edge of bit 7 resets a fault; send a word with bit 7 clear first.
    FaultReset,
}

impl Command {
    pub const fn controlword(self) -> Controlword {
        Controlword(match self {
            Command::Shutdown => 0x0006,
            Command::SwitchOn | Command::DisableOperation => 0x0007,
            Command::EnableOperation => 0x000F,
            Command::DisableVoltage => 0x0000,
            Command::QuickStop => 0x0002,
            Command::FaultReset => 0x0080,
        })
    }
}

/// What a quick stop does after the drive has stopped (0x605A quick stop option code, CiA 402):
/// codes 0-4 end in switch on disabled, 5-8 stay in quick stop active (from where enable
/// operation resumes).
pub fn quick_stop_ends_disabled(option_code: i16) -> bool {
    !(5..=8).contains(&option_code)
}

/// The drive side: the state after a controlword `cw` arrives in `state`, with `prev` the
/// controlword before it (for the fault-reset edge) and `quick_stop_option` 0x605A (transition 16,
/// quick stop active to operation enabled, exists only for option codes 5-8). Automatic transitions (0, 1, 13, 14 and the
/// end of a quick stop, 12) are the drive's, not the controlword's: see [`State`] users.
/// Transition numbers are CiA 402's.
pub fn apply_controlword(
    state: State,
    prev: Controlword,
    cw: Controlword,
    quick_stop_option: i16,
) -> State {
    use Command as C;
    use State as S;
    let rising_reset = cw.fault_reset() && !prev.fault_reset();
    let cmd = cw.command();
    match state {
        S::NotReadyToSwitchOn | S::FaultReactionActive => state,
        S::Fault => {
            if rising_reset {
                S::SwitchOnDisabled // 15
            } else {
                S::Fault
            }
        }
        // bit 7 set (other than its edge in fault) masks the command: fault reset has priority.
        _ if cw.fault_reset() => state,
        S::SwitchOnDisabled => match cmd {
            C::Shutdown => S::ReadyToSwitchOn, // 2
            _ => state,
        },
        S::ReadyToSwitchOn => match cmd {
            C::SwitchOn => S::SwitchedOn,                            // 3
            C::EnableOperation => S::OperationEnabled,               // 3 + 4
            C::DisableVoltage | C::QuickStop => S::SwitchOnDisabled, // 7
            _ => state,
        },
        S::SwitchedOn => match cmd {
            C::EnableOperation => S::OperationEnabled, // 4
            C::Shutdown => S::ReadyToSwitchOn,         // 6
            C::DisableVoltage | C::QuickStop => S::SwitchOnDisabled, // 10
            _ => state,
        },
        S::OperationEnabled => match cmd {
            C::SwitchOn => S::SwitchedOn,             // 5 (disable operation)
            C::Shutdown => S::ReadyToSwitchOn,        // 8
            C::DisableVoltage => S::SwitchOnDisabled, // 9
            C::QuickStop => S::QuickStopActive,       // 11
            _ => state,
        },
        S::QuickStopActive => match cmd {
            C::DisableVoltage => S::SwitchOnDisabled, // 12
            C::EnableOperation if !quick_stop_ends_disabled(quick_stop_option) => {
                S::OperationEnabled
            } // 16
            _ => state,
        },
    }
}

/// The master side: the next controlword on the way from `state` to operation enabled, given the
/// last controlword sent. A fault takes two steps (bit 7 low, then high: the rising edge);
/// transient states are waited out with bit 7 low (disable voltage).
pub fn next_controlword_to_enable(state: State, last: Controlword) -> Controlword {
    match state {
        State::Fault => {
            if last.fault_reset() {
                Command::DisableVoltage.controlword()
            } else {
                Command::FaultReset.controlword()
            }
        }
        State::NotReadyToSwitchOn | State::FaultReactionActive => {
            Command::DisableVoltage.controlword()
        }
        State::SwitchOnDisabled => Command::Shutdown.controlword(),
        State::ReadyToSwitchOn => Command::SwitchOn.controlword(),
        State::SwitchedOn | State::OperationEnabled => Command::EnableOperation.controlword(),
        // Leave quick stop through switch on disabled: valid for every quick stop option code.
        State::QuickStopActive => Command::DisableVoltage.controlword(),
    }
}

/// The controlword that stops the drive from `state`: quick stop where the drive is powered,
/// disable voltage elsewhere (the "safe" word for every state).
pub fn stop_controlword(state: State) -> Controlword {
    match state {
        State::OperationEnabled | State::QuickStopActive => Command::QuickStop.controlword(),
        _ => Command::DisableVoltage.controlword(),
    }
}
