//! CANopen (to be written)
