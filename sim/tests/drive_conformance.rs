//! Conformance of the virtual CiA 402 drive: NMT and heartbeat timing, the state machine driven
//! by controlword (SDO and RPDO), PDO contents, SDO answers and aborts, remapping, faults, and the
//! wheel physics against the closed-form first-order lag.

use protocol::can::cia402::State;
use protocol::can::message::RawFrame;
use protocol::can::nmt::{NmtCommand, NmtRepr, NmtState, NmtTarget, SyncRepr};
use protocol::can::pdo::Rpdo1Repr;
use protocol::can::sdo::{AbortCode, Expedited, SdoRequest, SdoResponse};
use protocol::can::{Message, NodeId};
use sim::drive::{Drive, DriveConfig, MappingDefaults};
use std::time::Duration;

const N: u8 = 1;

fn node() -> NodeId {
    NodeId::new(N).unwrap()
}

struct Bench {
    d: Drive,
    t: Duration,
    log: Vec<(Duration, RawFrame)>,
}

impl Bench {
    fn new(cfg: DriveConfig) -> Bench {
        let mut b = Bench {
            d: Drive::new(cfg),
            t: Duration::ZERO,
            log: vec![],
        };
        b.tick(1);
        b
    }
    fn default() -> Bench {
        Bench::new(DriveConfig::new(node()))
    }
    /// `n` ticks of 1 ms.
    fn tick(&mut self, n: usize) {
        for _ in 0..n {
            let out = self.d.tick(self.t, 0.001);
            for f in out {
                self.log.push((self.t, f));
            }
            self.t += Duration::from_millis(1);
        }
    }
    fn send(&mut self, m: Message) -> Vec<Message> {
        let raw = RawFrame::from(&m);
        self.send_raw(raw.id, raw.data())
    }
    fn send_raw(&mut self, id: u16, data: &[u8]) -> Vec<Message> {
        let out = self.d.on_frame(id, data, self.t);
        out.iter()
            .map(|f| {
                self.log.push((self.t, *f));
                f.classify().unwrap()
            })
            .collect()
    }
    fn sdo(&mut self, sdo: SdoRequest) -> SdoResponse {
        let r = self.send(Message::SdoRequest { node: node(), sdo });
        assert_eq!(r.len(), 1, "one SDO answer");
        match r[0] {
            Message::SdoResponse { node: n, sdo } if n == node() => sdo,
            ref other => panic!("not an SDO response: {other:?}"),
        }
    }
    fn write(&mut self, index: u16, subindex: u8, data: Expedited) -> Result<(), AbortCode> {
        match self.sdo(SdoRequest::Download {
            index,
            subindex,
            data,
        }) {
            SdoResponse::Download {
                index: i,
                subindex: s,
            } => {
                assert_eq!((i, s), (index, subindex));
                Ok(())
            }
            SdoResponse::Abort { code, .. } => Err(code),
            other => panic!("{other:?}"),
        }
    }
    fn read(&mut self, index: u16, subindex: u8) -> Result<Expedited, AbortCode> {
        match self.sdo(SdoRequest::Upload { index, subindex }) {
            SdoResponse::Upload { data, .. } => Ok(data),
            SdoResponse::Abort { code, .. } => Err(code),
            other => panic!("{other:?}"),
        }
    }
    fn nmt(&mut self, command: NmtCommand) -> Vec<Message> {
        self.send(Message::Nmt(NmtRepr {
            command,
            target: NmtTarget::Node(node()),
        }))
    }
    fn sync(&mut self) -> Vec<Message> {
        self.send(Message::Sync(SyncRepr { counter: None }))
    }
    fn rpdo(&mut self, controlword: u16, target_velocity: i32) -> Vec<Message> {
        self.send(Message::Rpdo1 {
            node: node(),
            pdo: Rpdo1Repr {
                controlword,
                target_velocity,
            },
        })
    }
    fn enable_via_rpdo(&mut self, v: i32) {
        self.write(0x6060, 0, Expedited::from_i8(9)).unwrap();
        assert!(self.nmt(NmtCommand::Start).is_empty());
        for cw in [0x06, 0x07, 0x0F] {
            self.rpdo(cw, v);
            self.tick(1);
        }
        assert_eq!(self.d.state(), State::OperationEnabled);
    }
    fn heartbeats(&self) -> Vec<(Duration, NmtState)> {
        self.log
            .iter()
            .filter_map(|(t, f)| match f.classify() {
                Ok(Message::Heartbeat { state, .. }) => Some((*t, state)),
                _ => None,
            })
            .collect()
    }
}

