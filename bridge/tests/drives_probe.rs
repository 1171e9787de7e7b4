//! `moca drives probe` (issue 15) against the sim's virtual CiA 402 drives on the in-memory bus of
//! the loop tests (`run_common::FakeBus`), with config/summit-xl-steel.toml: the probe table
//! (identity, supported modes, units, `moca run`'s configuration steps), and the jog of one
//! wheel with its counts per wheel turn, direction and verdict. Print the figures with
//! `cargo test --release -p bridge --test drives_probe -- --nocapture`.

mod run_common;

use std::time::Duration;

use moca_config::Config;
use moca_core::canopen_master::config_step_for;
use moca_runtime::probe::{
    step_text, table_text, JogOptions, JogReport, Probe, Read, WheelObserver,
};
use protocol::can::cia402::State;
use protocol::can::{od, NodeId};
use run_common::{FakeBus, FakeClock};
use sim::drive::{Drive, DriveConfig, DEVICE_TYPE};

fn steel() -> Config {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/summit-xl-steel.toml");
    Config::load(&p).unwrap()
}

/// Virtual drives at the profile's node-ids with `gear` and 4000 counts per motor turn, each
/// with an identity of its own (vendor 0x9A, serial 1000 + node); node 4 has profile velocity
/// only.
fn bus(cfg: &Config, clock: &FakeClock, gear: f64) -> FakeBus {
    let mut b = FakeBus::new(clock.clone(), cfg.base.node_ids.as_array());
    b.drives = cfg
        .base
        .node_ids
        .as_array()
        .iter()
        .map(|&n| {
            let mut c = DriveConfig::new(NodeId::new(n).unwrap());
            c.counts_per_rev = cfg.base.encoder_counts_per_rev;
            c.gear_ratio = gear;
            c.identity.vendor_id = 0x9A;
            c.identity.serial_number = 1000 + n as u32;
            if n == 4 {
                c.supported_modes = Some(od::SUPPORTS_PROFILE_VELOCITY);
            }
            Drive::new(c)
        })
        .collect();
    b
}

/// The sim's truth: the wheel's angle, the way that drives the base forward (`direction`: how
/// the virtual drive is mounted).
struct Truth {
    direction: f64,
    before: f64,
}

impl WheelObserver<FakeBus> for Truth {
    fn before(&mut self, bus: &mut FakeBus, node: u8) {
        self.before = bus.drive(node).wheel_angle();
    }
    fn after(&mut self, bus: &mut FakeBus, node: u8, _commanded: f64) -> Option<f64> {
        Some(self.direction * (bus.drive(node).wheel_angle() - self.before))
    }
}

fn jog(gear: f64, node: u8) -> (JogReport, FakeBus) {
    let cfg = steel();
    let clock = FakeClock::default();
    let c2 = clock.clone();
    let mut p = Probe::new(
        bus(&cfg, &clock, gear),
        &clock,
        move |d: Duration| c2.advance(d.as_micros() as u64),
        cfg.master_config().unwrap(),
        cfg.unit_params(),
    );
    let r = p.probe_node(node).unwrap();
    let i = r.wheel.index();
    let mut truth = Truth {
        direction: cfg.base.wheel_direction[i] as f64,
        before: 0.0,
    };
    let rep = p.jog(&r, &JogOptions::new(node), &mut truth).unwrap();
    print!("gear of the virtual drive {gear}:\n{}", rep.text());
    (rep, p.bus)
}

