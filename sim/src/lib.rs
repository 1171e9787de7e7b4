//! The virtual MOCA: the world as a library (arm, base, door) and its endpoints.

pub mod scenario;
pub mod world;
pub mod drive;
pub mod can_endpoint;
