//! The world's wheel encoders reach the drives' 0x606C / 0x6064: the runner's tick without CAN
//! and LCM (drives on an in-memory bus, the world from [`world_for`], wired as the runner wires
//! them with [`wheel_commands`] and [`feed_encoders`]).

#![allow(clippy::needless_range_loop)] // four per-wheel arrays indexed together

use controller::model::Model;
use protocol::can::message::RawFrame;
use protocol::can::nmt::{NmtCommand, NmtRepr, NmtTarget, SyncRepr};
use protocol::can::pdo::Rpdo1Repr;
use protocol::can::sdo::{Expedited, SdoRequest, SdoResponse};
use protocol::can::{Message, NodeId};
use sim::drive::{Drive, DriveSet};
use sim::runner::{drive_configs, feed_encoders, wheel_commands, world_for, BaseConfig};
use sim::scenario::Scenario;
use sim::world::World;
use std::time::Duration;

const DT: f64 = 0.001;
/// Wheel speed commanded on every wheel (rad/s): the base drives straight ahead.
const WHEEL: f64 = 2.0;

struct Rig {
    set: DriveSet,
    world: World,
    dir: [f64; 4],
    nodes: [NodeId; 4],
    t: Duration,
}

impl Rig {
    fn new(noise_std: f64, slip_std: f64) -> Rig {
        let mut sc = Scenario::door();
        sc.base.wheels.velocity_noise_std = noise_std;
        sc.base.wheels.slip_std = slip_std;
        sc.base.wheels.slip_mean = 0.0;
        let base = BaseConfig::new("none");
        let mut drives: Vec<Drive> = drive_configs(&base, &sc)
            .into_iter()
            .map(Drive::new)
            .collect();
        let world = world_for(Model::moca_default(), &sc, true).unwrap();
        feed_encoders(&mut drives, &base.wheel_direction, &world);
        Rig {
            set: DriveSet::new(drives),
            world,
            dir: base.wheel_direction,
            nodes: base.nodes,
            t: Duration::ZERO,
        }
    }
    fn send(&mut self, m: Message) -> Vec<Message> {
        let raw = RawFrame::from(&m);
        let mut out = vec![];
        self.set.on_frame(raw.id, raw.data(), self.t, &mut out);
        out.iter().map(|f| f.classify().unwrap()).collect()
    }
    /// One runner tick: drives advance, the world follows them, the encoders are fed back.
    fn tick(&mut self) {
        let mut out = vec![];
        self.set.tick(self.t, DT, &mut out);
        let w = wheel_commands(self.set.drives(), &self.dir);
        self.world.step_missed(&w, DT).unwrap();
        feed_encoders(self.set.drives_mut(), &self.dir, &self.world);
        self.t += Duration::from_millis(1);
    }
    /// Target velocity of drive `i` (counts/s) for `WHEEL` rad/s at the wheel.
    fn target(&self, i: usize) -> i32 {
        let k = self.set.drives()[i].config().counts_per_wheel_rad();
        (self.dir[i] * WHEEL * k).round() as i32
    }
    fn rpdo(&mut self, i: usize, controlword: u16) {
        let target_velocity = self.target(i);
        self.send(Message::Rpdo1 {
            node: self.nodes[i],
            pdo: Rpdo1Repr {
                controlword,
                target_velocity,
            },
        });
    }
    fn enable(&mut self) {
        self.tick(); // boot
        for i in 0..4 {
            let r = self.send(Message::SdoRequest {
                node: self.nodes[i],
                sdo: SdoRequest::Download {
                    index: 0x6060,
                    subindex: 0,
                    data: Expedited::from_i8(9),
                },
            });
            assert!(
                matches!(
                    r[..],
                    [Message::SdoResponse {
                        sdo: SdoResponse::Download { .. },
                        ..
                    }]
                ),
                "{r:?}"
            );
        }
        self.send(Message::Nmt(NmtRepr {
            command: NmtCommand::Start,
            target: NmtTarget::All,
        }));
        for cw in [0x06, 0x07, 0x0F] {
            for i in 0..4 {
                self.rpdo(i, cw);
            }
            self.tick();
        }
    }
    /// SYNC: (velocity, position) of each drive from TPDO1 / TPDO2.
    fn sync(&mut self) -> [(i32, i32); 4] {
        let r = self.send(Message::Sync(SyncRepr { counter: None }));
        let mut got = [(None, None); 4];
        for m in r {
            match m {
                Message::Tpdo1 { node, pdo } => {
                    got[(node.get() - 1) as usize].0 = Some(pdo.velocity_actual)
                }
                Message::Tpdo2 { node, pdo } => {
                    got[(node.get() - 1) as usize].1 = Some(pdo.position_actual)
                }
                _ => {}
            }
        }
        got.map(|(v, p)| (v.expect("TPDO1"), p.expect("TPDO2")))
    }
    fn sdo_read(&mut self, i: usize, index: u16) -> i32 {
        let r = self.send(Message::SdoRequest {
            node: self.nodes[i],
            sdo: SdoRequest::Upload { index, subindex: 0 },
        });
        match r[..] {
            [Message::SdoResponse {
                sdo: SdoResponse::Upload { data, .. },
                ..
            }] => data.as_i32(),
            _ => panic!("{r:?}"),
        }
    }
}

