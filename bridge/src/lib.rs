//! The onboard bridge: configuration, I/O, the control loop, safety.
pub mod canopen_master;
pub mod check;
pub mod command;
pub mod config;
pub mod core;
pub mod demo;
#[cfg(feature = "gpio")]
pub mod gpio;
pub mod inspect;
pub mod mission;
pub mod plot;
pub mod report;
pub mod rt;
pub mod safety;
pub mod signals;
pub mod telemetry;
pub mod units;
