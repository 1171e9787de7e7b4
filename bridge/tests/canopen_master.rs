//! The CANopen master against four virtual drives (`sim::drive`) in-process: a frame exchange
//! that behaves like one CAN bus (every frame reaches every other node, in order).

use moca_core::canopen_master::*;
use protocol::can::cia402::State;
use protocol::can::message::RawFrame;
use protocol::can::NodeId;
use sim::drive::{Drive, DriveConfig, MappingDefaults};
use std::time::Duration;

fn nodes() -> [NodeId; 4] {
    [1, 2, 3, 4].map(|n| NodeId::new(n).unwrap())
}

struct Bus {
    m: CanopenMaster<4>,
    drives: Vec<Drive>,
    t: Duration,
    ticks: u64,
    events: Vec<(Duration, MasterEvent)>,
    frames: u64,
    /// Frames from the drives with this id are lost on the way to the master.
    drop_id: Option<u16>,
}

impl Bus {
    fn new(mapping: MappingDefaults, cfg: MasterConfig<4>) -> Bus {
        let drives = nodes()
            .iter()
            .map(|&n| {
                let mut c = DriveConfig::new(n);
                c.mapping = mapping;
                Drive::new(c)
            })
            .collect();
        Bus {
            m: CanopenMaster::new(cfg),
            drives,
            t: Duration::ZERO,
            ticks: 0,
            events: vec![],
            frames: 0,
            drop_id: None,
        }
    }
    fn product() -> Bus {
        Bus::new(MappingDefaults::Product, MasterConfig::new(nodes()))
    }
    /// Deliver frames from the master to the drives and back until the bus is quiet.
    fn deliver(&mut self, mut from_master: Vec<RawFrame>, mut from_drives: Vec<RawFrame>) {
        for _ in 0..100 {
            if from_master.is_empty() && from_drives.is_empty() {
                return;
            }
            let mut next_drives = vec![];
            for f in from_master.drain(..) {
                self.frames += 1;
                for d in &mut self.drives {
                    next_drives.extend(d.on_frame(f.id, f.data(), self.t));
                }
            }
            let mut next_master = vec![];
            for f in from_drives.drain(..) {
                self.frames += 1;
                if Some(f.id) != self.drop_id {
                    next_master.extend(self.m.on_frame(f.id, f.data(), self.t));
                }
                for d in &mut self.drives {
                    next_drives.extend(d.on_frame(f.id, f.data(), self.t));
                }
            }
            from_master = next_master;
            from_drives = next_drives;
        }
        panic!("the bus never went quiet");
    }
    fn start(&mut self) {
        let out = self.m.start(self.t).to_vec();
        self.deliver(out, vec![]);
    }
    /// `n` loop ticks of 1 ms; a base cycle every 10th.
    fn run(&mut self, n: usize) {
        for _ in 0..n {
            let mut from_drives = vec![];
            for d in &mut self.drives {
                from_drives.extend(d.tick(self.t, 0.001));
            }
            self.deliver(vec![], from_drives);
            let mut out = self.m.tick(self.t).to_vec();
            if self.ticks.is_multiple_of(10) {
                out.extend(self.m.cycle(self.t));
            }
            self.deliver(out, vec![]);
            while let Some(e) = self.m.pop_event() {
                self.events.push((self.t, e));
            }
            self.t += Duration::from_millis(1);
            self.ticks += 1;
        }
    }
    /// Run until `f` holds, at most `max_ms`; returns the time it took.
    fn run_until(&mut self, max_ms: usize, f: impl Fn(&Bus) -> bool) -> Duration {
        let t0 = self.t;
        for _ in 0..max_ms {
            if f(self) {
                return self.t - t0;
            }
            self.run(1);
        }
        panic!(
            "condition not reached in {max_ms} ms; events: {:#?}",
            self.events
        );
    }
    fn count(&self, p: impl Fn(&MasterEvent) -> bool) -> usize {
        self.events.iter().filter(|(_, e)| p(e)).count()
    }
}

fn enabled(b: &Bus) -> bool {
    b.m.all_operation_enabled()
        && b.drives
            .iter()
            .all(|d| d.state() == State::OperationEnabled)
}

#[test]
fn boots_configures_and_reaches_operation_enabled() {
    let mut b = Bus::product();
    b.run(5); // the drives boot on their own first
    b.start();
    b.m.enable();
    let t = b.run_until(2000, enabled);
    println!("operation enabled after {t:?}, {} frames", b.frames);
    assert_eq!(b.count(|e| matches!(e, MasterEvent::BootUp(_))), 4);
    assert_eq!(b.count(|e| matches!(e, MasterEvent::Configured(_))), 4);
    assert_eq!(b.count(|e| matches!(e, MasterEvent::Started)), 1);
    for d in &b.drives {
        assert_eq!(d.mode_of_operation(), 9);
        assert_eq!(d.heartbeat_ms(), 20);
        assert_eq!(d.nmt_state(), protocol::can::nmt::NmtState::Operational);
        // RPDO1 synchronous: the wheels take their targets together, at the next SYNC
        assert_eq!(d.od_read(0x1400, 2).unwrap().as_u32(), 1);
    }
    // the path is 402's: switch on disabled -> ready -> switched on -> operation enabled
    let path: Vec<_> = b
        .events
        .iter()
        .filter_map(|(_, e)| match e {
            MasterEvent::StateChanged { node, to, .. } if node.get() == 1 => *to,
            _ => None,
        })
        .collect();
    assert_eq!(
        path,
        vec![
            State::SwitchOnDisabled,
            State::ReadyToSwitchOn,
            State::SwitchedOn,
            State::OperationEnabled
        ]
    );
    assert!(b.m.first_fault().is_none());
    assert_eq!(b.m.malformed_frames(), 0);
}

#[test]
fn remaps_cia402_default_drives_and_follows_velocities() {
    let mut b = Bus::new(MappingDefaults::Cia402, MasterConfig::new(nodes()));
    b.start();
    b.m.enable();
    b.run_until(2000, enabled);
    let v = [10_000, -20_000, 30_000, -40_000];
    b.m.set_target_velocities(v);
    b.run(1000);
    for (i, d) in b.drives.iter().enumerate() {
        assert_eq!(d.target_velocity(), v[i]);
        assert_eq!(d.velocity_actual(), v[i]);
        assert_eq!(
            b.m.drives()[i].velocity_actual,
            v[i],
            "master sees TPDO1 of node {}",
            i + 1
        );
        // TPDO2 position is at most one base cycle old
        let pos = b.m.drives()[i].position_actual as f64;
        let truth = d.position_actual() as f64;
        assert!(
            (pos - truth).abs() <= (v[i].abs() as f64) * 0.011 + 1.0,
            "{pos} vs {truth}"
        );
    }
    assert!(b.m.drives().iter().all(|d| d.tpdo1_count > 90));
}

