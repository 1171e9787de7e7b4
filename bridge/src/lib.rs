//! The onboard bridge: configuration, I/O, the control loop, safety.
pub mod config;
pub mod mission;
pub mod safety;
pub mod telemetry;