#[test]
fn boot_up_then_heartbeat_every_period() {
    let mut b = Bench::default();
    assert_eq!(
        b.log[0].1,
        RawFrame::new(0x701, &[0x00]).unwrap(),
        "boot-up message first"
    );
    assert_eq!(b.d.nmt_state(), NmtState::PreOperational);
    b.tick(500);
    assert_eq!(
        b.heartbeats().len(),
        1,
        "0x1017 = 0: no heartbeat after boot-up"
    );
    b.write(0x1017, 0, Expedited::from_u16(100)).unwrap();
    let t0 = b.t;
    b.tick(1001);
    let hb: Vec<_> = b.heartbeats().into_iter().skip(1).collect();
    assert_eq!(hb.len(), 10);
    for (i, (t, s)) in hb.iter().enumerate() {
        assert_eq!(*s, NmtState::PreOperational);
        assert_eq!(*t - t0, Duration::from_millis(100 * (i as u64 + 1)));
    }
    assert_eq!(b.read(0x1017, 0).unwrap().as_u32(), 100);
    b.nmt(NmtCommand::Start);
    b.tick(100);
    assert_eq!(b.heartbeats().last().unwrap().1, NmtState::Operational);
    b.nmt(NmtCommand::Stop);
    b.tick(100);
    assert_eq!(b.heartbeats().last().unwrap().1, NmtState::Stopped);
    // stopped: no SDO
    let r = b.send(Message::SdoRequest {
        node: node(),
        sdo: SdoRequest::Upload {
            index: 0x6041,
            subindex: 0,
        },
    });
    assert!(r.is_empty());
}

#[test]
fn controlword_path_via_sdo_and_statuswords() {
    let mut b = Bench::default();
    let sw = |b: &mut Bench| b.read(0x6041, 0).unwrap().as_u32() as u16;
    assert_eq!(sw(&mut b), 0x0250, "switch on disabled, voltage, remote");
    b.write(0x6040, 0, Expedited::from_u16(0x06)).unwrap();
    assert_eq!(sw(&mut b), 0x0231);
    b.write(0x6040, 0, Expedited::from_u16(0x07)).unwrap();
    assert_eq!(sw(&mut b), 0x0233);
    b.write(0x6040, 0, Expedited::from_u16(0x0F)).unwrap();
    assert_eq!(sw(&mut b), 0x0637, "operation enabled, target (0) reached");
    b.write(0x6040, 0, Expedited::from_u16(0x07)).unwrap();
    assert_eq!(b.d.state(), State::SwitchedOn, "disable operation");
    b.write(0x6040, 0, Expedited::from_u16(0x00)).unwrap();
    assert_eq!(b.d.state(), State::SwitchOnDisabled, "disable voltage");
    // skipping steps does nothing
    b.write(0x6040, 0, Expedited::from_u16(0x0F)).unwrap();
    assert_eq!(b.d.state(), State::SwitchOnDisabled);
}

#[test]
fn pdo_contents_on_sync_and_closed_form_lag() {
    let mut cfg = DriveConfig::new(node());
    cfg.max_accel = 1e12;
    let mut b = Bench::new(cfg);
    assert!(b.sync().is_empty(), "no PDO in pre-operational");
    b.enable_via_rpdo(0);
    let v = 10_000;
    let t0 = b.t;
    b.rpdo(0x0F, v);
    b.tick(500);
    let t = (b.t - t0).as_secs_f64();
    let tau = 0.05;
    let v_exact = v as f64 * (1.0 - (-t / tau).exp());
    let x_exact = v as f64 * (t - tau * (1.0 - (-t / tau).exp()));
    let r = b.sync();
    assert_eq!(r.len(), 2, "TPDO1 and TPDO2 on SYNC: {r:?}");
    match r[0] {
        Message::Tpdo1 { node: n, pdo } => {
            assert_eq!(n, node());
            assert_eq!(pdo.statusword & 0x6F, 0x27);
            assert!(
                (pdo.velocity_actual as f64 - v_exact).abs() <= 1.0,
                "{} vs {v_exact}",
                pdo.velocity_actual
            );
        }
        ref o => panic!("{o:?}"),
    }
    let pos0 = match r[1] {
        Message::Tpdo2 { pdo, .. } => {
            // the encoder count is within one count of the integral (quantization + integration)
            assert!(
                (pdo.position_actual as f64 - x_exact).abs() <= 1.5,
                "{} vs {x_exact}",
                pdo.position_actual
            );
            pdo.position_actual
        }
        ref o => panic!("{o:?}"),
    };
    // wheel ground truth in rad: counts / (4096 * 24 / 2 pi)
    assert!((b.d.wheel_angle() - x_exact / (4096.0 * 24.0 / std::f64::consts::TAU)).abs() < 1e-3);
    // the same values through SDO
    assert_eq!(b.read(0x6064, 0).unwrap().as_i32(), pos0);
}

#[test]
fn acceleration_limit_ramps_linearly() {
    let mut b = Bench::default(); // profile acceleration 300 000 counts/s^2
    b.enable_via_rpdo(0);
    b.rpdo(0x0F, 300_000);
    b.tick(500);
    // accel-limited while (target - v) / tau > a: v = a t = 150 000 at 0.5 s
    assert!(
        (b.d.velocity_actual() - 150_000).abs() <= 300,
        "{}",
        b.d.velocity_actual()
    );
    // lower 0x6083 through SDO: the slope follows
    b.write(0x6083, 0, Expedited::from_u32(100_000)).unwrap();
    let v0 = b.d.velocity_actual();
    b.tick(100);
    assert!(
        (b.d.velocity_actual() - v0 - 10_000).abs() <= 30,
        "{}",
        b.d.velocity_actual() - v0
    );
}