/// Settles at the constant target, then `n` SYNCs, one per tick: per wheel the TPDO1 velocities,
/// and checks on the way that TPDO2 and SDO report the world's encoders exactly.
fn run(noise_std: f64, slip_std: f64, n: usize) -> (Rig, Vec<[i32; 4]>) {
    let mut rig = Rig::new(noise_std, slip_std);
    rig.enable();
    for _ in 0..1500 {
        rig.tick();
    }
    let mut v = vec![];
    for k in 0..n {
        let counts = rig.world.encoder_counts();
        let ws = rig.world.wheel_velocities();
        let got = rig.sync();
        for i in 0..4 {
            let k_i = rig.set.drives()[i].config().counts_per_wheel_rad();
            // the drives' counts per wheel revolution are the world's: the world's count, signed
            assert_eq!(got[i].1 as i64, rig.dir[i] as i64 * counts[i], "wheel {i}");
            assert_eq!(got[i].0, (rig.dir[i] * ws[i] * k_i).round() as i32);
            // the commanded velocity stayed constant all along
            assert_eq!(rig.set.drives()[i].target_velocity(), rig.target(i));
        }
        if k % 100 == 0 {
            for i in 0..4 {
                assert_eq!(rig.sdo_read(i, 0x606C), got[i].0);
                assert_eq!(rig.sdo_read(i, 0x6064), got[i].1);
            }
        }
        v.push(got.map(|g| g.0));
        rig.tick();
    }
    (rig, v)
}

#[test]
fn without_noise_velocity_actual_is_the_commanded_one() {
    let (rig, v) = run(0.0, 0.0, 500);
    for s in &v {
        for i in 0..4 {
            assert!(
                (s[i] - rig.target(i)).abs() <= 1,
                "wheel {i}: {} vs {}",
                s[i],
                rig.target(i)
            );
        }
    }
    // the mirrored drives count down as the base drives forward
    let p = rig.world.encoder_counts();
    assert!(p.iter().all(|&c| c > 0), "{p:?}");
    assert!(rig.set.drives()[1].position_actual() < 0);
}

#[test]
fn velocity_ripple_reaches_velocity_actual() {
    let std_rad = 0.05;
    let n = 2000;
    let (rig, v) = run(std_rad, 0.0, n);
    for i in 0..4 {
        let target = rig.target(i) as f64;
        let xs: Vec<f64> = v.iter().map(|s| s[i] as f64).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let sd = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n as f64 - 1.0)).sqrt();
        let expect = std_rad * rig.set.drives()[i].config().counts_per_wheel_rad();
        // OU ripple with tau = 0.2 s over 2 s: about 10 correlation times, so the sample
        // sd is loosely near the stationary one; far above the 1 count of quantization.
        assert!(
            sd > 0.2 * expect && sd < 3.0 * expect,
            "wheel {i}: sd {sd} counts/s, stationary {expect}"
        );
        let distinct = {
            let mut u: Vec<i32> = v.iter().map(|s| s[i]).collect();
            u.sort_unstable();
            u.dedup();
            u.len()
        };
        assert!(distinct > 100, "wheel {i}: {distinct} distinct values");
        assert!(
            (mean - target).abs() < 3.0 * expect,
            "wheel {i}: mean {mean} vs {target}"
        );
    }
}

#[test]
fn slip_is_seen_by_the_ground_not_by_the_encoders() {
    // no ripple, slip on: the encoders read the commanded speed, the base falls short of it
    let (slipping, v) = run(0.0, 0.1, 300);
    for s in &v {
        for i in 0..4 {
            assert!(
                (s[i] - slipping.target(i)).abs() <= 1,
                "wheel {i}: {}",
                s[i]
            );
        }
    }
    let (plain, _) = run(0.0, 0.0, 300);
    assert_eq!(
        slipping.world.encoder_counts(),
        plain.world.encoder_counts()
    );
    let (xs, xp) = (slipping.world.base().pose().x, plain.world.base().pose().x);
    assert!(xp > 0.3 && xs < xp - 1e-3, "slip {xs} m, none {xp} m");
}
