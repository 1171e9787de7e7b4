//! The fake Panda over real LCM on this host (udpm, ttl=0, a port per test): a peer in the test
//! answers PANDA_STATUS with PANDA_COMMAND and checks what the sim does with it, as
//! drake-franka-driver would: status fields, a command held until it expires, then the driver's
//! damping; expired commands dropped (damping), a wrong-mode command or a reflex ending the
//! status stream (the rest of the sim going on), the supervisor's restart, the driver's clock
//! offset, the success rate, lockstep stepping exactly once per command, the gripper, the
//! ground truth. Needs the multicast route (`ip route add 224.0.0.0/4 dev lo`).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use controller::model::Model;
use moca_lcm::{Channel, Lcm};
use protocol::lcm::{Event, GripperCommand, PandaCommand, PandaStatus, SimGroundTruth};
use sim::clock::wall_utime;
use sim::panda_driver::DRIVER_KD;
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

    /// Sends `c` with joint torque `joint` replaced by NaN (the encoder refuses NaN: a finite
    /// marker is encoded and its bytes patched).
    fn send_nan(&mut self, c: &PandaCommand, joint: usize) {
        const MARK: f64 = 123_456.789_012_5;
        let mut c = c.clone();
        c.joint_torque[joint] = MARK;
        let n = c.encode(&mut self.buf).unwrap();
        let m = MARK.to_be_bytes();
        let at = (0..n - 7).find(|&i| self.buf[i..i + 8] == m).unwrap();
        self.buf[at..at + 8].copy_from_slice(&f64::NAN.to_be_bytes());
        self.lcm.publish(&self.cmd, &self.buf[..n]).unwrap();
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
        // the driver's torque control runs from the start: kMove, its damping (at rest: 0)
        assert_eq!(s.robot_mode, PandaStatus::K_MOVE, "status {k}");
        assert!(
            s.joint_torque_desired.iter().all(|&t| t == 0.0),
            "status {k}"
        );
    }
    // utime: wall clock in us since the epoch, close to now, and increasing
    let now = wall_utime();
    let last = st.last().unwrap().utime;
    assert!((now - last).abs() < 2_000_000, "utime {last} vs wall {now}");
    assert!(st.windows(2).all(|p| p[1].utime > p[0].utime));
    let span = last - st[0].utime;
    assert!(span >= 299_000, "300 ticks of 1 ms took only {span} us");
    // nobody commands: every tick missed, success rate zero, the driver damps
    assert_eq!(rep.panda.commands_missing, 300);
    assert_eq!(rep.panda.damping_ticks, 300);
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
    assert_eq!(rep.panda.commands_held, 0);
    assert_eq!(seen.last().unwrap().control_command_success_rate, 1.0);
    // the torque moved the arm
    let q0 = &seen[0].joint_position;
    let q1 = &seen.last().unwrap().joint_position;
    assert!((q1[0] - q0[0]) > 1e-6, "{q0:?} -> {q1:?}");
}

/// The driver's damping -kd * dq, dq of the status before.
fn damping(prev: &PandaStatus) -> Vec<f64> {
    (0..7)
        .map(|i| -DRIVER_KD[i] * prev.joint_velocity[i])
        .collect()
}

/// Consecutive statuses (no status lost between them).
fn pairs(st: &[PandaStatus]) -> impl Iterator<Item = (&PandaStatus, &PandaStatus)> {
    st.windows(2)
        .filter(|p| p[1].robot_utime - p[0].robot_utime == 1000)
        .map(|p| (&p[0], &p[1]))
}

fn events(msgs: &[Msg]) -> Vec<&Event> {
    msgs.iter()
        .filter_map(|m| match m {
            Msg::Event(e) => Some(e),
            _ => None,
        })
        .collect()
}

