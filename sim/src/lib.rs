//! The virtual MOCA: the world's endpoints on the real wires (the fake Panda on LCM with its
//! fake drake-franka-driver, the CiA 402 drives on CAN), the clocks, the runner. The world
//! itself is moca-world, its scenario file moca-scenario (re-exported here as `world` and
//! `scenario`).

pub mod can_endpoint;
pub mod clock;
pub mod drive;
pub mod ground_truth;
pub mod panda_driver;
pub mod panda_lcm;
pub mod rt;
pub mod runner;

pub use moca_scenario as scenario;
pub use moca_world as world;