#[test]
fn moves_only_in_operation_enabled_and_velocity_mode() {
    let mut b = Bench::default();
    b.nmt(NmtCommand::Start);
    b.write(0x60FF, 0, Expedited::from_i32(50_000)).unwrap();
    b.write(0x6060, 0, Expedited::from_i8(9)).unwrap();
    for cw in [0x06u16, 0x07] {
        b.write(0x6040, 0, Expedited::from_u16(cw)).unwrap();
        b.tick(200);
        assert_eq!(
            b.d.velocity_actual(),
            0,
            "must not move in {:?}",
            b.d.state()
        );
    }
    // enabled but no velocity mode
    b.write(0x6060, 0, Expedited::from_i8(0)).unwrap();
    b.write(0x6040, 0, Expedited::from_u16(0x0F)).unwrap();
    b.tick(200);
    assert_eq!(b.d.velocity_actual(), 0);
    b.write(0x6060, 0, Expedited::from_i8(3)).unwrap();
    assert_eq!(b.read(0x6061, 0).unwrap().as_i32(), 3);
    b.tick(200);
    assert!(b.d.velocity_actual() > 40_000);
    // halt bit stops it
    b.write(0x6040, 0, Expedited::from_u16(0x010F)).unwrap();
    b.tick(500);
    assert_eq!(b.d.velocity_actual(), 0);
}

#[test]
fn sdo_aborts() {
    let mut b = Bench::default();
    assert_eq!(b.read(0x2000, 0), Err(AbortCode::NoObject));
    assert_eq!(
        b.write(0x2000, 0, Expedited::from_u8(1)),
        Err(AbortCode::NoObject)
    );
    assert_eq!(b.read(0x6060, 1), Err(AbortCode::NoSubindex));
    assert_eq!(b.read(0x1800, 4), Err(AbortCode::NoSubindex));
    assert_eq!(
        b.write(0x6041, 0, Expedited::from_u16(0)),
        Err(AbortCode::ReadOnly)
    );
    assert_eq!(
        b.write(0x6064, 0, Expedited::from_i32(0)),
        Err(AbortCode::ReadOnly)
    );
    assert_eq!(
        b.write(0x606C, 0, Expedited::from_i32(0)),
        Err(AbortCode::ReadOnly)
    );
    assert_eq!(
        b.write(0x6061, 0, Expedited::from_i8(9)),
        Err(AbortCode::ReadOnly)
    );
    assert_eq!(
        b.write(0x1400, 0, Expedited::from_u8(2)),
        Err(AbortCode::ReadOnly)
    );
    assert_eq!(
        b.write(0x6040, 0, Expedited::from_u32(6)),
        Err(AbortCode::LengthTooHigh)
    );
    assert_eq!(
        b.write(0x60FF, 0, Expedited::from_u16(6)),
        Err(AbortCode::LengthTooLow)
    );
    assert_eq!(
        b.write(0x1017, 0, Expedited::from_u8(1)),
        Err(AbortCode::LengthTooLow)
    );
    assert_eq!(
        b.write(0x6060, 0, Expedited::from_i8(1)),
        Err(AbortCode::InvalidValue),
        "no position mode"
    );
    assert_eq!(
        b.write(0x605A, 0, Expedited::from_i16(42)),
        Err(AbortCode::InvalidValue)
    );
    assert_eq!(
        b.write(0x6083, 0, Expedited::from_u32(0)),
        Err(AbortCode::ValueTooLow)
    );
    // mapping while the PDO is valid
    assert_eq!(
        b.write(0x1A00, 0, Expedited::from_u8(0)),
        Err(AbortCode::DeviceState)
    );
    // every listed object answers an upload
    for (i, s) in [
        (0x1000, 0),
        (0x1001, 0),
        (0x1017, 0),
        (0x1400, 1),
        (0x1400, 2),
        (0x1600, 0),
        (0x1600, 1),
        (0x1800, 1),
        (0x1800, 2),
        (0x1800, 5),
        (0x1A00, 2),
        (0x6040, 0),
        (0x6041, 0),
        (0x605A, 0),
        (0x6060, 0),
        (0x6061, 0),
        (0x6064, 0),
        (0x606C, 0),
        (0x6083, 0),
        (0x6084, 0),
        (0x60FF, 0),
    ] {
        assert!(b.read(i, s).is_ok(), "{i:#06x}:{s}");
    }
    assert_eq!(b.read(0x1600, 1).unwrap().as_u32(), 0x6040_0010);
    assert_eq!(b.read(0x1600, 2).unwrap().as_u32(), 0x60FF_0020);
    assert_eq!(b.read(0x1A00, 2).unwrap().as_u32(), 0x606C_0020);
    assert_eq!(b.read(0x1800, 1).unwrap().as_u32(), 0x181);
    assert_eq!(b.read(0x1400, 2).unwrap().as_u32(), 0xFF);
    assert_eq!(b.read(0x605A, 0).unwrap().as_i32(), 2);
    // a client abort gets no answer
    let r = b.send(Message::SdoRequest {
        node: node(),
        sdo: SdoRequest::Abort {
            index: 0x6040,
            subindex: 0,
            code: AbortCode::Timeout,
        },
    });
    assert!(r.is_empty());
    // other nodes' SDOs are not answered
    let r = b.send(Message::SdoRequest {
        node: NodeId::new(2).unwrap(),
        sdo: SdoRequest::Upload {
            index: 0x6041,
            subindex: 0,
        },
    });
    assert!(r.is_empty());
}

