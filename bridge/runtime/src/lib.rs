//! The runtime of `moca run` and `moca check`: the loop around the pure tick
//! (wait, read, tick, write), the LCM and CAN links, the e-stop GPIO lines, the
//! realtime set-up, the signals, telemetry and the status line; and `moca drives probe`
//! ([`probe`]). The configuration comes from moca-config; the logic from moca-core.
pub mod check;
#[cfg(feature = "gpio")]
pub mod gpio;
pub mod panic_stop;
pub mod probe;
pub mod rt;
pub mod run;
pub mod safety_pins;
pub mod signals;
pub mod status_line;
pub mod telemetry;
