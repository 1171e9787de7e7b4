//! MOCA wire formats: every byte on the product's wires, defined once.
//! `lcm`: Drake's Panda messages and the product's own LCM types.
//! `can`: the CANopen CiA 301 / 402 subset the base's wheel drives speak.
#![cfg_attr(not(feature = "std"), no_std)]

pub mod can;
pub mod lcm;