#[test]
fn expired_commands_are_dropped_and_the_driver_damps() {
    let port = 7713;
    let mut peer = Peer::new(port);
    let (w, sc) = door_world();
    let mut cfg = realtime(port, 0.4);
    cfg.panda.driver.expire = Duration::from_millis(100);
    let sim = Sim::start(w, &sc, cfg);
    let tau = [1.0, 1.0, 1.0, 1.0, 0.1, 0.1, 0.1];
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
        statuses.push(s);
    }
    let rep = sim.join();
    assert!(rep.panda.commands_expired > 150, "{rep}");
    assert!(rep.panda.commands_applied > 50, "{rep}");
    assert!(rep.panda.commands_applied <= 151, "{rep}");
    // a fresh phase had the torque on
    assert!(statuses
        .iter()
        .any(|s| s.robot_utime < 150_000 && s.joint_torque_desired.as_slice() == tau));
    // in the stale phase every tick is the driver's damping of the velocity it had
    let mut n = 0;
    let mut moving = false;
    for (prev, s) in pairs(&statuses).filter(|(_, s)| s.robot_utime >= 160_000) {
        assert_eq!(s.joint_torque_desired.as_slice(), damping(prev), "{rep}");
        moving |= s.joint_torque_desired.iter().any(|&t| t.abs() > 1e-3);
        n += 1;
    }
    assert!(n > 100, "{n} stale pairs; {rep}");
    assert!(moving, "the arm moved when the damping took over");
    let (last, at150) = (
        statuses.last().unwrap(),
        statuses.iter().find(|s| s.robot_utime >= 150_000).unwrap(),
    );
    let norm = |s: &PandaStatus| s.joint_velocity.iter().map(|v| v * v).sum::<f64>().sqrt();
    assert!(
        norm(last) < 0.1 * norm(at150),
        "damped: {} -> {}",
        norm(at150),
        norm(last)
    );
    assert_eq!(last.robot_mode, PandaStatus::K_MOVE);
    // expired commands did arrive in time: they do not lower the success rate by themselves
    assert!(
        last.control_command_success_rate > 0.5,
        "{}",
        last.control_command_success_rate
    );
}

/// One command and then none: the driver applies it tick after tick until it is 100 ms old by
/// its wall clock, then damps.
#[test]
fn a_command_not_renewed_is_held_until_it_expires_then_the_driver_damps() {
    let port = 7871;
    let mut peer = Peer::new(port);
    let (w, sc) = door_world();
    let sim = Sim::start(w, &sc, realtime(port, 0.35));
    let tau = [0.2, 0.2, 0.2, 0.2, 0.02, 0.02, 0.02];
    let mut other = Vec::new();
    let mut statuses = Vec::new();
    let mut sent = None;
    while let Some(s) = peer.next_status(Duration::from_millis(500), &mut other) {
        if sent.is_none() && s.robot_utime >= 20_000 {
            let u = wall_utime();
            peer.send(&PandaCommand::torque(u, &tau));
            sent = Some(u);
        }
        statuses.push(s);
    }
    let rep = sim.join();
    let u = sent.unwrap();
    assert_eq!(rep.panda.commands_applied, 1, "{rep}");
    assert_eq!(rep.panda.commands_expired, 1, "{rep}");
    assert!(rep.panda.commands_held >= 80, "{rep}");
    let first = statuses
        .iter()
        .position(|s| s.joint_torque_desired.as_slice() == tau)
        .expect("the command was applied");
    let (mut held, mut damped) = (0, 0);
    for (prev, s) in pairs(&statuses[first..]) {
        let age = s.utime - u;
        if age <= 99_000 {
            assert_eq!(
                s.joint_torque_desired.as_slice(),
                tau,
                "age {age} us; {rep}"
            );
            held += 1;
        } else if age >= 101_500 {
            assert_eq!(
                s.joint_torque_desired.as_slice(),
                damping(prev),
                "age {age} us"
            );
            damped += 1;
        }
    }
    assert!(
        held >= 70 && damped >= 100,
        "held {held}, damped {damped}; {rep}"
    );
    assert!(statuses.iter().all(|s| s.robot_mode == PandaStatus::K_MOVE));
}

