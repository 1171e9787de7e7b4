//! The onboard bridge: configuration, I/O, the control loop, safety.