#[test]
fn heartbeat_loss_is_detected_and_stops_the_base() {
    let mut b = Bus::product();
    b.start();
    b.m.enable();
    b.run_until(2000, enabled);
    b.m.set_target_velocities([50_000; 4]);
    b.run(500);
    b.drives[2].set_heartbeat_stopped(true);
    let t = b.run_until(200, |b| b.m.first_fault().is_some());
    println!("heartbeat loss detected after {t:?}");
    // consumer 50 ms after the last heartbeat (sent every 20 ms): detection within 50..72 ms
    assert!(t <= Duration::from_millis(72), "{t:?}");
    assert_eq!(
        b.m.first_fault(),
        Some((nodes()[2], DriveFault::HeartbeatLost))
    );
    assert!(b.m.drives()[2].heartbeat_lost());
    // every drive quick-stops and stands still
    b.run(500);
    for d in &b.drives {
        assert_eq!(d.velocity_actual(), 0);
        assert_ne!(d.state(), State::OperationEnabled);
    }
    // fault_reset does not clear a heartbeat that is still missing
    assert!(!b.m.fault_reset());
    b.drives[2].set_heartbeat_stopped(false);
    b.run(50);
    assert!(b.m.fault_reset());
    b.run_until(1000, enabled);
}

#[test]
fn bus_silence_is_a_heartbeat_loss() {
    let mut b = Bus::product();
    b.start();
    b.m.enable();
    b.run_until(2000, enabled);
    b.drives[0].set_bus_silent(true);
    b.run_until(200, |b| {
        b.m.first_fault() == Some((nodes()[0], DriveFault::HeartbeatLost))
    });
}

#[test]
fn emcy_is_decoded_latched_and_reset() {
    let mut b = Bus::product();
    b.start();
    b.m.enable();
    b.run_until(2000, enabled);
    b.m.set_target_velocities([20_000; 4]);
    b.run(300);
    b.drives[1].inject_fault(0x2310);
    b.run_until(50, |b| b.m.first_fault().is_some());
    let emcy = b
        .events
        .iter()
        .find_map(|(_, e)| match e {
            MasterEvent::Emcy { node, emcy } => Some((*node, *emcy)),
            _ => None,
        })
        .unwrap();
    assert_eq!(emcy.0, nodes()[1]);
    assert_eq!(emcy.1.error_code, 0x2310);
    assert_eq!(emcy.1.text(), "continuous over-current (motor side)");
    assert_eq!(
        b.m.first_fault(),
        Some((nodes()[1], DriveFault::Emcy { error_code: 0x2310 }))
    );
    b.run(300);
    assert_eq!(b.drives[1].state(), State::Fault);
    for d in &b.drives {
        assert_eq!(d.velocity_actual(), 0, "the whole base stops");
    }
    // on request: the two-step fault reset brings everything back
    b.m.fault_reset();
    let t = b.run_until(1000, enabled);
    println!("back to operation enabled {t:?} after fault reset");
    assert!(b
        .events
        .iter()
        .any(|(_, e)| matches!(e, MasterEvent::Emcy { emcy, .. } if emcy.error_code == 0)));
    b.run(1000);
    assert_eq!(b.drives[1].velocity_actual(), 20_000);
}

#[test]
fn quick_stop_and_resume() {
    let mut b = Bus::product();
    b.start();
    b.m.enable();
    b.run_until(2000, enabled);
    b.m.set_target_velocities([30_000; 4]);
    b.run(500);
    b.m.quick_stop();
    b.run_until(100, |b| {
        b.drives
            .iter()
            .all(|d| d.state() == State::QuickStopActive || d.state() == State::SwitchOnDisabled)
    });
    b.run(300);
    assert!(b.drives.iter().all(|d| d.velocity_actual() == 0));
    assert!(
        b.m.first_fault().is_none(),
        "a requested stop is not a fault"
    );
    b.m.enable();
    b.run_until(1000, enabled);
    assert!(
        b.drives.iter().all(|d| d.target_velocity() == 0),
        "targets were cleared by the stop"
    );
}