#[test]
fn a_wrong_mode_command_ends_the_status_stream_and_the_rest_keeps_running() {
    let port = 7714;
    let mut peer = Peer::new(port);
    let (w, sc) = door_world();
    let sim = Sim::start(w, &sc, lockstep(port, 10_000));
    let mut other = Vec::new();
    for k in 0..=10 {
        let s = peer
            .next_status(Duration::from_secs(5), &mut other)
            .unwrap_or_else(|| panic!("no status {k}"));
        assert_eq!(s.robot_mode, PandaStatus::K_MOVE);
        let mut c = PandaCommand::torque(s.utime, &[0.1; 7]);
        if k == 10 {
            // position mode expected, with 7 torques: DRAKE_THROW_UNLESS
            c.control_mode_expected = PandaStatus::CONTROL_MODE_POSITION;
        }
        peer.send(&c);
    }
    // the driver exited: no status any more, the ground truth goes on (lockstep ticks by the
    // wall clock while there is no status to answer)
    let msgs = peer.pump(Duration::from_millis(600));
    let rep = sim.stop();
    let statuses = msgs.iter().filter(|m| matches!(m, Msg::Status(_))).count();
    let truth = msgs.iter().filter(|m| matches!(m, Msg::Truth(_))).count();
    assert_eq!(statuses, 0, "{rep}");
    assert!(
        truth >= 20,
        "{truth} ground-truth messages after the exit; {rep}"
    );
    assert!(rep.ticks > 11 + 200, "{rep}");
    assert_eq!(rep.panda.status_published, 11, "{rep}");
    assert_eq!(rep.panda.mode_errors, 1, "{rep}");
    assert_eq!(rep.panda.driver_exits, 1, "{rep}");
    assert_eq!(rep.panda.driver_restarts, 0, "{rep}");
    assert_eq!(rep.panda.commands_applied, 10, "{rep}");
    let ev = events(&other.into_iter().chain(msgs).collect::<Vec<_>>())
        .into_iter()
        .cloned()
        .collect::<Vec<_>>();
    assert_eq!(ev.len(), 1, "{ev:?}");
    assert_eq!(ev[0].severity, Event::SEVERITY_FAULT);
    assert!(
        ev[0].reason.contains("panda driver exited"),
        "{}",
        ev[0].reason
    );
}

