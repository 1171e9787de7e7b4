//! The CiA 402 state machine: statusword decoding, controlword commands, the drive-side
//! transitions (checked against the transition table of CiA 402 written out below) and the
//! master's path to operation enabled.

use proptest::prelude::*;
use protocol::can::cia402::*;

use State::*;

/// CiA 402 transitions 2-12, 15, 16 as (from, controlword, to); written from the standard's
/// table, independently of `apply_controlword`'s match.
const TABLE: &[(State, u16, State)] = &[
    (SwitchOnDisabled, 0x0006, ReadyToSwitchOn),  // 2
    (ReadyToSwitchOn, 0x0007, SwitchedOn),        // 3
    (SwitchedOn, 0x000F, OperationEnabled),       // 4
    (OperationEnabled, 0x0007, SwitchedOn),       // 5
    (SwitchedOn, 0x0006, ReadyToSwitchOn),        // 6
    (ReadyToSwitchOn, 0x0000, SwitchOnDisabled),  // 7 (disable voltage)
    (ReadyToSwitchOn, 0x0002, SwitchOnDisabled),  // 7 (quick stop)
    (OperationEnabled, 0x0006, ReadyToSwitchOn),  // 8
    (OperationEnabled, 0x0000, SwitchOnDisabled), // 9
    (SwitchedOn, 0x0000, SwitchOnDisabled),       // 10
    (SwitchedOn, 0x0002, SwitchOnDisabled),       // 10
    (OperationEnabled, 0x0002, QuickStopActive),  // 11
    (QuickStopActive, 0x0000, SwitchOnDisabled),  // 12
    (Fault, 0x0080, SwitchOnDisabled),            // 15 (edge from 0x0000)
    // no transition:
    (SwitchOnDisabled, 0x0007, SwitchOnDisabled),
    (SwitchOnDisabled, 0x000F, SwitchOnDisabled),
    (ReadyToSwitchOn, 0x0006, ReadyToSwitchOn),
    (OperationEnabled, 0x000F, OperationEnabled),
    (Fault, 0x000F, Fault),
    (Fault, 0x0006, Fault),
    (FaultReactionActive, 0x0080, FaultReactionActive),
    (NotReadyToSwitchOn, 0x0006, NotReadyToSwitchOn),
];

#[test]
fn transition_table() {
    for &(from, cw, to) in TABLE {
        let got = apply_controlword(from, Controlword(0), Controlword(cw), 2);
        assert_eq!(got, to, "from {from:?} with {cw:#06x}");
    }
    // transition 16 only with quick stop option codes 5..=8
    assert_eq!(
        apply_controlword(QuickStopActive, Controlword(2), Controlword(0x0F), 6),
        OperationEnabled
    );
    assert_eq!(
        apply_controlword(QuickStopActive, Controlword(2), Controlword(0x0F), 2),
        QuickStopActive
    );
    // fault reset needs the rising edge: bit 7 held high does nothing
    assert_eq!(
        apply_controlword(Fault, Controlword(0x80), Controlword(0x80), 2),
        Fault
    );
    // the halt bit and other manufacturer bits do not change the command
    assert_eq!(
        apply_controlword(SwitchedOn, Controlword(0), Controlword(0x010F), 2),
        OperationEnabled
    );
}

#[test]
fn statusword_states_from_protocols_md() {
    // (value, mask, state) from the product's wire facts
    let table = [
        (0x00, 0x4F, NotReadyToSwitchOn),
        (0x40, 0x4F, SwitchOnDisabled),
        (0x21, 0x6F, ReadyToSwitchOn),
        (0x23, 0x6F, SwitchedOn),
        (0x27, 0x6F, OperationEnabled),
        (0x07, 0x6F, QuickStopActive),
        (0x0F, 0x4F, FaultReactionActive),
        (0x08, 0x4F, Fault),
    ];
    for (v, _mask, s) in table {
        assert_eq!(State::from_statusword(v), Some(s));
        assert_eq!(s.statusword_bits(), v);
    }
    // typical real statuswords: 0x0237 (op enabled, voltage, remote), 0x0250 (switch on disabled)
    assert_eq!(Statusword(0x0237).state(), Some(OperationEnabled));
    assert_eq!(Statusword(0x0250).state(), Some(SwitchOnDisabled));
    assert_eq!(Statusword(0x0218).state(), Some(Fault));
    // undefined patterns
    assert_eq!(State::from_statusword(0x0001), None);
    assert_eq!(State::from_statusword(0x0003), None);
}

