//! The set of wheel drives: how many, which wheel each one turns, and the order every
//! per-wheel array of the bridge uses. This is the bridge's one home of "four wheels": the
//! tick, the CANopen master, the run loop, the drive units and the configuration take their
//! count and order from here. (The sim is the robot on the other end of the wire and has
//! its own: `moca_world::N_WHEELS`.)
//!
//! The order is the controller's mecanum kinematics' (`controller::base`: front left,
//! front right, rear left, rear right). Which CANopen node drives which wheel is a
//! parameter ([`Drives::node_ids`]), so a base wired in another order (Robotnik's
//! SUMMIT-XL template numbers its nodes front-left, back-left, front-right, back-right)
//! is a configuration, not a code change.

/// Number of wheel drives.
pub const N_DRIVES: usize = 4;

/// One value per wheel, in [`Wheel::ALL`] order.
pub type PerWheel<T> = [T; N_DRIVES];

/// A wheel of the mecanum base.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Wheel {
    /// Front left.
    FrontLeft,
    /// Front right.
    FrontRight,
    /// Rear left.
    RearLeft,
    /// Rear right.
    RearRight,
}

impl Wheel {
    /// Every wheel, in the order of every [`PerWheel`] array.
    pub const ALL: PerWheel<Wheel> = [
        Wheel::FrontLeft,
        Wheel::FrontRight,
        Wheel::RearLeft,
        Wheel::RearRight,
    ];

    /// Every wheel's name, in [`Wheel::ALL`] order (the keys of `[base.node_ids]`).
    pub const NAMES: PerWheel<&'static str> =
        ["front_left", "front_right", "rear_left", "rear_right"];

    /// Position in [`Wheel::ALL`].
    pub fn index(self) -> usize {
        match self {
            Wheel::FrontLeft => 0,
            Wheel::FrontRight => 1,
            Wheel::RearLeft => 2,
            Wheel::RearRight => 3,
        }
    }

    /// The snake-case name (`front_left`, ...).
    pub fn name(self) -> &'static str {
        Self::NAMES[self.index()]
    }

    /// The wheel of a name, exactly as [`Wheel::name`] writes it.
    pub fn from_name(s: &str) -> Option<Wheel> {
        Wheel::ALL.into_iter().find(|w| w.name() == s)
    }
}

/// The drives of the base: the CANopen node-id of each wheel's drive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Drives {
    /// Node-id per wheel, in [`Wheel::ALL`] order.
    pub node_ids: PerWheel<u8>,
}

impl Default for Drives {
    /// Nodes 1..=4 in wheel order.
    fn default() -> Self {
        Drives {
            node_ids: [1, 2, 3, 4],
        }
    }
}

impl Drives {
    /// The node-id of `wheel`'s drive.
    pub fn node_id(&self, wheel: Wheel) -> u8 {
        self.node_ids[wheel.index()]
    }

    /// The wheel driven by node `node_id`, if any.
    pub fn wheel_of(&self, node_id: u8) -> Option<Wheel> {
        Wheel::ALL
            .into_iter()
            .find(|w| self.node_ids[w.index()] == node_id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_indices_agree_with_the_order() {
        for (i, w) in Wheel::ALL.into_iter().enumerate() {
            assert_eq!(w.index(), i);
            assert_eq!(Wheel::from_name(w.name()), Some(w));
        }
        assert_eq!(Wheel::from_name("middle"), None);
    }

    #[test]
    fn a_node_maps_back_to_its_wheel() {
        let d = Drives {
            node_ids: [1, 3, 2, 4],
        };
        assert_eq!(d.node_id(Wheel::FrontRight), 3);
        assert_eq!(d.wheel_of(2), Some(Wheel::RearLeft));
        assert_eq!(d.wheel_of(9), None);
    }
}
