//! The onboard bridge: configuration, I/O, the control loop, safety.
pub mod config;
pub mod mission;