#[test]
fn probe_table_shows_each_nodes_identity_modes_units_and_configuration() {
    let cfg = steel();
    let clock = FakeClock::default();
    let c2 = clock.clone();
    let mut mc = cfg.master_config().unwrap();
    // [base.identity]: front_left's vendor as its drive has it, front_right's serial not
    mc.identity[0].vendor_id = Some(0x9A);
    mc.identity[1].serial_number = Some(999);
    let mut p = Probe::new(
        bus(&cfg, &clock, cfg.base.gear_ratio),
        &clock,
        move |d: Duration| c2.advance(d.as_micros() as u64),
        mc,
        cfg.unit_params(),
    );
    let nodes = p.probe_all().unwrap();
    let text = table_text(&nodes, &cfg.unit_params());
    println!("{text}");
    // every configured node, in [base.node_ids] order, with its wheel
    let got: Vec<(u8, &str)> = nodes.iter().map(|n| (n.node, n.wheel.name())).collect();
    assert_eq!(
        got,
        vec![
            (1, "front_left"),
            (3, "front_right"),
            (2, "rear_left"),
            (4, "rear_right")
        ]
    );
    // each booted (NMT reset communication to it, its boot-up answered)
    let resets = p
        .bus
        .trace
        .iter()
        .filter(|t| t.frame.id == 0 && t.frame.data()[0] == 0x82)
        .map(|t| t.frame.data()[1])
        .collect::<Vec<_>>();
    assert_eq!(resets, vec![1, 3, 2, 4]);
    for n in &nodes {
        let d = p.bus.drive(n.node).config().identity;
        let want = [
            DEVICE_TYPE,
            d.vendor_id,
            d.product_code,
            d.revision,
            d.serial_number,
        ];
        let read: Vec<u32> = n.identity.iter().map(|(_, r)| r.value().unwrap()).collect();
        assert_eq!(read, want, "node {}", n.node);
        assert!(text.contains(&format!("0x{:08X}", 1000 + n.node as u32)));
        let modes = p.bus.drive(n.node).config().supported_modes.unwrap();
        assert_eq!(n.supported_modes, Read::Value(modes));
        // the configuration steps are the master's own, for the modes the drive reports
        let steps: Vec<_> = (0..=255u8)
            .map_while(|i| config_step_for(&mc, NodeId::new(n.node).unwrap(), Some(modes), i))
            .collect();
        assert_eq!(n.steps, steps);
        assert!(steps.len() > 20);
        for s in &steps {
            assert!(text.contains(&step_text(s)), "{}", step_text(s));
        }
    }
    assert!(text.contains("supported modes 0x6502       0x00000104 pv csv"));
    assert!(text.contains("supported modes 0x6502       0x00000004 pv\n"));
    assert!(text.contains("write 0x6060:00 = 9 (0x09)"));
    assert!(text.contains("write 0x6060:00 = 3 (0x03)")); // node 4: profile velocity
    assert!(text.contains("write 0x1017:00 = 20 (0x0014)"));
    assert!(text.contains("4000 counts/motor turn x gear 12.52 = 50080 counts/wheel turn"));
    assert!(text.contains("wheel_direction -1"));
    assert!(text.contains("vendor-id 0x1018:01          0x0000009A  (as [base.identity])"));
    assert!(text.contains(
        "serial number 0x1018:04      0x000003EB  MISMATCH: [base.identity] expects 0x000003E7"
    ));
    // the probe alone enables nothing
    assert!(p
        .bus
        .drives
        .iter()
        .all(|d| d.state() != State::OperationEnabled));
}

#[test]
fn jog_measures_the_configured_counts_per_wheel_turn_and_direction() {
    for node in [1u8, 3] {
        let (rep, mut bus) = jog(12.52, node);
        let expected = rep.expected;
        assert_eq!(expected.abs(), 50080.0);
        let (_, per_observed) = rep.observed.unwrap();
        assert!(
            (per_observed / expected - 1.0).abs() < 0.01,
            "{per_observed} vs {expected}"
        );
        assert!(
            (rep.counts_per_commanded_turn / expected - 1.0).abs() < 0.01,
            "{} vs {expected}",
            rep.counts_per_commanded_turn
        );
        // the sign: front_right (node 3) is mounted mirrored: counts go down going forward
        assert_eq!(rep.delta().signum(), if node == 3 { -1 } else { 1 });
        assert!(rep.ok, "{}", rep.verdict);
        // (d) left disabled
        assert_ne!(bus.drive(node).state(), State::OperationEnabled);
        assert_ne!(rep.final_state, State::OperationEnabled);
        assert_eq!(bus.drive(node).target_velocity(), 0);
        assert!(bus.drive(node).wheel_velocity().abs() < 1e-9);
        // not faulted (its RPDO timeout, its watch of the master's heartbeat kept quiet)
        assert_eq!(bus.drive(node).fault_code(), 0);
        assert_ne!(bus.drive(node).state(), State::Fault);
        // RPDO1 at the base cycle (7 ms) with SYNC, as moca run sends them, during the jog
        let rpdo = bus
            .trace
            .iter()
            .filter(|t| t.frame.id == 0x200 + node as u16)
            .count();
        let sync = bus.trace.iter().filter(|t| t.frame.id == 0x80).count();
        println!("node {node}: {rpdo} RPDO1, {sync} SYNC sent");
        assert!(rpdo > 250 && sync >= rpdo, "{rpdo} RPDO1, {sync} SYNC");
        // the other drives were never started: nothing turned there
        for d in bus.drives.iter().filter(|d| d.node().get() != node) {
            assert_eq!(d.wheel_angle(), 0.0);
        }
    }
}

#[test]
fn jog_reports_a_drive_whose_gear_differs_from_the_configuration() {
    let (rep, mut bus) = jog(24.0, 1);
    assert!(!rep.ok, "{}", rep.text());
    let (_, per_observed) = rep.observed.unwrap();
    assert!(
        (per_observed / (4000.0 * 24.0) - 1.0).abs() < 0.01,
        "{per_observed}"
    );
    assert!(rep.verdict.contains("base.gear_ratio"), "{}", rep.verdict);
    assert_ne!(bus.drive(1).state(), State::OperationEnabled);
}

