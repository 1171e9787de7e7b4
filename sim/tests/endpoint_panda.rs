//! The fake Panda over real LCM on this host (udpm, ttl=0, a port per test): a peer in the test
//! answers PANDA_STATUS with PANDA_COMMAND and checks what the sim does with it, as
//! drake-franka-driver would: status fields, expired commands dropped (zero torque), mode errors,
//! the success rate, lockstep stepping exactly once per command, the gripper, the ground truth.
//! Needs the multicast route (`ip route add 224.0.0.0/4 dev lo`).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use controller::model::Model;
use moca_lcm::{Channel, Lcm};
use protocol::lcm::{Event, GripperCommand, PandaCommand, PandaStatus, SimGroundTruth};
use sim::clock::wall_utime;
use sim::runner::{world_for, ClockMode, RunConfig, RunReport, Runner};
use sim::scenario::{ArmSection, Scenario, DOOR_Q0};
use sim::world::World;

fn url(port: u16) -> String {
    format!("udpm://239.255.76.67:{port}?ttl=0")
}

enum Msg {
    Status(Box<PandaStatus>),
    Event(Event),
    Truth(SimGroundTruth),
}

/// The test's side of the wires.
struct Peer {
    lcm: Lcm,
    rx: mpsc::Receiver<Msg>,
    cmd: Channel,
    grip: Channel,
    buf: Vec<u8>,
}

impl Peer {
    fn new(port: u16) -> Peer {
        let mut lcm = Lcm::new(&url(port)).expect("LCM: is there a multicast route?");
        let (tx, rx) = mpsc::channel();
        let t = tx.clone();
        let s = lcm
            .subscribe("PANDA_STATUS", move |m| {
                let _ = t.send(Msg::Status(Box::new(PandaStatus::decode(m.data).unwrap())));
            })
            .unwrap();
        lcm.set_queue_capacity(&s, 0).unwrap();
        let t = tx.clone();
        lcm.subscribe("MOCA_EVENT", move |m| {
            let _ = t.send(Msg::Event(Event::decode(m.data).unwrap()));
        })
        .unwrap();
        lcm.subscribe("MOCA_SIM_TRUTH", move |m| {
            let _ = tx.send(Msg::Truth(SimGroundTruth::decode(m.data).unwrap()));
        })
        .unwrap();
        Peer {
            lcm,
            rx,
            cmd: Channel::new("PANDA_COMMAND").unwrap(),
            grip: Channel::new("MOCA_GRIPPER_CMD").unwrap(),
            buf: vec![0; 4096],
        }
    }

    fn send(&mut self, c: &PandaCommand) {
        self.lcm
            .publish_message(&self.cmd, c, &mut self.buf)
            .unwrap();
    }

    fn grip(&mut self, action: i8) {
        let g = GripperCommand {
            utime: wall_utime(),
            action,
            width: 0.0,
            force: 10.0,
        };
        self.lcm
            .publish_message(&self.grip, &g, &mut self.buf)
            .unwrap();
    }

    /// Handles LCM for up to `t` and returns what arrived.
    fn pump(&mut self, t: Duration) -> Vec<Msg> {
        let end = Instant::now() + t;
        let mut out = Vec::new();
        while Instant::now() < end {
            if self.lcm.handle_timeout(Duration::from_millis(2)).unwrap() {
                while let Ok(m) = self.rx.try_recv() {
                    out.push(m);
                }
            }
        }
        while let Ok(m) = self.rx.try_recv() {
            out.push(m);
        }
        out
    }

    /// The next status, waiting up to `t`; other messages go to `other`.
    fn next_status(&mut self, t: Duration, other: &mut Vec<Msg>) -> Option<PandaStatus> {
        let end = Instant::now() + t;
        loop {
            while let Ok(m) = self.rx.try_recv() {
                match m {
                    Msg::Status(s) => return Some(*s),
                    m => other.push(m),
                }
            }
            if Instant::now() >= end {
                return None;
            }
            self.lcm.handle_timeout(Duration::from_millis(2)).unwrap();
        }
    }
}

struct Sim {
    stop: Arc<AtomicBool>,
    handle: JoinHandle<RunReport>,
}

