//! The onboard bridge: configuration, I/O, the control loop, safety.
pub mod check;
pub mod config;
pub mod inspect;
pub mod mission;
pub mod safety;
pub mod telemetry;