#[test]
fn remap_from_cia402_defaults_with_the_standard_procedure() {
    let mut cfg = DriveConfig::new(node());
    cfg.mapping = MappingDefaults::Cia402;
    let mut b = Bench::new(cfg);
    assert_eq!(b.read(0x1600, 0).unwrap().as_u32(), 1);
    // entries cannot be mapped wrongly
    b.write(0x1400, 1, Expedited::from_u32(0x8000_0201))
        .unwrap();
    b.write(0x1600, 0, Expedited::from_u8(0)).unwrap();
    assert_eq!(
        b.write(0x1600, 1, Expedited::from_u32(0x6041_0010)),
        Err(AbortCode::NotMappable),
        "tx object in an RPDO"
    );
    assert_eq!(
        b.write(0x1600, 1, Expedited::from_u32(0x6040_0020)),
        Err(AbortCode::NotMappable),
        "wrong length"
    );
    for (pdo_comm, map, cob, entries) in [
        (
            0x1400u16,
            0x1600u16,
            0x201u32,
            vec![0x6040_0010u32, 0x60FF_0020],
        ),
        (0x1800, 0x1A00, 0x181, vec![0x6041_0010, 0x606C_0020]),
        (0x1801, 0x1A01, 0x281, vec![0x6064_0020]),
    ] {
        b.write(pdo_comm, 1, Expedited::from_u32(0x8000_0000 | cob))
            .unwrap();
        b.write(map, 0, Expedited::from_u8(0)).unwrap();
        for (i, e) in entries.iter().enumerate() {
            b.write(map, i as u8 + 1, Expedited::from_u32(*e)).unwrap();
        }
        b.write(map, 0, Expedited::from_u8(entries.len() as u8))
            .unwrap();
        b.write(pdo_comm, 1, Expedited::from_u32(cob)).unwrap();
    }
    b.enable_via_rpdo(1234);
    b.tick(1000);
    let r = b.sync();
    assert!(
        matches!(r[0], Message::Tpdo1 { pdo, .. } if pdo.velocity_actual == 1234 && pdo.statusword & 0x6F == 0x27),
        "{r:?}"
    );
    assert!(matches!(r[1], Message::Tpdo2 { .. }));
    // a short RPDO is refused with EMCY 0x8210
    let r = b.send_raw(0x201, &[0x0F, 0x00]);
    assert!(
        matches!(r[..], [Message::Emcy { emcy, .. }] if emcy.error_code == 0x8210),
        "{r:?}"
    );
    // more than 64 bits cannot be mapped
    b.write(0x1801, 1, Expedited::from_u32(0x8000_0281))
        .unwrap();
    b.write(0x1A01, 0, Expedited::from_u8(0)).unwrap();
    for i in 1..=3 {
        b.write(0x1A01, i, Expedited::from_u32(0x6064_0020))
            .unwrap();
    }
    assert_eq!(
        b.write(0x1A01, 0, Expedited::from_u8(3)),
        Err(AbortCode::PdoLengthExceeded)
    );
}

#[test]
fn fault_emcy_and_two_step_reset() {
    let mut b = Bench::default();
    b.enable_via_rpdo(20_000);
    b.tick(300);
    assert!(b.d.velocity_actual() > 10_000);
    b.d.inject_fault(0x2310);
    let n0 = b.log.len();
    b.tick(1);
    let emcy: Vec<_> = b.log[n0..]
        .iter()
        .filter_map(|(_, f)| match f.classify() {
            Ok(Message::Emcy { node: n, emcy }) => Some((n, emcy)),
            _ => None,
        })
        .collect();
    assert_eq!(emcy.len(), 1);
    assert_eq!(emcy[0].0, node());
    assert_eq!(emcy[0].1.error_code, 0x2310);
    assert_eq!(emcy[0].1.error_register.0, 0x03, "generic + current");
    assert_eq!(b.log[n0].1.id, 0x081);
    assert_eq!(b.d.state(), State::Fault);
    assert_eq!(b.d.statusword(), 0x0218);
    b.tick(500);
    assert_eq!(b.d.velocity_actual(), 0, "a faulted drive stops");
    // fault reset needs a rising edge: 0x80 after 0x0F works (bit 7 was low)
    b.rpdo(0x0080, 0);
    assert_eq!(b.d.state(), State::SwitchOnDisabled);
    b.tick(1);
    let reset = b.log.iter().rev().find_map(|(_, f)| match f.classify() {
        Ok(Message::Emcy { emcy, .. }) => Some(emcy),
        _ => None,
    });
    assert_eq!(reset.unwrap().error_code, 0, "EMCY error reset");
    // a held bit 7 does not reset a second fault
    b.d.inject_fault(0x4310);
    b.tick(2);
    b.rpdo(0x0080, 0);
    assert_eq!(b.d.state(), State::Fault);
    b.rpdo(0x0000, 0);
    b.rpdo(0x0080, 0);
    assert_eq!(b.d.state(), State::SwitchOnDisabled);
}

