//! The sim's ground truth on LCM: `moca.sim_ground_truth` on its own channel (default
//! `MOCA_SIM_TRUTH`), for tests and plots, apart from anything the real robot publishes.
//! `utime` is sim time in microseconds (not the wall clock), so that a log lines up with the
//! status' `robot_utime`.

use moca_lcm::{Channel, Lcm};
use protocol::lcm::SimGroundTruth;

use crate::world::GroundTruth;

/// Default channel.
pub const CHANNEL: &str = "MOCA_SIM_TRUTH";

/// The message for a world's ground truth: base pose, TCP position and orientation
/// (quaternion w, x, y, z), door angle, contact wrench on the TCP.
pub fn message(g: &GroundTruth) -> SimGroundTruth {
    let p = g.ee_pose.translation.vector;
    let q = g.ee_pose.rotation.quaternion();
    SimGroundTruth {
        utime: (g.time * 1e6).round() as i64,
        base_pose: [g.base_pose.x, g.base_pose.y, g.base_pose.yaw],
        ee_position: [p[0], p[1], p[2]],
        ee_quaternion: [q.w, q.i, q.j, q.k],
        door_angle: g.door_angle,
        contact_wrench: g.contact_wrench,
    }
}

/// Publishes the ground truth every `divider`-th call of [`GroundTruthPublisher::tick`].
pub struct GroundTruthPublisher {
    channel: Channel,
    divider: u32,
    count: u32,
    buf: Vec<u8>,
    published: u64,
    errors: u64,
}

impl GroundTruthPublisher {
    /// `divider` ticks per message (10 at 1 kHz: 100 Hz); 0 turns it off.
    pub fn new(channel: &str, divider: u32) -> Result<Self, moca_lcm::Error> {
        Ok(GroundTruthPublisher {
            channel: Channel::new(channel)?,
            divider,
            count: 0,
            buf: vec![0; SimGroundTruth::MAX_ENCODED_LEN],
            published: 0,
            errors: 0,
        })
    }

    /// Called once per tick; publishes on every `divider`-th (the first call included).
    pub fn tick(&mut self, lcm: &Lcm, g: &GroundTruth) {
        if self.divider == 0 {
            return;
        }
        if self.count == 0 {
            match lcm.publish_message(&self.channel, &message(g), &mut self.buf) {
                Ok(_) => self.published += 1,
                Err(_) => self.errors += 1,
            }
        }
        self.count = (self.count + 1) % self.divider;
    }

    /// Messages published.
    pub fn published(&self) -> u64 {
        self.published
    }

    /// Publishes liblcm refused.
    pub fn errors(&self) -> u64 {
        self.errors
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;
    use crate::world::World;
    use controller::model::Model;

    #[test]
    fn message_carries_the_world_figures() {
        let w = World::new(Model::moca_default(), &Scenario::door().world()).unwrap();
        let g = w.ground_truth();
        let m = message(&g);
        let p = g.ee_pose.translation.vector;
        assert_eq!(m.ee_position, [p[0], p[1], p[2]]);
        // unit quaternion, and it rotates like the pose's rotation
        let n: f64 = m.ee_quaternion.iter().map(|x| x * x).sum();
        assert!((n - 1.0).abs() < 1e-12);
        let r = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            m.ee_quaternion[0],
            m.ee_quaternion[1],
            m.ee_quaternion[2],
            m.ee_quaternion[3],
        ));
        let v = nalgebra::Vector3::new(0.3, -0.2, 0.9);
        assert!((r * v - g.ee_pose.rotation * v).norm() < 1e-12);
        assert_eq!(m.door_angle, g.door_angle);
        assert_eq!(m.base_pose, [g.base_pose.x, g.base_pose.y, g.base_pose.yaw]);
    }
}