impl Sim {
    fn start(world: World, sc: &Scenario, cfg: RunConfig) -> Sim {
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let sc = sc.clone();
        let handle = std::thread::spawn(move || {
            let mut r = Runner::new(world, &sc, cfg).unwrap();
            r.run(&s).unwrap()
        });
        Sim { stop, handle }
    }
    fn stop(self) -> RunReport {
        self.stop.store(true, Ordering::Relaxed);
        self.handle.join().unwrap()
    }
    fn join(self) -> RunReport {
        self.handle.join().unwrap()
    }
}

fn door_world() -> (World, Scenario) {
    let sc = Scenario::door();
    (world_for(Model::moca_default(), &sc, false).unwrap(), sc)
}

fn lockstep(port: u16, timeout_ms: u64) -> RunConfig {
    let mut c = RunConfig::new(&url(port));
    c.clock = ClockMode::Lockstep {
        timeout: Duration::from_millis(timeout_ms),
    };
    c
}

fn realtime(port: u16, seconds: f64) -> RunConfig {
    let mut c = RunConfig::new(&url(port));
    c.duration = Some(seconds);
    c
}

#[test]
fn status_is_published_every_tick_like_the_driver() {
    let port = 7711;
    let mut peer = Peer::new(port);
    let (w, sc) = door_world();
    let sim = Sim::start(w, &sc, realtime(port, 0.3));
    let msgs = peer.pump(Duration::from_millis(1500));
    let rep = sim.join();
    let st: Vec<&PandaStatus> = msgs
        .iter()
        .filter_map(|m| match m {
            Msg::Status(s) => Some(&**s),
            _ => None,
        })
        .collect();
    // one status before the first tick, then one per tick
    assert_eq!(rep.ticks, 300);
    assert_eq!(st.len() as u64, rep.ticks + 1, "{rep}");
    for (k, s) in st.iter().enumerate() {
        assert_eq!(
            s.robot_utime,
            k as i64 * 1000,
            "robot_utime is sim time in us"
        );
        assert_eq!(s.control_mode, PandaStatus::CONTROL_MODE_TORQUE);
        assert_eq!(s.joint_position.len(), 7);
        assert_eq!(s.joint_torque_external.len(), 7);
        assert_eq!(s.robot_mode, PandaStatus::K_IDLE, "no command yet: idle");
    }
    // utime: wall clock in us since the epoch, close to now, and increasing
    let now = wall_utime();
    let last = st.last().unwrap().utime;
    assert!((now - last).abs() < 2_000_000, "utime {last} vs wall {now}");
    assert!(st.windows(2).all(|p| p[1].utime > p[0].utime));
    let span = last - st[0].utime;
    assert!(span >= 299_000, "300 ticks of 1 ms took only {span} us");
    // nobody commands: every tick missed, success rate zero
    assert_eq!(rep.panda.commands_missing, 300);
    assert_eq!(st.last().unwrap().control_command_success_rate, 0.0);
    assert_eq!(st[0].joint_position.as_slice(), &DOOR_Q0);
}

/// Lockstep: the sim publishes status k, waits for the command answering it, steps once.
#[test]
fn lockstep_advances_exactly_one_tick_per_command() {
    let port = 7712;
    let mut peer = Peer::new(port);
    let (w, sc) = door_world();
    let sim = Sim::start(w, &sc, lockstep(port, 10_000));
    let mut other = Vec::new();
    let tau = [0.5, -0.5, 0.25, 0.0, 0.1, -0.1, 0.05];
    let n = 50;
    let mut seen = Vec::new();
    for k in 0..=n {
        let s = peer
            .next_status(Duration::from_secs(5), &mut other)
            .unwrap_or_else(|| panic!("no status {k}"));
        assert_eq!(s.robot_utime, k * 1000, "status {k}");
        if k > 0 {
            // the command answering status k-1 was applied in tick k
            assert_eq!(s.joint_torque_desired.as_slice(), &tau, "status {k}");
            assert_eq!(s.robot_mode, PandaStatus::K_MOVE);
        }
        seen.push(s.clone());
        if k < n {
            peer.send(&PandaCommand::torque(s.utime, &tau));
        }
    }
    // no command for the last status: the sim waits and publishes nothing
    assert!(
        peer.next_status(Duration::from_millis(300), &mut other)
            .is_none(),
        "stepped without a command"
    );
    let rep = sim.stop();
    assert_eq!(rep.ticks, n as u64);
    assert_eq!(rep.lockstep_timeouts, 0);
    assert_eq!(rep.panda.commands_applied, n as u64);
    assert_eq!(rep.panda.commands_missing, 0);
    assert_eq!(seen.last().unwrap().control_command_success_rate, 1.0);
    // the torque moved the arm
    let q0 = &seen[0].joint_position;
    let q1 = &seen.last().unwrap().joint_position;
    assert!((q1[0] - q0[0]) > 1e-6, "{q0:?} -> {q1:?}");
}

