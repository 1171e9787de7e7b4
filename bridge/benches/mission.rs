//! The whole door mission in-process (core + sim world): real-time factor.
fn main() {}
