//! The e-stop input and the enable output that `[safety]` configures, opened or absent.

use moca_config::{GpioLine, SafetySection};
use moca_core::safety::{MaybePin, PinError};

/// The e-stop input and enable output `[safety]` configures, opened with `open_estop` and
/// `open_enable` (the Linux GPIO backend in `moca run`, mocks in the tests); `Absent` for a
/// line that is not configured. A configured line that cannot be opened is an error: a robot
/// configured with an e-stop never runs without it.
pub fn safety_pins<E, O, R: core::fmt::Display>(
    cfg: &SafetySection,
    open_estop: impl FnOnce(&GpioLine) -> Result<E, R>,
    open_enable: impl FnOnce(&GpioLine) -> Result<O, R>,
) -> Result<(MaybePin<E>, MaybePin<O>), PinError> {
    Ok((
        open_line(&cfg.estop, "safety.estop", open_estop)?,
        open_line(&cfg.enable, "safety.enable", open_enable)?,
    ))
}

/// One configured line through `open`, or [`MaybePin::Absent`] when `line` is not set.
fn open_line<P, R: core::fmt::Display>(
    line: &Option<GpioLine>,
    field: &'static str,
    open: impl FnOnce(&GpioLine) -> Result<P, R>,
) -> Result<MaybePin<P>, PinError> {
    match line {
        None => Ok(MaybePin::Absent),
        Some(l) => open(l).map(MaybePin::Present).map_err(|e| PinError {
            field,
            reason: e.to_string(),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use embedded_hal::digital::InputPin;
    use moca_config::Level;
    use moca_core::safety::NoPin;

    #[test]
    fn maybe_pins_open_what_is_configured_and_name_the_field_that_fails() {
        let line = |n| GpioLine {
            chip: "/dev/gpiochip7".into(),
            line: n,
            active: Level::Low,
        };
        // Nothing configured: nothing opened, both absent (behave as NoPin).
        let (e, o) = safety_pins::<NoPin, NoPin, String>(
            &SafetySection::default(),
            |_| panic!("opened an unconfigured e-stop"),
            |_| panic!("opened an unconfigured enable"),
        )
        .unwrap();
        assert!(!e.is_present() && !o.is_present());
        let mut e = e;
        assert_eq!(e.is_high(), Ok(true));
        // Both configured: each opener gets its own line.
        let cfg = SafetySection {
            estop: Some(line(3)),
            enable: Some(line(4)),
        };
        let (e, o) = safety_pins(
            &cfg,
            |l| Ok::<_, String>(l.line),
            |l| Ok::<_, String>(l.line + 100),
        )
        .unwrap();
        assert_eq!((e.into_inner(), o.into_inner()), (Some(3), Some(104)));
        // An opener that fails: the error names the field.
        let err = safety_pins::<u32, u32, String>(
            &cfg,
            |_| Ok(0),
            |l| Err(format!("{}: no such device", l.chip.display())),
        )
        .unwrap_err();
        assert_eq!(err.field, "safety.enable");
        assert_eq!(
            err.to_string(),
            "safety.enable: /dev/gpiochip7: no such device"
        );
    }
}