#[test]
fn expired_commands_are_dropped_and_torque_falls_to_zero() {
    let port = 7713;
    let mut peer = Peer::new(port);
    let (w, sc) = door_world();
    let mut cfg = realtime(port, 0.4);
    cfg.panda.expire = Duration::from_millis(100);
    let sim = Sim::start(w, &sc, cfg);
    let tau = [1.0; 7];
    let mut other = Vec::new();
    let mut statuses = Vec::new();
    // the first 150 ticks (sim time): fresh commands; then commands stamped 150 ms in the past
    while let Some(s) = peer.next_status(Duration::from_millis(500), &mut other) {
        let stale = s.robot_utime >= 150_000;
        let u = if stale {
            wall_utime() - 150_000
        } else {
            wall_utime()
        };
        peer.send(&PandaCommand::torque(u, &tau));
        statuses.push((stale, s));
    }
    let rep = sim.join();
    assert!(rep.panda.commands_expired > 150, "{rep}");
    assert!(rep.panda.commands_applied > 50, "{rep}");
    assert!(rep.panda.commands_applied <= 151, "{rep}");
    // a fresh phase had the torque on; the end of the stale phase has zero torque
    assert!(statuses
        .iter()
        .any(|(stale, s)| !stale && s.joint_torque_desired.as_slice() == tau));
    let (_, last) = statuses.last().unwrap();
    assert_eq!(last.joint_torque_desired.as_slice(), &[0.0; 7], "{rep}");
    // expired commands did arrive in time: they do not lower the success rate by themselves
    assert!(
        last.control_command_success_rate > 0.5,
        "{}",
        last.control_command_success_rate
    );
}

#[test]
fn a_mode_mismatch_is_an_error_and_the_arm_gets_zero_torque() {
    let port = 7714;
    let mut peer = Peer::new(port);
    let (w, sc) = door_world();
    let sim = Sim::start(w, &sc, lockstep(port, 10_000));
    let mut other = Vec::new();
    let mut last = None;
    for k in 0..20 {
        let s = peer
            .next_status(Duration::from_secs(5), &mut other)
            .unwrap();
        if k > 1 {
            assert_eq!(s.joint_torque_desired.as_slice(), &[0.0; 7], "status {k}");
        }
        // position mode expected, with 7 torques: wrong mode
        let mut c = PandaCommand::torque(s.utime, &[2.0; 7]);
        c.control_mode_expected = PandaStatus::CONTROL_MODE_POSITION;
        if k % 2 == 1 {
            // right mode but wrong counts
            c.control_mode_expected = PandaStatus::CONTROL_MODE_TORQUE;
            let _ = c.joint_velocity.push(0.0);
        }
        peer.send(&c);
        last = Some(s);
    }
    let _ = peer
        .next_status(Duration::from_secs(5), &mut other)
        .unwrap();
    other.extend(peer.pump(Duration::from_millis(100)));
    let rep = sim.stop();
    assert_eq!(rep.panda.mode_errors, 20, "{rep}");
    assert_eq!(rep.panda.commands_applied, 0);
    assert_eq!(
        last.unwrap().robot_mode,
        PandaStatus::K_MOVE,
        "zero torque is applied"
    );
    let ev: Vec<&Event> = other
        .iter()
        .filter_map(|m| match m {
            Msg::Event(e) => Some(e),
            _ => None,
        })
        .collect();
    assert_eq!(ev.len(), 1, "one event per second of mode errors");
    assert_eq!(ev[0].severity, Event::SEVERITY_FAULT);
    assert!(ev[0].reason.contains("mode error"), "{}", ev[0].reason);
}