#[test]
fn command_words() {
    assert_eq!(Command::Shutdown.controlword(), Controlword(0x0006));
    assert_eq!(Command::SwitchOn.controlword(), Controlword(0x0007));
    assert_eq!(Command::EnableOperation.controlword(), Controlword(0x000F));
    assert_eq!(Command::DisableVoltage.controlword(), Controlword(0x0000));
    assert_eq!(Command::QuickStop.controlword(), Controlword(0x0002));
    assert_eq!(Command::FaultReset.controlword(), Controlword(0x0080));
    assert_eq!(Command::DisableOperation.controlword(), Controlword(0x0007));
    for c in [
        Command::Shutdown,
        Command::SwitchOn,
        Command::EnableOperation,
        Command::DisableVoltage,
        Command::QuickStop,
    ] {
        assert_eq!(c.controlword().command(), c);
    }
}

#[test]
fn fault_reset_takes_two_steps_after_a_held_bit() {
    // the master last sent 0x80 while the drive was still in fault reaction
    let mut last = Controlword(0x80);
    let mut s = Fault;
    let cw1 = next_controlword_to_enable(s, last);
    assert_eq!(cw1, Controlword(0x0000));
    s = apply_controlword(s, last, cw1, 2);
    assert_eq!(s, Fault);
    last = cw1;
    let cw2 = next_controlword_to_enable(s, last);
    assert_eq!(cw2, Controlword(0x0080));
    s = apply_controlword(s, last, cw2, 2);
    assert_eq!(s, SwitchOnDisabled);
}

fn dont_care(state: State) -> u16 {
    match state {
        NotReadyToSwitchOn | SwitchOnDisabled | FaultReactionActive | Fault => !0x4F,
        _ => !0x6F,
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(20_000))]

    /// From any state and any last controlword, the master's words reach operation enabled
    /// in at most 6 steps (fault: 2, then shutdown, switch on, enable operation).
    #[test]
    fn path_reaches_operation_enabled(i in 0usize..8, last in any::<u16>()) {
        let mut s = State::ALL[i];
        // transient states end by themselves in a drive; model that here
        if s == NotReadyToSwitchOn { s = SwitchOnDisabled; }
        if s == FaultReactionActive { s = Fault; }
        let mut last = Controlword(last);
        let mut steps = 0;
        while s != OperationEnabled {
            let cw = next_controlword_to_enable(s, last);
            s = apply_controlword(s, last, cw, 2);
            last = cw;
            steps += 1;
            prop_assert!(steps <= 6, "stuck in {:?}", s);
        }
        // holding the word keeps it enabled
        prop_assert_eq!(apply_controlword(s, last, next_controlword_to_enable(s, last), 2), OperationEnabled);
    }

    #[test]
    fn statusword_decode_ignores_dont_care_bits(i in 0usize..8, noise in any::<u16>()) {
        let s = State::ALL[i];
        let sw = s.statusword_bits() | (noise & dont_care(s));
        prop_assert_eq!(State::from_statusword(sw), Some(s));
    }

    /// The drive never moves from a non-fault state into operation enabled except from switched
    /// on / ready to switch on (transition 4, 3+4) or quick stop (16).
    #[test]
    fn only_allowed_entries_to_operation_enabled(i in 0usize..8, prev in any::<u16>(), cw in any::<u16>(), opt in -1i16..10) {
        let s = State::ALL[i];
        let n = apply_controlword(s, Controlword(prev), Controlword(cw), opt);
        if n == OperationEnabled && s != OperationEnabled {
            prop_assert!(matches!(s, SwitchedOn | ReadyToSwitchOn | QuickStopActive));
            prop_assert_eq!(cw & 0x8F, 0x0F);
        }
        // stop words always leave operation enabled
        let st = stop_controlword(s);
        if s == OperationEnabled {
            prop_assert_eq!(apply_controlword(s, Controlword(prev), st, opt), QuickStopActive);
        }
    }
}