#[test]
fn quick_stop_ramps_down_then_switch_on_disabled() {
    let mut b = Bench::default();
    b.enable_via_rpdo(100_000);
    b.tick(1000);
    b.rpdo(0x0002, 100_000);
    assert_eq!(b.d.state(), State::QuickStopActive);
    b.tick(1);
    assert!(b.d.velocity_actual() > 0);
    b.tick(500); // 100 000 counts/s at 600 000 counts/s^2: ~0.17 s
    assert_eq!(b.d.velocity_actual(), 0);
    assert_eq!(b.d.state(), State::SwitchOnDisabled);
}

#[test]
fn injected_heartbeat_stop_and_bus_silence() {
    let mut b = Bench::default();
    b.write(0x1017, 0, Expedited::from_u16(50)).unwrap();
    b.tick(200);
    let n = b.heartbeats().len();
    b.d.set_heartbeat_stopped(true);
    b.tick(500);
    assert_eq!(b.heartbeats().len(), n, "no heartbeat while stopped");
    assert!(b.read(0x6041, 0).is_ok(), "SDO still answers");
    b.d.set_heartbeat_stopped(false);
    b.tick(100);
    assert!(b.heartbeats().len() > n);
    b.d.set_bus_silent(true);
    let n = b.log.len();
    b.tick(500);
    let r = b.send(Message::SdoRequest {
        node: node(),
        sdo: SdoRequest::Upload {
            index: 0x6041,
            subindex: 0,
        },
    });
    assert!(r.is_empty());
    assert_eq!(b.log.len(), n, "silent: nothing sent");
}

#[test]
fn reset_node_reboots_and_broadcast_nmt() {
    let mut b = Bench::default();
    b.write(0x1017, 0, Expedited::from_u16(20)).unwrap();
    b.write(0x6060, 0, Expedited::from_i8(9)).unwrap();
    let r = b.nmt(NmtCommand::ResetNode);
    assert_eq!(
        r,
        vec![Message::Heartbeat {
            node: node(),
            state: NmtState::BootUp
        }]
    );
    assert_eq!(b.read(0x1017, 0).unwrap().as_u32(), 0);
    assert_eq!(b.read(0x6060, 0).unwrap().as_i32(), 0);
    let r = b.send(Message::Nmt(NmtRepr {
        command: NmtCommand::Start,
        target: NmtTarget::All,
    }));
    assert!(r.is_empty());
    assert_eq!(b.d.nmt_state(), NmtState::Operational);
    // an NMT command for another node is ignored
    b.send(Message::Nmt(NmtRepr {
        command: NmtCommand::Stop,
        target: NmtTarget::Node(NodeId::new(9).unwrap()),
    }));
    assert_eq!(b.d.nmt_state(), NmtState::Operational);
    // malformed frames are ignored, not fatal
    assert!(b.send_raw(0x601, &[1, 2, 3]).is_empty());
    assert!(b.send_raw(0x000, &[0x55, 0]).is_empty());
}

#[test]
fn rpdo_timeout_faults_a_running_drive() {
    let mut b = Bench::default();
    assert_eq!(b.read(0x1400, 5).unwrap().as_u32(), 0, "off by default");
    b.write(0x1400, 5, Expedited::from_u16(30)).unwrap();
    b.enable_via_rpdo(0);
    b.rpdo(0x0F, 40_000);
    b.tick(25);
    b.rpdo(0x0F, 40_000);
    b.tick(25);
    assert_eq!(
        b.d.state(),
        State::OperationEnabled,
        "RPDOs every 25 ms keep it running"
    );
    let n0 = b.log.len();
    b.tick(40); // no RPDO for 40 ms > 30 ms
    assert_eq!(b.d.state(), State::Fault);
    let emcy = b.log[n0..].iter().find_map(|(_, f)| match f.classify() {
        Ok(Message::Emcy { emcy, .. }) => Some(emcy.error_code),
        _ => None,
    });
    assert_eq!(emcy, Some(0x8250));
    b.tick(500);
    assert_eq!(b.d.velocity_actual(), 0);
}

/// xorshift64: deterministic noise without a dependency.
fn xorshift(s: &mut u64) -> u64 {
    *s ^= *s << 13;
    *s ^= *s >> 7;
    *s ^= *s << 17;
    *s
}

#[test]
fn random_frames_never_panic_and_answers_stay_well_formed() {
    // 200 000 random frames (identifiers biased to the drive's own) into an enabled drive.
    let mut b = Bench::default();
    b.write(0x1017, 0, Expedited::from_u16(10)).unwrap();
    b.enable_via_rpdo(1000);
    let mut s = 0x1234_5678_9ABC_DEF0u64;
    let ids = [
        0x000u16, 0x080, 0x201, 0x601, 0x181, 0x281, 0x581, 0x701, 0x081,
    ];
    let mut answers = 0u64;
    for i in 0..200_000u32 {
        let r = xorshift(&mut s);
        let id = if r & 1 == 0 {
            ids[(r >> 1) as usize % ids.len()]
        } else {
            ((r >> 8) & 0x7FF) as u16
        };
        let len = ((r >> 24) % 9) as usize;
        let data = xorshift(&mut s).to_le_bytes();
        for f in b.d.on_frame(id, &data[..len], b.t) {
            answers += 1;
            assert!(f.id <= 0x7FF && f.len <= 8);
            // every answer is a product frame or a configured PDO
            let _ = f.classify();
        }
        if i % 64 == 0 {
            b.tick(1);
        }
    }
    println!("drive fuzz: 200000 frames, {answers} answers");
    assert!(
        answers > 1000,
        "the drive answered SDO requests among the noise"
    );
}

