//! The robot's tick as pure logic (ros2_control's update between read and write):
//! [`tick::Core`] runs safety, the live commands and the mission, and the controller;
//! the CANopen master is a state machine fed with frames; the drive set and the
//! drive units say which wheel is which and what a drive's numbers mean.
//!
//! This layer takes its own parameter types ([`tick::CoreParams`],
//! [`safety::SafetyConfig`], [`canopen_master::MasterConfig`], [`drives::Drives`],
//! [`units::DriveUnits`]); the configuration file (moca-config) maps onto them. It does
//! no I/O: the runtime (moca-runtime) and the demo (moca-tools) wrap it.
//! Everything the tick needs is allocated when it is built; `tick` never allocates.
pub mod bus_stats;
pub mod can_errors;
pub mod canopen_master;
pub mod command;
pub mod drives;
pub mod gate;
pub mod mission;
pub mod params;
pub mod safety;
pub mod tick;
pub mod units;
