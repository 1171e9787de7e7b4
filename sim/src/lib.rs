//! The virtual MOCA: the world as a library (arm, base, door) and its endpoints.

pub mod can_endpoint;
pub mod clock;
pub mod drive;
pub mod ground_truth;
pub mod panda_lcm;
pub mod rt;
pub mod runner;
pub mod scenario;
pub mod world;