fn noisy_run(seed: u64) -> Vec<i32> {
    let mut cfg = DriveConfig::new(node());
    cfg.velocity_noise = 100.0;
    cfg.noise_seed = seed;
    let mut b = Bench::new(cfg);
    b.enable_via_rpdo(10_000);
    b.tick(1500); // settled
    let mut v = vec![];
    for _ in 0..5000 {
        b.tick(1);
        v.push(b.d.velocity_actual());
    }
    assert!(
        (b.d.wheel_velocity() * DriveConfig::new(node()).counts_per_wheel_rad() - 10_000.0).abs()
            < 1e-6,
        "truth is noise-free"
    );
    v
}

#[test]
fn seeded_velocity_noise_has_the_configured_statistics() {
    let v = noisy_run(42);
    let n = v.len() as f64;
    let mean = v.iter().map(|&x| x as f64).sum::<f64>() / n;
    let sd = (v.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    // mean within 5 standard errors, sd within 5 %
    assert!(
        (mean - 10_000.0).abs() < 5.0 * 100.0 / n.sqrt(),
        "mean {mean}"
    );
    assert!((sd - 100.0).abs() < 5.0, "sd {sd}");
    assert!(v == noisy_run(42), "same seed, same run");
    assert!(v != noisy_run(43), "another seed, another run");
}

#[test]
fn drive_set_fans_frames_out() {
    use sim::drive::DriveSet;
    let ids: Vec<NodeId> = (1..=4).map(|n| NodeId::new(n).unwrap()).collect();
    let mut set = DriveSet::with_nodes(&ids);
    let mut out = vec![];
    set.tick(Duration::ZERO, 0.001, &mut out);
    assert_eq!(out.len(), 4, "four boot-up messages");
    out.clear();
    let upload = RawFrame::from(Message::SdoRequest {
        node: ids[2],
        sdo: SdoRequest::Upload {
            index: 0x6041,
            subindex: 0,
        },
    });
    set.on_frame(upload.id, upload.data(), Duration::ZERO, &mut out);
    assert_eq!(out.len(), 1);
    assert_eq!(out[0].id, 0x583);
    let start = RawFrame::from(Message::Nmt(NmtRepr {
        command: NmtCommand::Start,
        target: NmtTarget::All,
    }));
    set.on_frame(start.id, start.data(), Duration::ZERO, &mut out);
    assert!(set
        .drives()
        .iter()
        .all(|d| d.nmt_state() == NmtState::Operational));
    assert!(set.drive_mut(ids[3]).is_some());
}

#[test]
fn external_encoder_feedback_reaches_tpdos_and_sdo() {
    let mut cfg = DriveConfig::new(node());
    cfg.velocity_noise = 100.0; // the drive's own noise must not leak into fed values
    let mut b = Bench::new(cfg);
    b.enable_via_rpdo(5_000);
    b.tick(1000); // 20 time constants: settled
    let own_v = b.d.velocity_actual();
    let own_p = b.d.position_actual();
    assert!(own_p > 0 && own_v > 0, "moving on its own: {own_v} {own_p}");
    assert_eq!(b.d.feedback(), None, "off by default");
    // fed values, deliberately unlike the drive's own (sign, size, i32 extremes)
    for (v, p) in [(-1234, 987_654), (7, -3), (i32::MAX, i32::MIN)] {
        b.d.set_feedback(v, p);
        assert_eq!(b.d.feedback(), Some((v, p)));
        b.tick(1); // a tick (the drive's own physics and noise) does not overwrite them
        let r = b.sync();
        assert_eq!(r.len(), 2, "{r:?}");
        match r[0] {
            Message::Tpdo1 { pdo, .. } => {
                assert_eq!(pdo.velocity_actual, v);
                assert_eq!(pdo.statusword & 0x6F, 0x27, "still operation enabled");
            }
            ref o => panic!("{o:?}"),
        }
        match r[1] {
            Message::Tpdo2 { pdo, .. } => assert_eq!(pdo.position_actual, p),
            ref o => panic!("{o:?}"),
        }
        assert_eq!(b.read(0x606C, 0).unwrap().as_i32(), v);
        assert_eq!(b.read(0x6064, 0).unwrap().as_i32(), p);
    }
    // the velocity loop is untouched: it still follows the target
    let k = DriveConfig::new(node()).counts_per_wheel_rad();
    assert!((b.d.wheel_velocity() * k - 5_000.0).abs() < 1.0);
    // still read-only over SDO
    assert_eq!(
        b.write(0x606C, 0, Expedited::from_i32(1)),
        Err(AbortCode::ReadOnly)
    );
    // and back to the drive's own integration
    b.d.clear_feedback();
    b.tick(1);
    let v = b.read(0x606C, 0).unwrap().as_i32();
    assert!((v - 5_000).abs() < 1_000, "own noisy velocity again: {v}");
    assert!(b.read(0x6064, 0).unwrap().as_i32() > own_p);
}

/// Issue 15: a power-cycle (a brown-out) on command: the running drive forgets what the master
/// wrote (CiA 301: objects to their power-on defaults), its power stage is off (switch on
/// disabled), its encoder counts from 0, and on the next tick it sends the boot-up message
/// (0x700 + id, state 0x00) and is pre-operational, deaf to SYNC and RPDOs until started.
#[test]
fn reboot_forgets_the_configuration_and_sends_boot_up() {
    let mut b = Bench::default();
    b.write(0x1017, 0, Expedited::from_u16(20)).unwrap();
    b.write(0x1016, 1, Expedited::from_u32((0x7F << 16) | 100))
        .unwrap();
    b.enable_via_rpdo(2000);
    b.tick(200);
    assert!(b.d.position_actual() > 100, "{}", b.d.position_actual());
    let n_log = b.log.len();
    b.d.reboot();
    b.tick(1);
    let boot: Vec<_> = b.log[n_log..]
        .iter()
        .filter_map(|(_, f)| match f.classify() {
            Ok(Message::Heartbeat { state, .. }) => Some((f.id, f.data().to_vec(), state)),
            _ => None,
        })
        .collect();
    assert_eq!(boot, vec![(0x700 + N as u16, vec![0x00], NmtState::BootUp)]);
    assert_eq!(b.d.nmt_state(), NmtState::PreOperational);
    assert_eq!(b.d.state(), State::SwitchOnDisabled);
    // From 0 at the reboot; the wheel brakes for a tick since.
    assert!(
        b.d.position_actual().abs() < 20,
        "{}",
        b.d.position_actual()
    );
    assert_eq!(b.read(0x1017, 0).unwrap().as_u32(), 0);
    assert_eq!(b.read(0x1016, 1).unwrap().as_u32(), 0);
    assert_eq!(b.read(0x6060, 0).unwrap().as_i32(), 0);
    // Pre-operational: an RPDO is not acted on.
    b.rpdo(0x0F, 2000);
    b.tick(1);
    assert_eq!(b.d.state(), State::SwitchOnDisabled);
    // The encoder counts on from 0 when the wheel turns again.
    b.enable_via_rpdo(2000);
    b.tick(100);
    let p = b.d.position_actual();
    assert!(p > 0 && p < 1000, "{p}");
}

/// Issue 15: the identity (CiA 301 0x1018:01..04, read-only), 0x6502 supported drive modes
/// (CiA 402) and the modes 0x6060 accepts by it, 0x60C2 interpolation time period.
#[test]
fn identity_supported_modes_and_interpolation_period() {
    let mut cfg = DriveConfig::new(node());
    cfg.identity.vendor_id = 0x29C;
    cfg.identity.serial_number = 4711;
    let mut b = Bench::new(cfg);
    assert_eq!(b.read(0x1000, 0).unwrap().as_u32(), 0x0002_0192);
    assert_eq!(b.read(0x1018, 0).unwrap().as_u32(), 4);
    assert_eq!(b.read(0x1018, 1).unwrap().as_u32(), 0x29C);
    assert_eq!(b.read(0x1018, 4).unwrap().as_u32(), 4711);
    assert_eq!(b.read(0x1018, 5), Err(AbortCode::NoSubindex));
    assert_eq!(
        b.write(0x1018, 4, Expedited::from_u32(1)),
        Err(AbortCode::ReadOnly)
    );
    assert_eq!(b.read(0x6502, 0).unwrap().as_u32(), 0x104); // pv and csv
    assert_eq!(
        b.write(0x6502, 0, Expedited::from_u32(0)),
        Err(AbortCode::ReadOnly)
    );
    assert_eq!(b.read(0x60C2, 0).unwrap().as_u32(), 2);
    b.write(0x60C2, 1, Expedited::from_u8(10)).unwrap();
    b.write(0x60C2, 2, Expedited::from_i8(-3)).unwrap();
    assert_eq!(b.read(0x60C2, 1).unwrap().as_u32(), 10);
    assert_eq!(b.read(0x60C2, 2).unwrap().as_i32() as i8, -3);
    assert_eq!(
        b.write(0x60C2, 2, Expedited::from_i8(3)),
        Err(AbortCode::InvalidValue)
    );
    // a drive without CSV refuses mode 9, takes 3
    let mut cfg = DriveConfig::new(node());
    cfg.supported_modes = Some(0x4);
    let mut b = Bench::new(cfg);
    assert_eq!(
        b.write(0x6060, 0, Expedited::from_i8(9)),
        Err(AbortCode::InvalidValue)
    );
    b.write(0x6060, 0, Expedited::from_i8(3)).unwrap();
    // a drive without 0x6502
    let mut cfg = DriveConfig::new(node());
    cfg.supported_modes = None;
    cfg.without_identity_details = true;
    let mut b = Bench::new(cfg);
    assert_eq!(b.read(0x6502, 0), Err(AbortCode::NoObject));
    assert_eq!(b.read(0x1018, 0).unwrap().as_u32(), 1);
    assert_eq!(b.read(0x1018, 2), Err(AbortCode::NoSubindex));
}

/// Issue 15: profile velocity (CiA 402 pv) ramps the wheel linearly to the target with 0x6083
/// and down with 0x6084 (no lag on top: the profile generator's ramp).
#[test]
fn profile_velocity_ramps_with_0x6083_and_0x6084() {
    let mut b = Bench::default();
    b.nmt(NmtCommand::Start);
    b.write(0x6060, 0, Expedited::from_i8(3)).unwrap();
    b.write(0x6083, 0, Expedited::from_u32(100_000)).unwrap();
    b.write(0x6084, 0, Expedited::from_u32(200_000)).unwrap();
    for cw in [0x06u16, 0x07, 0x0F] {
        b.write(0x6040, 0, Expedited::from_u16(cw)).unwrap();
    }
    b.write(0x60FF, 0, Expedited::from_i32(50_000)).unwrap();
    b.tick(250);
    let v = b.d.velocity_actual();
    println!("pv: {v} counts/s after 250 ms at 100 000 counts/s^2");
    assert!((v - 25_000).abs() <= 150, "{v}");
    b.tick(500);
    assert_eq!(b.d.velocity_actual(), 50_000);
    b.write(0x60FF, 0, Expedited::from_i32(0)).unwrap();
    b.tick(100);
    let v = b.d.velocity_actual();
    assert!((v - 30_000).abs() <= 250, "{v}");
    b.tick(200);
    assert_eq!(b.d.velocity_actual(), 0);
}

/// Issue 15: RPDO1 with transmission type 1 (CiA 301 synchronous, what the master writes):
/// the drive takes the received controlword and target at the next SYNC, not at reception.
#[test]
fn a_synchronous_rpdo1_acts_at_the_next_sync() {
    let mut b = Bench::default();
    b.enable_via_rpdo(0);
    b.write(0x1400, 2, Expedited::from_u8(1)).unwrap();
    b.rpdo(0x0F, 12_345);
    assert_eq!(b.d.target_velocity(), 0, "not at reception");
    b.tick(5);
    assert_eq!(b.d.target_velocity(), 0, "nor as time passes");
    b.sync();
    assert_eq!(b.d.target_velocity(), 12_345, "at the SYNC");
}

#[test]
fn the_pre_defined_error_field_records_injected_errors_newest_first() {
    let mut d = Drive::new(DriveConfig::new(node()));
    assert_eq!(d.od_read(0x1003, 0), Ok(Expedited::from_u8(0)));
    assert_eq!(d.od_read(0x1003, 1), Err(AbortCode::NoSubindex));
    d.inject_warning(0x8120);
    assert_eq!(
        d.state(),
        State::NotReadyToSwitchOn,
        "a warning changes no state"
    );
    d.inject_fault(0x2310);
    assert_eq!(d.od_read(0x1003, 0), Ok(Expedited::from_u8(2)));
    assert_eq!(d.od_read(0x1003, 1), Ok(Expedited::from_u32(0x2310)));
    assert_eq!(d.od_read(0x1003, 2), Ok(Expedited::from_u32(0x8120)));
    for k in 0..10 {
        d.inject_warning(0x8110 + k);
    }
    assert_eq!(d.error_history().len(), 8, "bounded: the oldest drop out");
    assert_eq!(d.error_history()[0], 0x8119);
    d.reboot();
    assert_eq!(
        d.od_read(0x1003, 0),
        Ok(Expedited::from_u8(0)),
        "power-on clears it"
    );
}

#[test]
fn without_motor_power_the_drive_reports_no_voltage_and_an_under_voltage_fault_that_no_reset_clears(
) {
    use protocol::can::cia402::{Controlword, Statusword};
    let mut d = Drive::new(DriveConfig::new(node()));
    let _ = d.tick(Duration::ZERO, 0.001); // boot: switch on disabled
    let sw = d.statusword();
    assert_ne!(sw & Statusword::VOLTAGE_ENABLED, 0);
    assert_ne!(sw & Statusword::REMOTE, 0);
    d.set_motor_power(false);
    let _ = d.tick(Duration::from_millis(1), 0.001);
    assert_eq!(d.state(), State::Fault);
    assert_eq!(d.fault_code(), 0x3220);
    assert_eq!(
        d.statusword() & Statusword::VOLTAGE_ENABLED,
        0,
        "bit 4 clear"
    );
    assert_ne!(d.statusword() & Statusword::REMOTE, 0, "bit 9 still set");
    let cw = |d: &mut Drive, v: u16| {
        d.od_write(0x6040, 0, Expedited::from_u16(Controlword(v).0))
            .unwrap()
    };
    cw(&mut d, 0x00);
    cw(&mut d, 0x80);
    assert_eq!(d.state(), State::Fault, "no reset without power");
    d.set_motor_power(true);
    assert_ne!(d.statusword() & Statusword::VOLTAGE_ENABLED, 0);
    cw(&mut d, 0x00);
    cw(&mut d, 0x80);
    assert_eq!(
        d.state(),
        State::SwitchOnDisabled,
        "power back: the reset takes"
    );
    assert_eq!(d.error_history().first(), Some(&0x3220));
}