/// Every tenth status goes unanswered: lockstep times out, steps it as missed, and the success
/// rate over the last 100 ticks is exactly 0.9.
#[test]
fn missing_commands_lower_the_success_rate() {
    let port = 7715;
    let mut peer = Peer::new(port);
    let (w, sc) = door_world();
    let sim = Sim::start(w, &sc, lockstep(port, 150));
    let mut other = Vec::new();
    let mut rates = Vec::new();
    for k in 0..=200i64 {
        let s = peer
            .next_status(Duration::from_secs(5), &mut other)
            .unwrap();
        assert_eq!(s.robot_utime, k * 1000);
        rates.push(s.control_command_success_rate);
        if k % 10 != 9 {
            peer.send(&PandaCommand::torque(s.utime, &[0.0; 7]));
        }
    }
    let rep = sim.stop();
    assert_eq!(*rates.last().unwrap(), 0.9, "{rep}");
    assert_eq!(rates[10], 0.9, "9 of the first 10 ticks had a command");
    assert_eq!(rep.lockstep_timeouts, rep.panda.commands_missing, "{rep}");
    assert!(rep.panda.commands_missing >= 20, "{rep}");
}

#[test]
fn a_grasp_far_from_the_handle_fails_visibly() {
    let port = 7716;
    let mut peer = Peer::new(port);
    let (w, sc) = door_world();
    let sim = Sim::start(w, &sc, realtime(port, 0.3));
    std::thread::sleep(Duration::from_millis(50));
    peer.grip(GripperCommand::ACTION_GRASP);
    let msgs = peer.pump(Duration::from_millis(1000));
    let rep = sim.join();
    let ev: Vec<&Event> = msgs
        .iter()
        .filter_map(|m| match m {
            Msg::Event(e) => Some(e),
            _ => None,
        })
        .collect();
    assert_eq!(rep.panda.gripper_failures, 1, "{rep}");
    assert_eq!(rep.panda.grasps, 0);
    assert_eq!(ev.len(), 1);
    assert_eq!(ev[0].severity, Event::SEVERITY_WARNING);
    assert!(ev[0].reason.contains("grasp failed"), "{}", ev[0].reason);
}

/// The door moved so that its handle is at the initial TCP: the grasp holds, and the ground
/// truth (100 Hz, sim time) shows the TCP at the handle.
#[test]
fn a_grasp_at_the_handle_holds_and_the_ground_truth_follows() {
    let port = 7717;
    let mut peer = Peer::new(port);
    let mut sc = Scenario::with_arm(ArmSection::at(DOOR_Q0));
    let w = World::new(Model::moca_default(), &sc.world()).unwrap();
    let p = w.ground_truth().ee_pose.translation.vector;
    let h = w.door().handle_position();
    sc.door.hinge[0] += p[0] - h[0];
    sc.door.hinge[1] += p[1] - h[1];
    sc.door.handle_height = p[2];
    let w = world_for(Model::moca_default(), &sc, false).unwrap();
    let sim = Sim::start(w, &sc, realtime(port, 0.5));
    std::thread::sleep(Duration::from_millis(50));
    peer.grip(GripperCommand::ACTION_GRASP);
    let msgs = peer.pump(Duration::from_millis(1500));
    let rep = sim.join();
    assert_eq!(rep.panda.grasps, 1, "{rep}");
    assert_eq!(rep.panda.gripper_failures, 0);
    let truth: Vec<&SimGroundTruth> = msgs
        .iter()
        .filter_map(|m| match m {
            Msg::Truth(t) => Some(t),
            _ => None,
        })
        .collect();
    // 100 Hz over 0.5 s sim time: ticks 0, 10, ..., 500
    assert_eq!(truth.len(), 51, "{rep}");
    assert!(truth.windows(2).all(|t| t[1].utime - t[0].utime == 10_000));
    for t in &truth {
        let d: f64 = (0..3)
            .map(|i| (t.ee_position[i] - p[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(d < 0.02, "TCP {:?} vs {p:?}", t.ee_position);
    }
    assert!(msgs
        .iter()
        .any(|m| matches!(m, Msg::Event(e) if e.reason.contains("holding the handle"))));
}