#[test]
fn jog_reports_a_wheel_mounted_the_other_way() {
    let cfg = steel();
    let clock = FakeClock::default();
    let c2 = clock.clone();
    let mut p = Probe::new(
        bus(&cfg, &clock, 12.52),
        &clock,
        move |d: Duration| c2.advance(d.as_micros() as u64),
        cfg.master_config().unwrap(),
        cfg.unit_params(),
    );
    let r = p.probe_node(2).unwrap();
    // the virtual rear-left drive is mounted mirrored, the configuration says +1
    let mut truth = Truth {
        direction: -1.0,
        before: 0.0,
    };
    let rep = p.jog(&r, &JogOptions::new(2), &mut truth).unwrap();
    print!("rear_left mounted mirrored:\n{}", rep.text());
    assert!(!rep.ok);
    assert!(
        rep.verdict.contains("base.wheel_direction[2]"),
        "{}",
        rep.verdict
    );
    assert_ne!(p.bus.drive(2).state(), State::OperationEnabled);
}

static STOP: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

#[test]
fn a_silent_node_and_an_interrupted_jog_are_errors_that_leave_the_drive_disabled() {
    use std::sync::atomic::Ordering;
    let cfg = steel();
    let clock = FakeClock::default();
    let c2 = clock.clone();
    // Ctrl-C at this time (set once the jog begins)
    let stop_at = std::rc::Rc::new(std::cell::Cell::new(u64::MAX));
    let s2 = stop_at.clone();
    let mut b = bus(&cfg, &clock, 12.52);
    b.drive(2).set_bus_silent(true);
    let mut p = Probe::new(
        b,
        &clock,
        move |d: Duration| {
            c2.advance(d.as_micros() as u64);
            if c2.0.get() >= s2.get() {
                STOP.store(true, Ordering::Relaxed);
            }
        },
        cfg.master_config().unwrap(),
        cfg.unit_params(),
    )
    .with_stop(&STOP);
    let e = p.probe_all().unwrap_err();
    println!("{e}");
    assert_eq!(e.node, 2);
    assert!(e.to_string().contains("no boot-up message"), "{e}");
    // a stop request (Ctrl-C) 1 s into the jog, while the wheel turns: stopped, disabled, an error
    let r = p.probe_node(1).unwrap();
    stop_at.set(clock.0.get() + 1_000_000);
    let mut turning = false;
    struct Watch<'a>(&'a mut bool);
    impl WheelObserver<FakeBus> for Watch<'_> {
        fn before(&mut self, _: &mut FakeBus, _: u8) {}
        fn after(&mut self, _: &mut FakeBus, _: u8, _: f64) -> Option<f64> {
            *self.0 = true; // reached only by a jog that ran to its end
            None
        }
    }
    let e = p
        .jog(&r, &JogOptions::new(1), &mut Watch(&mut turning))
        .unwrap_err();
    println!("{e}");
    assert_eq!(e.node, 1);
    assert!(e.to_string().contains("interrupted"), "{e}");
    assert!(!turning);
    assert!(p.bus.drive(1).wheel_angle().abs() > 0.1, "it had turned");
    assert_ne!(p.bus.drive(1).state(), State::OperationEnabled);
    assert_eq!(p.bus.drive(1).target_velocity(), 0);
    assert!(p.bus.drive(1).wheel_velocity().abs() < 1e-9);
}

/// `moca drives probe` refuses before it touches the bus: a jog without a terminal and without
/// the flag, a node not in [base.node_ids], a bad configuration (file, line, field, reason).
#[test]
fn the_command_refuses_a_jog_without_confirmation_and_names_bad_input() {
    let moca = env!("CARGO_BIN_EXE_moca");
    let steel =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/summit-xl-steel.toml");
    let run = |args: &[&str]| {
        let o = std::process::Command::new(moca)
            .args(["drives", "probe", "--config"])
            .args(args)
            .stdin(std::process::Stdio::null())
            .output()
            .unwrap();
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).to_string(),
        )
    };
    let s = steel.to_str().unwrap();
    let (code, err) = run(&[s, "--jog", "--node", "1"]);
    println!("{err}");
    assert_eq!(code, Some(2));
    assert!(
        err.contains("needs a confirmation typed on a terminal"),
        "{err}"
    );
    let (code, err) = run(&[s, "--jog", "--node", "9", "--yes-i-am-clear-of-the-wheels"]);
    println!("{err}");
    assert_eq!(code, Some(2));
    assert!(err.contains("--node 9: not in [base.node_ids]"), "{err}");
    let (code, err) = run(&[s, "--jog", "--node", "1", "--jog-speed", "5"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("outside 0.05..=2"), "{err}");
    let text = std::fs::read_to_string(&steel)
        .unwrap()
        .replace("gear_ratio = 12.52 ", "gear_ratio = -3 ");
    let dir = std::env::temp_dir().join(format!("drives_probe_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad_file = dir.join("drives_probe_bad.toml");
    std::fs::write(&bad_file, &text).unwrap();
    let (code, err) = run(&[bad_file.to_str().unwrap()]);
    let _ = std::fs::remove_dir_all(&dir);
    println!("{err}");
    assert_eq!(code, Some(2));
    assert!(
        err.contains("drives_probe_bad.toml:") && err.contains("base.gear_ratio: must be in"),
        "{err}"
    );
}
