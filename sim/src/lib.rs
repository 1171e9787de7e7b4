//! The virtual MOCA: the world as a library (arm, base, door) and its endpoints.

pub mod scenario;
pub mod world;
pub mod drive;
pub mod can_endpoint;
pub mod clock;
pub mod panda_lcm;
pub mod ground_truth;
pub mod runner;