/// A NaN torque: the world's arm reflexes (libfranka: an exception), the driver exits, and its
/// supervisor restarts it 200 ms later: statuses again, nothing held (damping), then fresh
/// commands are applied.
#[test]
fn a_reflex_ends_the_stream_and_the_supervisor_restarts_the_driver() {
    let port = 7872;
    let mut peer = Peer::new(port);
    let (w, sc) = door_world();
    let mut cfg = realtime(port, 1.0);
    cfg.panda.driver.restart_after = Some(Duration::from_millis(200));
    let sim = Sim::start(w, &sc, cfg);
    let tau = [0.1, 0.1, 0.1, 0.1, 0.01, 0.01, 0.01];
    let mut other = Vec::new();
    let mut statuses = Vec::new();
    let mut nan_sent = None;
    while let Some(s) = peer.next_status(Duration::from_millis(600), &mut other) {
        let c = PandaCommand::torque(s.utime, &tau);
        if nan_sent.is_none() && s.robot_utime >= 100_000 {
            peer.send_nan(&c, 2);
            nan_sent = Some(s.robot_utime);
        } else if nan_sent.is_none_or(|t| s.robot_utime > t + 10_000) {
            // (silent for 10 ms after the NaN, so that no newer command supersedes it)
            peer.send(&c);
        }
        statuses.push(s);
    }
    other.extend(peer.pump(Duration::from_millis(50)));
    let rep = sim.join();
    assert_eq!(rep.reflexes, 1, "{rep}");
    assert_eq!(rep.panda.driver_exits, 1, "{rep}");
    assert_eq!(rep.panda.driver_restarts, 1, "{rep}");
    // the gap in the stream: from the last status before the reflex to the first after
    let gap = statuses
        .windows(2)
        .map(|p| (p[1].utime - p[0].utime, &p[1]))
        .max_by_key(|(g, _)| *g)
        .unwrap();
    assert!(
        gap.0 >= 200_000 && gap.0 < 400_000,
        "gap {} us; {rep}",
        gap.0
    );
    let after = statuses
        .iter()
        .position(|s| std::ptr::eq(s, gap.1))
        .unwrap();
    // the last status before the exit still shows kMove (libfranka throws before the next
    // callback), the first after the restart too (its torque control started), with no torque:
    // the arm was recovered and is still, the new driver has no command
    assert_eq!(statuses[after - 1].robot_mode, PandaStatus::K_MOVE);
    let s = &statuses[after];
    assert_eq!(s.robot_mode, PandaStatus::K_MOVE);
    assert!(
        s.joint_velocity.iter().all(|&v| v == 0.0),
        "{:?}",
        s.joint_velocity
    );
    assert!(s.joint_torque_desired.iter().all(|&t| t == 0.0));
    // fresh commands are applied again
    assert!(
        statuses[after..]
            .iter()
            .filter(|s| s.joint_torque_desired.as_slice() == tau)
            .count()
            > 300,
        "{rep}"
    );
    let ev = events(&other);
    let has = |t: &str| ev.iter().any(|e| e.reason.contains(t));
    assert!(has("arm reflex at"), "{ev:?}");
    assert!(has("panda driver exited"), "{ev:?}");
    assert!(has("restarted by its supervisor"), "{ev:?}");
}

/// The fake driver's clock 400 ms ahead: statuses carry its clock; a bridge copying the status
/// utime is in time, one stamping its own (true) clock is 400 ms off and every command expires;
/// lockstep advances in both cases.
#[test]
fn a_clock_offset_shifts_status_utime_and_expiry_and_lockstep_still_advances() {
    let port = 7873;
    let mut peer = Peer::new(port);
    let (w, sc) = door_world();
    let mut cfg = lockstep(port, 2_000);
    cfg.panda.driver.clock_offset_us = 400_000;
    let sim = Sim::start(w, &sc, cfg);
    let tau = [0.1, 0.1, 0.1, 0.1, 0.01, 0.01, 0.01];
    let mut other = Vec::new();
    let t0 = Instant::now();
    for k in 0..40 {
        let s = peer
            .next_status(Duration::from_secs(5), &mut other)
            .unwrap_or_else(|| panic!("no status {k}"));
        let skew = s.utime - wall_utime();
        assert!(
            (skew - 400_000).abs() < 50_000,
            "status {k}: utime {} us ahead",
            skew
        );
        if (1..=20).contains(&k) {
            assert_eq!(s.joint_torque_desired.as_slice(), tau, "status {k}");
        } else if k > 20 {
            assert_ne!(s.joint_torque_desired.as_slice(), tau, "status {k}");
        }
        let u = if k < 20 { s.utime } else { wall_utime() };
        peer.send(&PandaCommand::torque(u, &tau));
    }
    let rep = sim.stop();
    assert!(t0.elapsed() < Duration::from_secs(10), "lockstep waited");
    assert_eq!(rep.lockstep_timeouts, 0, "{rep}");
    assert_eq!(rep.panda.commands_applied, 20, "{rep}");
    assert!(rep.panda.commands_expired >= 19, "{rep}");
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
    // a tick that waited 150 ms for its command finds the held one older than 100 ms: dropped,
    // the driver damps (nothing is held over a lockstep timeout longer than the expiry)
    assert_eq!(rep.panda.commands_held, 0, "{rep}");
    assert_eq!(
        rep.panda.commands_expired, rep.panda.commands_missing,
        "{rep}"
    );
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