#[test]
fn boot_timeout_and_sdo_abort_fail_the_drive() {
    let mut b = Bus::product();
    b.drives[3].set_bus_silent(true);
    b.start();
    b.run(2100);
    assert_eq!(
        b.m.first_fault(),
        Some((nodes()[3], DriveFault::BootTimeout))
    );
    assert_eq!(b.m.drives()[3].phase, DrivePhase::Failed);
    assert!(!b.m.is_started(), "no NMT start without every drive");

    let mut cfg = MasterConfig::new(nodes());
    cfg.mode_of_operation = 1; // profile position: the velocity drive refuses it
    let mut b = Bus::new(MappingDefaults::Product, cfg);
    b.start();
    b.run(100);
    match b.m.first_fault() {
        Some((
            _,
            DriveFault::SdoAbort {
                index: 0x6060,
                subindex: 0,
                code,
            },
        )) => {
            assert_eq!(code, protocol::can::sdo::AbortCode::InvalidValue)
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn unanswered_sdo_times_out_after_retries() {
    let mut b = Bus::product();
    b.drop_id = Some(0x582); // node 2's SDO answers are lost
    b.start();
    let t = b.run_until(1000, |b| b.m.first_fault().is_some());
    // first request + 2 retries, each timing out after > 100 ms (checked every 1 ms tick)
    assert!(
        t > Duration::from_millis(300) && t <= Duration::from_millis(305),
        "{t:?}"
    );
    match b.m.first_fault() {
        Some((
            n,
            DriveFault::SdoTimeout {
                index: 0x1000,
                subindex: 0,
            },
        )) => assert_eq!(n, nodes()[1]),
        other => panic!("{other:?}"),
    }
    assert_eq!(b.m.drives()[1].phase, DrivePhase::Failed);
}

#[test]
fn config_sequence_is_the_cia301_remapping_procedure() {
    let cfg = MasterConfig::new(nodes());
    let n = nodes()[0];
    let all: Vec<_> = (0..).map_while(|i| config_step(&cfg, n, i)).collect();
    // first the identity (0x1000, 0x1018:01..04), read before anything is written
    assert_eq!(
        all[..5],
        IdentityObject::ALL.map(ConfigOp::ReadIdentity)[..],
        "{all:?}"
    );
    // then the heartbeat, 0x6502 read, the mode chosen (CSV here: no 0x6502 known), with
    // CSV's 0x60C2:01/02 (10 ms: 10 x 10^-3 s) each written and read back
    use protocol::can::sdo::Expedited as E;
    let opt = |index, subindex, data, verify| ConfigOp::Optional {
        index,
        subindex,
        data,
        verify,
    };
    assert_eq!(all[6], ConfigOp::ReadSupportedModes);
    assert_eq!(
        all[7],
        ConfigOp::Write {
            index: 0x6060,
            subindex: 0,
            data: E::from_i8(9)
        }
    );
    assert_eq!(all[8], opt(0x60C2, 1, E::from_u8(10), false));
    assert_eq!(all[9], opt(0x60C2, 1, E::from_u8(10), true));
    assert_eq!(all[10], opt(0x60C2, 2, E::from_i8(-3), false));
    assert_eq!(all[11], opt(0x60C2, 2, E::from_i8(-3), true));
    // a drive with profile velocity only: 0x6083, 0x6084 instead, and 3 read back at the end
    let pv: Vec<_> = (0..)
        .map_while(|i| config_step_for(&cfg, n, Some(0x4), i))
        .collect();
    assert_eq!(pv.len(), all.len());
    assert_eq!(pv[8], opt(0x6083, 0, E::from_u32(300_000), false));
    assert_eq!(pv[11], opt(0x6084, 0, E::from_u32(300_000), true));
    assert_eq!(
        *pv.last().unwrap(),
        ConfigOp::Expect {
            index: 0x6061,
            subindex: 0,
            value: 3
        }
    );
    // the rest as before: heartbeat, mode, the mapping, ...
    let steps: Vec<_> = [all[5], all[7]]
        .into_iter()
        .chain(all[12..].iter().copied())
        .collect();
    // heartbeat, mode; RPDO1 and TPDO1: 5 + 2 entries; TPDO2: 5 + 1 entry; RPDO timeout;
    // the silent-master protection (0x1016:01, 0x6007, 0x605A, 0x6085, each written and read
    // back); mode read-back
    assert_eq!(steps.len(), 2 + 7 + 7 + 6 + 1 + 8 + 1);
    let consumer = 127u32 << 16 | 100;
    assert_eq!(
        steps[23],
        ConfigOp::Optional {
            index: 0x1016,
            subindex: 1,
            data: protocol::can::sdo::Expedited::from_u32(consumer),
            verify: false
        }
    );
    assert!(matches!(
        steps[26],
        ConfigOp::Optional {
            index: 0x6007,
            verify: true,
            ..
        }
    ));
    assert_eq!(
        steps[22],
        ConfigOp::Write {
            index: 0x1400,
            subindex: 5,
            data: protocol::can::sdo::Expedited::from_u16(100)
        }
    );
    // RPDO1: invalidate, clear, 2 entries, count, type, validate
    let w = |index, subindex, data| ConfigOp::Write {
        index,
        subindex,
        data,
    };
    assert_eq!(steps[2], w(0x1400, 1, E::from_u32(0x8000_0201)));
    assert_eq!(steps[3], w(0x1600, 0, E::from_u8(0)));
    assert_eq!(steps[4], w(0x1600, 1, E::from_u32(0x6040_0010)));
    assert_eq!(steps[5], w(0x1600, 2, E::from_u32(0x60FF_0020)));
    assert_eq!(steps[6], w(0x1600, 0, E::from_u8(2)));
    // synchronous RPDO1: the drive acts on the SYNC after reception (all wheels at once)
    assert_eq!(steps[7], w(0x1400, 2, E::from_u8(1)));
    assert_eq!(steps[8], w(0x1400, 1, E::from_u32(0x201)));
    assert_eq!(
        *steps.last().unwrap(),
        ConfigOp::Expect {
            index: 0x6061,
            subindex: 0,
            value: 9
        }
    );
}

#[test]
fn interpolation_time_period_of_the_base_cycle() {
    assert_eq!(interpolation_time_period(10_000), (10, -3));
    assert_eq!(interpolation_time_period(1_000_000), (100, -2));
    assert_eq!(interpolation_time_period(250), (250, -6));
    assert_eq!(interpolation_time_period(2_500), (250, -5));
    assert_eq!(choose_mode(9, Some(0x104)), 9);
    assert_eq!(choose_mode(9, Some(0x4)), 3);
    assert_eq!(
        choose_mode(3, Some(0x104)),
        3,
        "the configured mode where supported"
    );
    assert_eq!(choose_mode(3, Some(0x100)), 9);
    assert_eq!(choose_mode(9, None), 9);
    assert_eq!(
        choose_mode(9, Some(0x1)),
        9,
        "neither: the 0x6060 write will say"
    );
    assert_eq!(
        choose_mode(1, Some(0x104)),
        1,
        "not a velocity mode: as configured"
    );
}

/// Issue 15: a drive without cyclic synchronous velocity (the scenario's
/// `supported_drive_modes = 0x4`) gets profile velocity with 0x6083 / 0x6084 from the
/// configuration, written and read back; the others CSV with 0x60C2 = the base cycle; and the
/// base drives: every wheel tracks its target.
#[test]
fn a_drive_without_csv_runs_in_profile_velocity_with_the_configured_ramps() {
    let drives = drives_of_scenario("[drives.front_right]\nsupported_drive_modes = 0x4\n");
    let mut cfg = MasterConfig::new(nodes());
    cfg.profile_acceleration = 250_000;
    cfg.profile_deceleration = 280_000;
    let mut b = Bus::new(MappingDefaults::Product, cfg);
    b.drives = drives;
    b.start();
    b.m.enable();
    b.run_until(3000, enabled);
    let chosen: Vec<_> = b
        .events
        .iter()
        .filter_map(|(_, e)| match e {
            MasterEvent::ModeChosen {
                node,
                mode,
                supported,
            } => Some((node.get(), *mode, *supported)),
            _ => None,
        })
        .collect();
    println!("modes chosen: {chosen:?}");
    assert_eq!(
        chosen,
        [
            (1, 9, Some(0x104)),
            (2, 3, Some(0x4)),
            (3, 9, Some(0x104)),
            (4, 9, Some(0x104))
        ]
    );
    assert_eq!(b.m.drives()[1].mode, Some(3));
    assert_eq!(b.m.drives()[1].supported_modes, Some(0x4));
    assert_eq!(b.drives[1].mode_of_operation(), 3);
    assert_eq!(b.drives[1].od_read(0x6083, 0).unwrap().as_u32(), 250_000);
    assert_eq!(b.drives[1].od_read(0x6084, 0).unwrap().as_u32(), 280_000);
    assert_eq!(b.drives[0].mode_of_operation(), 9);
    assert_eq!(b.drives[0].od_read(0x60C2, 1).unwrap().as_u32(), 10);
    assert_eq!(b.drives[0].od_read(0x60C2, 2).unwrap().as_i32() as i8, -3);
    let v = [20_000, -20_000, 20_000, -20_000];
    b.m.set_target_velocities(v);
    let t = b.run_until(1000, |b| {
        (0..4).all(|i| b.m.drives()[i].velocity_actual == v[i])
    });
    println!("every wheel at its target {t:?} after the command (TPDO1 velocity actual equal)");
    b.run(500);
    for (i, d) in b.drives.iter().enumerate() {
        assert_eq!(d.velocity_actual(), v[i], "drive {}", i + 1);
    }
    assert!(b.m.first_fault().is_none());
}

/// A drive without 0x6502 keeps the configured mode, with a warning.
#[test]
fn a_drive_without_0x6502_keeps_the_configured_mode_with_a_warning() {
    let mut b = Bus::product();
    let mut c = DriveConfig::new(nodes()[2]);
    c.supported_modes = None;
    b.drives[2] = Drive::new(c);
    b.start();
    b.m.enable();
    b.run_until(3000, enabled);
    assert_eq!(
        b.count(|e| matches!(e, MasterEvent::OptionalSkipped { index: 0x6502, .. })),
        1
    );
    assert!(b.events.iter().any(|(_, e)| *e
        == MasterEvent::ModeChosen {
            node: nodes()[2],
            mode: 9,
            supported: None
        }));
    assert_eq!(b.drives[2].mode_of_operation(), 9);
    assert_eq!(b.m.drives()[2].mode, Some(9));
}

/// The rule for optional objects holds for the mode's own: a CSV drive without 0x60C2 is
/// configured with a warning for each of its sub-indices, and boots.
#[test]
fn a_csv_drive_without_0x60c2_is_configured_with_a_warning() {
    let mut b = Bus::product();
    let mut c = DriveConfig::new(nodes()[0]);
    c.without_interpolation_period = true;
    b.drives[0] = Drive::new(c);
    b.start();
    b.m.enable();
    b.run_until(3000, enabled);
    let skipped: Vec<_> = b
        .events
        .iter()
        .filter_map(|(_, e)| match e {
            MasterEvent::OptionalSkipped {
                node,
                index: 0x60C2,
                subindex,
            } => Some((node.get(), *subindex)),
            _ => None,
        })
        .collect();
    assert_eq!(skipped, [(1, 1), (1, 2)]);
    assert_eq!(b.drives[0].mode_of_operation(), 9);
    assert!(b.m.first_fault().is_none());
}

#[test]
fn identity_off_reads_nothing() {
    let mut cfg = MasterConfig::new(nodes());
    cfg.identity_check = IdentityCheck::Off;
    let n = nodes()[0];
    assert!((0..)
        .map_while(|i| config_step(&cfg, n, i))
        .all(|op| !matches!(op, ConfigOp::ReadIdentity(_))));
    let mut b = Bus::new(MappingDefaults::Product, cfg);
    b.start();
    b.m.enable();
    b.run_until(2000, enabled);
    assert_eq!(b.m.drives()[0].identity, Identity::default());
}

/// Four virtual drives from a scenario's `[drives]` section (the sim's own mapping of it).
fn drives_of_scenario(toml: &str) -> Vec<Drive> {
    let sc = moca_scenario::Scenario::from_toml_str(
        &format!("{toml}\n[arm]\nq = [0.0, -0.3, 0.0, -2.0, 0.0, 1.9, 0.785]\n"),
        "test-scenario.toml",
    )
    .unwrap();
    sim::runner::drive_configs(&sim::runner::BaseConfig::new("vcan0"), &sc)
        .into_iter()
        .map(Drive::new)
        .collect()
}

fn identity_bus(drives: Vec<Drive>, check: IdentityCheck) -> Bus {
    let mut cfg = MasterConfig::new(nodes());
    cfg.identity_check = check;
    // the configuration: every drive 0x29C's product 7 revision 2.1, serials 1001..1004
    cfg.identity = [1001, 1002, 1003, 1004].map(|sn| Identity {
        device_type: Some(0x0002_0192),
        vendor_id: Some(0x29C),
        product_code: Some(7),
        revision: Some(0x0002_0001),
        serial_number: Some(sn),
    });
    let mut b = Bus::new(MappingDefaults::Product, cfg);
    b.drives = drives;
    b
}

const SCENARIO_DRIVES: &str =
    "[drives]\nvendor_id = 0x29C\nproduct_code = 7\nrevision = 0x00020001\n\
    [drives.front_left]\nserial_number = 1001\n[drives.front_right]\nserial_number = 1002\n\
    [drives.rear_left]\nserial_number = 1003\n[drives.rear_right]\nserial_number = 1004\n";

/// Issue 15: the identity of every drive is read at configuration (0x1000, 0x1018:01..04) and
/// reported (event and drive status); with the configured identity, strict boots.
#[test]
fn strict_identity_check_boots_the_drives_it_was_told_of_and_reports_what_it_read() {
    let mut b = identity_bus(drives_of_scenario(SCENARIO_DRIVES), IdentityCheck::Strict);
    b.start();
    b.m.enable();
    let t = b.run_until(3000, enabled);
    println!("strict identity check: operation enabled after {t:?}");
    for (k, d) in b.m.drives().iter().enumerate() {
        let want = Identity {
            device_type: Some(0x0002_0192),
            vendor_id: Some(0x29C),
            product_code: Some(7),
            revision: Some(0x0002_0001),
            serial_number: Some(1001 + k as u32),
        };
        assert_eq!(d.identity, want);
        assert!(b.events.iter().any(|(_, e)| *e
            == MasterEvent::Identity {
                node: d.node,
                identity: want
            }));
    }
    assert_eq!(
        b.count(|e| matches!(e, MasterEvent::IdentityMismatch { .. })),
        0
    );
}

/// Issue 15: a swapped cable (the scenario's `swap_identities`: the drives at node-ids 1 and 2
/// have each other's identity). Strict: start-up refused (no NMT start), each of the two
/// drives failed with the mismatch named: node, object, expected, found.
#[test]
fn swapped_cables_are_refused_in_strict_with_the_mismatch_named() {
    let toml = SCENARIO_DRIVES.replace(
        "[drives]\n",
        "[drives]\nswap_identities = [\"front_left\", \"front_right\"]\n",
    );
    let mut b = identity_bus(drives_of_scenario(&toml), IdentityCheck::Strict);
    b.start();
    b.m.enable();
    b.run(1000);
    assert!(!b.m.is_started(), "start-up refused");
    assert!(b
        .drives
        .iter()
        .all(|d| d.nmt_state() != protocol::can::nmt::NmtState::Operational));
    let faults: Vec<_> = b
        .events
        .iter()
        .filter_map(|(_, e)| match e {
            MasterEvent::Fault { node, fault } => Some((node.get(), *fault)),
            _ => None,
        })
        .collect();
    println!("swapped cables: {faults:?}");
    assert_eq!(
        faults,
        [
            (
                1,
                DriveFault::IdentityMismatch {
                    object: IdentityObject::SerialNumber,
                    expected: 1001,
                    found: 1002
                }
            ),
            (
                2,
                DriveFault::IdentityMismatch {
                    object: IdentityObject::SerialNumber,
                    expected: 1002,
                    found: 1001
                }
            )
        ]
    );
    assert_eq!(b.m.drives()[0].phase, DrivePhase::Failed);
    assert_eq!(b.m.drives()[2].phase, DrivePhase::Configured);
    // the same cables with "warn": a warning each, and the base starts
    let mut b = identity_bus(drives_of_scenario(&toml), IdentityCheck::Warn);
    b.start();
    b.m.enable();
    b.run_until(3000, enabled);
    let warned: Vec<_> = b
        .events
        .iter()
        .filter_map(|(_, e)| match e {
            MasterEvent::IdentityMismatch {
                node,
                object,
                expected,
                found,
            } => Some((node.get(), *object, *expected, *found)),
            _ => None,
        })
        .collect();
    assert_eq!(
        warned,
        [
            (1, IdentityObject::SerialNumber, 1001, 1002),
            (2, IdentityObject::SerialNumber, 1002, 1001)
        ]
    );
    assert!(b.m.first_fault().is_none());
}

/// A vendor's drive without the identity's sub-indices 2..4 (only the mandatory vendor-id):
/// in "warn" each is skipped with a warning; in "strict" one the configuration expects is a
/// start-up error naming the object.
#[test]
fn a_drive_without_identity_sub_objects_warns_unless_strict_expects_them() {
    let mut cfg = MasterConfig::new(nodes());
    cfg.identity_check = IdentityCheck::Warn;
    let mut b = Bus::new(MappingDefaults::Product, cfg);
    for d in &mut b.drives {
        let mut c = *d.config();
        c.without_identity_details = true;
        *d = Drive::new(c);
    }
    b.start();
    b.m.enable();
    b.run_until(3000, enabled);
    let skipped = b.count(|e| {
        matches!(
            e,
            MasterEvent::OptionalSkipped {
                index: 0x1018,
                subindex: 2..=4,
                ..
            }
        )
    });
    assert_eq!(skipped, 3 * 4);
    assert_eq!(b.m.drives()[0].identity.vendor_id, Some(0));
    assert_eq!(b.m.drives()[0].identity.serial_number, None);

    let mut cfg = MasterConfig::new(nodes());
    cfg.identity_check = IdentityCheck::Strict;
    cfg.identity[3].serial_number = Some(4);
    let mut b = Bus::new(MappingDefaults::Product, cfg);
    let mut c = *b.drives[3].config();
    c.without_identity_details = true;
    b.drives[3] = Drive::new(c);
    b.start();
    b.run(500);
    assert!(!b.m.is_started());
    assert_eq!(
        b.m.first_fault(),
        Some((
            nodes()[3],
            DriveFault::SdoAbort {
                index: 0x1018,
                subindex: 4,
                code: protocol::can::sdo::AbortCode::NoSubindex
            }
        ))
    );
}

#[test]
fn unknown_and_malformed_frames_are_counted() {
    let mut m = CanopenMaster::new(MasterConfig::new(nodes()));
    assert!(m.on_frame(0x100, &[1, 2, 3], Duration::ZERO).is_empty()); // TIME
    assert!(m.on_frame(0x381, &[0; 8], Duration::ZERO).is_empty()); // TPDO3
    assert!(m.on_frame(0x181, &[0; 3], Duration::ZERO).is_empty()); // short TPDO1
    assert!(m.on_frame(0x701, &[0x42], Duration::ZERO).is_empty()); // bad NMT state
    assert_eq!(m.unknown_frames(), 2);
    assert_eq!(m.malformed_frames(), 2);
    assert!(m.cycle(Duration::ZERO).is_empty(), "no PDOs before start");
}

#[test]
fn drives_stop_when_the_master_stops_cycling() {
    // The RPDO timer off: the master's heartbeat is what the drives watch here.
    let mut cfg = MasterConfig::new(nodes());
    cfg.rpdo_timeout_ms = 0;
    let mut b = Bus::new(MappingDefaults::Product, cfg);
    b.start();
    b.m.enable();
    b.run_until(2000, enabled);
    b.m.set_target_velocities([40_000; 4]);
    b.run(1000);
    assert!(b.drives.iter().all(|d| d.velocity_actual() == 40_000));
    // the bridge's loop hangs: no more SYNC/RPDO (ticks go on, as drives' clocks do)
    let t0 = b.t;
    let mut still_at = [None; 4];
    for _ in 0..300 {
        let mut from_drives = vec![];
        for d in &mut b.drives {
            from_drives.extend(d.tick(b.t, 0.001));
        }
        b.deliver(vec![], from_drives);
        b.t += Duration::from_millis(1);
        for (k, d) in b.drives.iter().enumerate() {
            if still_at[k].is_none() && d.velocity_actual() == 0 {
                still_at[k] = Some(b.t - t0);
            }
        }
    }
    // 100 ms consumer + 40 000 counts/s on the 300 000 counts/s^2 quick-stop ramp (0x6085)
    println!("master silent: wheels still after {still_at:?}");
    // The master's heartbeat stopped with its loop (SIGKILL, a crash): every drive's consumer
    // (0x1016:01, 100 ms) fires and 0x6007 = quick stop brakes it on the quick-stop ramp (EMCY
    // 0x8130). The RPDO timer (0x1400:05) is the second line: a master whose heartbeat runs on
    // while its cycle hangs, the next test.
    for d in &b.drives {
        assert!(
            matches!(d.state(), State::QuickStopActive | State::SwitchOnDisabled),
            "{:?} after {:?}",
            d.state(),
            b.t - t0
        );
        assert_eq!(d.velocity_actual(), 0);
    }
    for t in still_at {
        let t = t.expect("stopped");
        assert!(t <= Duration::from_millis(100 + 134 + 5), "{t:?}");
    }
    assert!(matches!(
        b.m.first_fault(),
        Some((_, DriveFault::Emcy { error_code: 0x8130 }))
    ));
}

#[test]
fn drives_stop_when_the_master_cycle_hangs_but_its_heartbeat_runs_on() {
    let mut b = Bus::product();
    b.start();
    b.m.enable();
    b.run_until(2000, enabled);
    b.m.set_target_velocities([40_000; 4]);
    b.run(1000);
    // the master still ticks (heartbeat) but sends no SYNC/RPDO
    let t0 = b.t;
    for _ in 0..150 {
        let to_drives: Vec<_> = b.m.tick(b.t).into_iter().collect();
        let mut from_drives = vec![];
        for d in &mut b.drives {
            from_drives.extend(d.tick(b.t, 0.001));
        }
        b.deliver(to_drives, from_drives);
        b.t += Duration::from_millis(1);
    }
    for d in &b.drives {
        assert_eq!(d.state(), State::Fault, "RPDO timeout after {:?}", b.t - t0);
        assert_eq!(d.fault_code(), 0x8250);
    }
}

#[test]
fn random_frames_never_panic_the_master() {
    // 200 000 random frames (identifiers biased to the drives') into a running master.
    let mut b = Bus::product();
    b.start();
    b.m.enable();
    b.run_until(2000, enabled);
    let mut s = 0x0F1E_2D3C_4B5A_6978u64;
    let mut next = || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        s
    };
    let ids = [
        0x181u16, 0x281, 0x581, 0x701, 0x081, 0x182, 0x702, 0x000, 0x080,
    ];
    for i in 0..200_000u32 {
        let r = next();
        let id = if r & 1 == 0 {
            ids[(r >> 1) as usize % ids.len()]
        } else {
            ((r >> 8) & 0x7FF) as u16
        };
        let len = ((r >> 24) % 9) as usize;
        let data = next().to_le_bytes();
        let out = b.m.on_frame(id, &data[..len], b.t);
        assert!(out.iter().all(|f| f.classify().is_ok()));
        if i % 64 == 0 {
            let out = b.m.tick(b.t);
            assert!(out.iter().all(|f| f.classify().is_ok()));
            let out = b.m.cycle(b.t);
            assert!(out.iter().all(|f| f.classify().is_ok()));
            b.t += Duration::from_millis(1);
        }
        while b.m.pop_event().is_some() {}
    }
    println!(
        "master fuzz: 200000 frames, {} unknown, {} malformed",
        b.m.unknown_frames(),
        b.m.malformed_frames()
    );
    assert!(b.m.unknown_frames() > 0 && b.m.malformed_frames() > 0);
}

#[test]
fn a_drive_without_the_master_watch_objects_is_configured_with_a_warning_for_each() {
    let mut b = Bus::product();
    let mut c = DriveConfig::new(nodes()[1]);
    c.without_master_watch = true;
    b.drives[1] = Drive::new(c);
    b.start();
    b.m.enable();
    b.run_until(3000, enabled);
    let skipped: Vec<(u8, u16)> = b
        .events
        .iter()
        .filter_map(|(_, e)| match e {
            MasterEvent::OptionalSkipped { node, index, .. } => Some((node.get(), *index)),
            _ => None,
        })
        .collect();
    assert_eq!(
        skipped,
        [
            (nodes()[1].get(), 0x1016),
            (nodes()[1].get(), 0x6007),
            (nodes()[1].get(), 0x6085)
        ],
        "each missing object skipped once (write and read-back together)"
    );
    assert!(b.m.first_fault().is_none());
    // the others watch the master
    assert_eq!(b.drives[0].od_read(0x6007, 0).unwrap().as_u32(), 3);
}

/// Issue 15: a drive that reboots mid-run (a brown-out: the sim's `Drive::reboot`, every object
/// back at its power-on default, then the boot-up message) is detected by its boot-up message,
/// latched (the base stops), configured again at once with the full SDO configuration, started
/// alone, and re-enabled by `fault_reset` (the resume); before, it latched a fault no reset
/// cleared.
#[test]
fn a_drive_that_reboots_mid_run_is_configured_again_and_re_enabled_on_reset() {
    let mut b = Bus::product();
    b.run(5);
    b.start();
    b.m.enable();
    b.run_until(2000, enabled);
    b.m.set_target_velocities([1000, 1000, 1000, 1000]);
    b.run(100);
    let sdo_before = b.frames;
    let writes = |b: &Bus| b.count(|e| matches!(e, MasterEvent::Configured(_)));
    let configured_before = writes(&b);
    assert_eq!(configured_before, 4);
    // Drive 3 loses power and comes back: its heartbeat producer, PDO mapping, consumer,
    // 0x6007, mode of operation are all back at their defaults.
    b.drives[2].reboot();
    assert_eq!(b.drives[2].mode_of_operation(), 0);
    let t = b.run_until(100, |b| {
        b.events
            .iter()
            .any(|(_, e)| *e == MasterEvent::Rebooted(NodeId::new(3).unwrap()))
    });
    println!("reboot detected after {t:?}");
    assert_eq!(
        b.m.drives()[2].fault,
        Some(DriveFault::Rebooted),
        "{:?}",
        b.m.drives()[2]
    );
    // Every drive is stopped while one is faulted: no target goes out.
    b.run(50);
    assert!(b.m.drives().iter().all(|d| d.target_sent == 0));
    // Configured again (one more Configured event, from node 3) and started alone.
    b.run_until(2000, |b| {
        b.m.drives()[2].phase == DrivePhase::Operational
            && b.drives[2].nmt_state() == protocol::can::nmt::NmtState::Operational
    });
    assert_eq!(writes(&b), configured_before + 1);
    assert!(b.frames > sdo_before);
    // The configuration is the master's again, not the power-on defaults.
    assert_eq!(
        b.drives[2].mode_of_operation(),
        b.m.config().mode_of_operation
    );
    assert!(b.drives[2].heartbeat_ms() > 0);
    // Still latched until the reset; then back to operation enabled and following.
    b.run(100);
    assert_eq!(b.m.drives()[2].fault, Some(DriveFault::Rebooted));
    assert!(!b.m.all_operation_enabled());
    assert!(b.m.fault_reset());
    b.m.enable();
    b.run_until(2000, enabled);
    b.run(50);
    assert!(b.m.drives().iter().all(|d| d.target_sent == 1000));
    assert_eq!(b.drives[2].target_velocity(), 1000);
}

/// A fault reset before the rebooted drive is configured again does not clear it.
#[test]
fn a_rebooted_drive_is_not_cleared_before_it_is_configured_again() {
    let mut b = Bus::product();
    b.run(5);
    b.start();
    b.m.enable();
    b.run_until(2000, enabled);
    // Its SDO answers are lost: the configuration cannot finish.
    b.drop_id = Some(0x582);
    b.drives[1].reboot();
    b.run_until(100, |b| b.m.drives()[1].fault == Some(DriveFault::Rebooted));
    assert!(matches!(b.m.drives()[1].phase, DrivePhase::Configuring(_)));
    assert!(!b.m.fault_reset());
    assert_eq!(b.m.drives()[1].fault, Some(DriveFault::Rebooted));
}

#[test]
fn emcy_severity_follows_the_code_and_the_error_register() {
    use protocol::can::emcy::{EmcyRepr, EmcySeverity, ErrorRegister};
    let e = |code, reg| {
        EmcyRepr {
            error_code: code,
            error_register: ErrorRegister(reg),
            vendor: [0; 5],
        }
        .severity()
    };
    assert_eq!(e(0x0000, 0x00), EmcySeverity::Reset);
    // CAN-state codes with only the generic / communication bits: warnings
    assert_eq!(e(0x8120, 0x11), EmcySeverity::Warning);
    assert_eq!(e(0x8110, 0x10), EmcySeverity::Warning);
    assert_eq!(e(0x8140, 0x00), EmcySeverity::Warning);
    // the same code with another register bit (voltage, device profile): a fault
    assert_eq!(e(0x8120, 0x15), EmcySeverity::Fault);
    assert_eq!(e(0x8120, 0x31), EmcySeverity::Fault);
    // other codes, whatever the register
    assert_eq!(e(0x8130, 0x10), EmcySeverity::Fault);
    assert_eq!(e(0x8210, 0x11), EmcySeverity::Fault);
    assert_eq!(e(0x2310, 0x03), EmcySeverity::Fault);
    assert_eq!(e(0x3220, 0x00), EmcySeverity::Fault);
}

#[test]
fn an_emcy_warning_is_counted_and_does_not_stop_the_base() {
    let mut b = Bus::product();
    b.start();
    b.m.enable();
    b.run_until(2000, enabled);
    b.m.set_target_velocities([20_000; 4]);
    b.run(300);
    for _ in 0..3 {
        b.drives[2].inject_warning(0x8120); // CAN error passive
        b.run(50);
    }
    let warnings: Vec<u32> = b
        .events
        .iter()
        .filter_map(|(_, e)| match e {
            MasterEvent::EmcyWarning { node, emcy, count } if *node == nodes()[2] => {
                assert_eq!(emcy.error_code, 0x8120);
                Some(*count)
            }
            _ => None,
        })
        .collect();
    println!("EMCY warnings reported: {warnings:?}");
    assert_eq!(warnings, [1, 2, 3]);
    assert_eq!(b.m.drives()[2].emcy_warnings, 3);
    assert_eq!(b.m.first_fault(), None, "a warning latches nothing");
    assert!(!b.m.drives()[2].emcy_active);
    assert_eq!(b.count(|e| matches!(e, MasterEvent::Emcy { .. })), 0);
    assert_eq!(
        b.count(|e| matches!(e, MasterEvent::ErrorHistory { .. })),
        0,
        "no history read for a warning"
    );
    b.run(500);
    assert!(enabled(&b));
    for d in &b.drives {
        assert_eq!(d.velocity_actual(), 20_000, "the base runs on");
    }
}

#[test]
fn a_fault_emcy_stops_the_base_and_its_error_history_is_read_and_reported() {
    let mut b = Bus::product();
    b.start();
    b.m.enable();
    b.run_until(2000, enabled);
    b.m.set_target_velocities([20_000; 4]);
    b.run(300);
    // an earlier warning, then the fault: both in the drive's 0x1003, the fault newest
    b.drives[1].inject_warning(0x8110);
    b.run(20);
    assert_eq!(b.m.first_fault(), None);
    b.drives[1].inject_fault(0x2310);
    let t = b.run_until(50, |b| b.m.first_fault().is_some());
    let t_hist = b.run_until(100, |b| {
        b.count(|e| matches!(e, MasterEvent::ErrorHistory { .. })) > 0
    });
    let (node, h) = b
        .events
        .iter()
        .find_map(|(_, e)| match e {
            MasterEvent::ErrorHistory { node, history } => Some((*node, *history)),
            _ => None,
        })
        .unwrap();
    println!(
        "fault latched {t:?} after the EMCY; 0x1003 read {t_hist:?} later: count {} codes {:04X?} {:?}",
        h.count,
        h.codes().collect::<Vec<_>>(),
        h.outcome
    );
    assert_eq!(node, nodes()[1]);
    assert_eq!(h.outcome, HistoryOutcome::Complete);
    assert_eq!(h.count, 2);
    assert_eq!(h.codes().collect::<Vec<_>>(), [0x2310, 0x8110]);
    assert_eq!(b.m.drives()[1].error_history, Some(h));
    assert_eq!(
        b.m.first_fault(),
        Some((nodes()[1], DriveFault::Emcy { error_code: 0x2310 }))
    );
    b.run(300);
    for d in &b.drives {
        assert_eq!(d.velocity_actual(), 0, "the whole base stops");
    }
    assert_eq!(b.m.malformed_frames(), 0);
    // the read does not disturb the reset: back to operation enabled
    b.m.fault_reset();
    b.run_until(1000, enabled);
}

#[test]
fn an_unanswered_error_history_read_times_out_and_is_reported() {
    let mut b = Bus::product();
    b.start();
    b.m.enable();
    b.run_until(2000, enabled);
    // the drive's SDO answers are lost on the way (0x580 + 4)
    b.drop_id = Some(0x584);
    b.drives[3].inject_fault(0x4310);
    b.run_until(1000, |b| {
        b.count(|e| matches!(e, MasterEvent::ErrorHistory { .. })) > 0
    });
    let h = b.m.drives()[3].error_history.unwrap();
    println!("unanswered 0x1003 read: {:?}", h.outcome);
    assert_eq!(h.outcome, HistoryOutcome::TimedOut);
    assert_eq!(h.read, 0);
}

/// Issue 15: the e-stop cuts the motor power; the drives fault with under-voltage (0x3220) and
/// cannot be reset until it is back. The reset is retried with a backoff (1 s, 2 s, 4 s, ...
/// at most 10 s), each retry reported; once the power is back the next retry clears it.
#[test]
fn a_fault_reset_without_motor_power_is_retried_with_backoff_until_the_power_is_back() {
    use protocol::can::cia402::Statusword;
    let mut b = Bus::product();
    b.start();
    b.m.enable();
    b.run_until(2000, enabled);
    b.m.set_target_velocities([20_000; 4]);
    b.run(300);
    for d in &mut b.drives {
        d.set_motor_power(false);
    }
    b.run_until(50, |b| b.m.first_fault().is_some());
    b.run(300);
    for (k, d) in b.m.drives().iter().enumerate() {
        assert_eq!(b.drives[k].state(), State::Fault);
        assert_eq!(b.drives[k].fault_code(), 0x3220);
        let sw = d.statusword.unwrap();
        assert_eq!(
            sw & Statusword::VOLTAGE_ENABLED,
            0,
            "bit 4 clear: no voltage"
        );
        assert_ne!(sw & Statusword::REMOTE, 0, "bit 9 set: remote");
    }
    // the resume: the reset is tried, and retried while the power is off
    let t0 = b.t;
    assert!(!b.m.fault_reset(), "a drive in fault is not free of it yet");
    b.run(3500);
    let retries: Vec<(Duration, u32, u32, bool)> = b
        .events
        .iter()
        .filter_map(|(t, e)| match e {
            MasterEvent::FaultResetRetry {
                node,
                attempt,
                next_in_ms,
                voltage_enabled,
            } if *node == nodes()[0] => Some((*t - t0, *attempt, *next_in_ms, *voltage_enabled)),
            _ => None,
        })
        .collect();
    println!("retries while the power is off (since the reset, attempt, next in ms, voltage): {retries:?}");
    assert_eq!(retries.len(), 2, "edges at 0, 1 s and 3 s");
    assert_eq!((retries[0].1, retries[0].2), (2, 2000));
    assert_eq!((retries[1].1, retries[1].2), (3, 4000));
    assert!(retries.iter().all(|r| !r.3), "reported without voltage");
    let gap = retries[1].0 - retries[0].0;
    assert!(
        gap >= Duration::from_millis(1990) && gap <= Duration::from_millis(2020),
        "{gap:?}"
    );
    assert!(b.drives.iter().all(|d| d.state() == State::Fault));
    assert!(
        b.m.first_fault().is_some(),
        "still latched: the base stays stopped"
    );
    // power back: the next retry (7 s after the reset) clears it
    for d in &mut b.drives {
        d.set_motor_power(true);
    }
    let t = b.run_until(6000, enabled);
    println!(
        "power back {:?} after the reset: operation enabled {t:?} later, {} edges to drive 1",
        b.t - t - t0,
        b.m.drives()[0].reset_attempts
    );
    assert_eq!(b.m.drives()[0].reset_attempts, 4);
    assert!(b.m.first_fault().is_none());
    b.m.set_target_velocities([20_000; 4]);
    b.run(1000);
    assert_eq!(b.drives[0].velocity_actual(), 20_000, "resume works");
}

#[test]
fn statusword_bits_4_and_9_are_reported_when_they_change() {
    let mut b = Bus::product();
    b.start();
    b.m.enable();
    b.run_until(2000, enabled);
    let bits = |b: &Bus| -> Vec<(NodeId, bool, bool)> {
        b.events
            .iter()
            .filter_map(|(_, e)| match e {
                MasterEvent::PowerBits {
                    node,
                    voltage_enabled,
                    remote,
                } => Some((*node, *voltage_enabled, *remote)),
                _ => None,
            })
            .collect()
    };
    assert!(
        bits(&b).is_empty(),
        "bits 4 and 9 set from the start: nothing to say"
    );
    b.drives[3].set_motor_power(false);
    b.run(100);
    assert_eq!(bits(&b), [(nodes()[3], false, true)]);
    b.drives[3].set_motor_power(true);
    b.run(100);
    assert_eq!(bits(&b)[1], (nodes()[3], true, true));
}

#[test]
fn a_bad_error_history_answer_is_counted_and_reported() {
    use protocol::can::emcy::{EmcyRepr, ErrorRegister};
    use protocol::can::sdo::{AbortCode, Expedited, SdoResponse};
    use protocol::can::Message;
    let mut b = Bus::product();
    b.start();
    b.m.enable();
    b.run_until(2000, enabled);
    let node = nodes()[0];
    let t = b.t;
    let send = |b: &mut Bus, m: Message| -> Vec<RawFrame> {
        let f = RawFrame::from(m);
        b.m.on_frame(f.id, f.data(), t).to_vec()
    };
    // a fault EMCY straight into the master: it asks for 0x1003:0
    let out = send(
        &mut b,
        Message::Emcy {
            node,
            emcy: EmcyRepr {
                error_code: 0x5000,
                error_register: ErrorRegister(0x81),
                vendor: [0; 5],
            },
        },
    );
    assert_eq!(out.len(), 1, "the upload of 0x1003:0");
    let before = b.m.malformed_frames();
    // an answer for another object: counted, ignored
    send(
        &mut b,
        Message::SdoResponse {
            node,
            sdo: SdoResponse::Upload {
                index: 0x1001,
                subindex: 0,
                data: Expedited::from_u8(0x81),
            },
        },
    );
    // sub 0 out of CiA 301's 0-254: counted, then at most 8 entries asked for
    let out = send(
        &mut b,
        Message::SdoResponse {
            node,
            sdo: SdoResponse::Upload {
                index: 0x1003,
                subindex: 0,
                data: Expedited::from_u16(300),
            },
        },
    );
    assert_eq!(out.len(), 1, "the upload of 0x1003:1");
    send(
        &mut b,
        Message::SdoResponse {
            node,
            sdo: SdoResponse::Upload {
                index: 0x1003,
                subindex: 1,
                data: Expedited::from_u32(0x0001_5000),
            },
        },
    );
    // then the drive aborts sub 2
    send(
        &mut b,
        Message::SdoResponse {
            node,
            sdo: SdoResponse::Abort {
                index: 0x1003,
                subindex: 2,
                code: AbortCode::NoSubindex,
            },
        },
    );
    let h = b.m.drives()[0].error_history.expect("reported");
    println!(
        "bad answers: {} counted; history {:?}",
        b.m.malformed_frames() - before,
        h
    );
    assert_eq!(b.m.malformed_frames() - before, 2);
    assert_eq!(h.outcome, HistoryOutcome::BadCount);
    assert_eq!((h.count, h.read), (255, 1));
    assert_eq!(h.codes().collect::<Vec<_>>(), [0x5000]);
    assert_eq!(h.errors[0] >> 16, 1, "the manufacturer's part kept");
}
