//! The Linux GPIO backend (character device, `/dev/gpiochipN`) for the
//! emergency-stop input and the enable output, through linux-embedded-hal's
//! `CdevPin`, which implements embedded-hal 1.0's `InputPin`/`OutputPin`
//! used by [`moca_core::safety::Supervisor`]. Built with the `gpio` feature.

use linux_embedded_hal::gpio_cdev::{Chip, LineRequestFlags};
use linux_embedded_hal::CdevPin;

use moca_config::GpioLine;

/// Why a GPIO line could not be opened.
#[derive(Debug, thiserror::Error)]
#[error("GPIO {chip} line {line}: {reason}")]
pub struct GpioError {
    pub chip: String,
    pub line: u32,
    pub reason: String,
}

fn open(
    l: &GpioLine,
    flags: LineRequestFlags,
    default: u8,
    label: &str,
) -> Result<CdevPin, GpioError> {
    let err = |reason: String| GpioError {
        chip: l.chip.display().to_string(),
        line: l.line,
        reason,
    };
    let mut chip = Chip::new(&l.chip).map_err(|e| err(e.to_string()))?;
    let handle = chip
        .get_line(l.line)
        .and_then(|line| line.request(flags, default, label))
        .map_err(|e| err(e.to_string()))?;
    CdevPin::new(handle).map_err(|e| err(e.to_string()))
}

/// The emergency-stop input.
pub fn open_estop(l: &GpioLine) -> Result<CdevPin, GpioError> {
    open(l, LineRequestFlags::INPUT, 0, "moca-estop")
}

/// The enable output, requested in its disabled level.
pub fn open_enable(l: &GpioLine) -> Result<CdevPin, GpioError> {
    let mut flags = LineRequestFlags::OUTPUT;
    if l.active == moca_config::Level::Low {
        // The kernel inverts the line, so "high" always means enabled.
        flags |= LineRequestFlags::ACTIVE_LOW;
    }
    open(l, flags, 0, "moca-enable")
}
