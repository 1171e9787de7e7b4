//! `moca run`'s loop against in-memory fakes (simulated time): start-up through the drives'
//! boot, configuration and enabling; torque in the same tick as the status; the stops and how
//! long they take (status loss, heartbeat loss, EMCY, bus-off, MOCA_STOP, a signal mid-motion);
//! resume; `--exit-after-mission` on a fault.

mod run_common;

use moca_core::canopen_master::Request;
use moca_runtime::run::{Clock, Exit, RunOptions, Stage};
use protocol::can::cob;
use protocol::lcm::moca::Event;
use run_common::*;

fn rpdo1_controlwords(bus: &FakeBus, node: u8, from_us: u64) -> Vec<(u64, u16)> {
    let id = 0x200 + node as u16;
    bus.trace
        .iter()
        .filter(|t| t.at_us >= from_us && t.frame.id == id && t.frame.data().len() >= 2)
        .map(|t| {
            let d = t.frame.data();
            (t.at_us, u16::from_le_bytes([d[0], d[1]]))
        })
        .collect()
}

fn rpdo1_target(bus: &FakeBus, node: u8, from_us: u64) -> Vec<(u64, i32)> {
    let id = 0x200 + node as u16;
    bus.trace
        .iter()
        .filter(|t| t.at_us >= from_us && t.frame.id == id && t.frame.data().len() >= 6)
        .map(|t| {
            let d = t.frame.data();
            (t.at_us, i32::from_le_bytes([d[2], d[3], d[4], d[5]]))
        })
        .collect()
}

/// Quick stop in CiA 402: bit 2 (quick stop, active low) cleared with bit 1 set: 0x0002.
fn is_quick_stop(cw: u16) -> bool {
    cw & 0x0006 == 0x0002
}

/// Steps the loop until it exits (at most 5000 ticks).
fn step_until_exit(lp: &mut TestLoop) -> Option<Exit> {
    (0..5000).find_map(|_| lp.step())
}

/// Every drive got the quick stop, then disable voltage (controlword 0x0000), after `t0`.
fn assert_quick_stop_then_disable(bus: &FakeBus, t0: u64) {
    for node in 1..=4u8 {
        let cws = rpdo1_controlwords(bus, node, t0);
        let q = cws.iter().position(|(_, cw)| is_quick_stop(*cw));
        let d = cws.iter().position(|(_, cw)| *cw & 0x0002 == 0);
        assert!(q.is_some() && d.is_some() && q < d, "node {node}: {cws:?}");
    }
}

#[test]
fn starts_and_answers_every_status_in_the_same_tick() {
    let (mut lp, mut ev, mut tel) = make_loop(true, RunOptions::default());
    until_running(&mut lp, &mut tel);
    let t_run = lp.clock().now_us();
    let before = lp.arm().commands_sent;
    for _ in 0..500 {
        assert!(lp.step().is_none());
    }
    // One command per status, and each stamped with the wall clock of its own tick.
    assert_eq!(lp.arm().commands_sent - before, 500);
    let sent: Vec<_> = lp.arm().sent.iter().filter(|s| s.at_us > t_run).collect();
    assert_eq!(sent.len(), 500);
    for w in sent.windows(2) {
        assert_eq!(w[1].at_us - w[0].at_us, 1000);
        assert_eq!(w[1].utime - w[0].utime, 1000);
        // torque rate limit: 1 Nm per 1 ms tick
        for j in 0..7 {
            assert!((w[1].tau[j] - w[0].tau[j]).abs() <= 1.0 + 1e-9);
        }
    }
    // Base cycles every 10th tick: SYNC (0x080) 50 times in 500 ticks.
    let bus = &lp.base_mut().unwrap().0;
    let syncs = bus
        .trace
        .iter()
        .filter(|t| t.at_us > t_run && t.frame.id == cob::SYNC)
        .count();
    assert!((49..=51).contains(&syncs), "{syncs} SYNCs");
    // Every drive in operation enabled; the mission's first phase started.
    assert!(lp.master().unwrap().all_operation_enabled());
    let e = events(&mut ev);
    assert!(
        e.iter().any(|(_, r)| r.contains("phase 0 started")),
        "{e:?}"
    );
    assert!(!e.iter().any(|(s, _)| *s == Event::SEVERITY_FAULT), "{e:?}");
    assert!(lp.stats().late == 0);
    // The latency path's stages (issue 16): one sample of each loop stage per status tick, the
    // tick's own time nonzero; the fake link measures no receive.
    let sg = &lp.stats().stages;
    let n = lp.stats().status_ticks;
    assert_eq!(
        (sg.read.count(), sg.tick.count(), sg.write.count()),
        (n, n, n)
    );
    assert_eq!(sg.receive.count(), 0);
    assert!(sg.tick.quantile_ns(0.5) > 0 && sg.tick.max_ns() >= sg.tick.quantile_ns(0.99));
}

#[test]
fn status_loss_quick_stops_the_base_and_stops_torque_within_the_timeout() {
    let (mut lp, mut ev, mut tel) = make_loop(true, RunOptions::default());
    until_running(&mut lp, &mut tel);
    for _ in 0..300 {
        lp.step();
    }
    let t_lost = lp.clock().now_us();
    lp.arm_mut().silent = true;
    let n_before = lp.arm().commands_sent;
    for _ in 0..100 {
        lp.step();
    }
    // No torque command after the status stopped: the bridge answers statuses (the real
    // driver applies the last command until it expires, then damps; the stop answers the
    // next status that arrives).
    assert_eq!(lp.arm().commands_sent, n_before);
    let e = events(&mut ev);
    assert!(
        e.iter()
            .any(|(s, r)| *s == Event::SEVERITY_FAULT && r.contains("no arm status")),
        "{e:?}"
    );
    assert_eq!(lp.master().unwrap().request(), Request::QuickStop);
    // The first RPDO1 with the quick-stop controlword, per drive: within the 10 ms status
    // timeout plus one base cycle (10 ticks of at most 2 ms without status).
    let bus = &lp.base_mut().unwrap().0;
    for node in 1..=4u8 {
        let cws = rpdo1_controlwords(bus, node, t_lost);
        let (t, _) = cws
            .iter()
            .find(|(_, cw)| is_quick_stop(*cw))
            .unwrap_or_else(|| panic!("node {node}: no quick stop in {cws:?}"));
        let dt = t - t_lost;
        assert!(
            dt <= 10_000 + 22_000,
            "node {node}: quick stop after {dt} us"
        );
        // and the target velocity is zero from then on
        assert!(rpdo1_target(bus, node, *t).iter().all(|(_, v)| *v == 0));
    }
}

#[test]
fn heartbeat_loss_emcy_and_bus_off_each_stop_the_robot() {
    for case in ["heartbeat", "emcy", "bus-off"] {
        let (mut lp, mut ev, mut tel) = make_loop(true, RunOptions::default());
        until_running(&mut lp, &mut tel);
        for _ in 0..200 {
            lp.step();
        }
        let t0 = lp.clock().now_us();
        {
            let bus = &mut lp.base_mut().unwrap().0;
            match case {
                "heartbeat" => bus.drive(3).set_heartbeat_stopped(true),
                "emcy" => bus.drive(2).inject_fault(0x2310),
                _ => {
                    bus.inject_error = Some(moca_core::can_errors::ErrorFrame {
                        class: moca_runtime::run::io::CAN_ERR_BUSOFF,
                        data: [0; 8],
                    })
                }
            }
        }
        let mut t_fault = None;
        for _ in 0..200 {
            lp.step();
            let e = events(&mut ev);
            if let Some((_, r)) = e.iter().find(|(s, _)| *s == Event::SEVERITY_FAULT) {
                t_fault.get_or_insert((lp.clock().now_us(), r.clone()));
            }
        }
        let (t, reason) = t_fault.unwrap_or_else(|| panic!("{case}: no fault"));
        // An injected drive fault sends EMCY and leaves operation enabled: either may come first.
        let want: &[&str] = match case {
            "heartbeat" => &["heartbeat"],
            "emcy" => &["emergency", "left operation enabled"],
            _ => &["bus-off"],
        };
        assert!(want.iter().any(|w| reason.contains(w)), "{case}: {reason}");
        // heartbeat consumer 50 ms + one producer period; the others at once
        let limit = if case == "heartbeat" { 80_000 } else { 3_000 };
        assert!(t - t0 <= limit, "{case}: fault after {} us", t - t0);
        assert_eq!(lp.master().unwrap().request(), Request::QuickStop, "{case}");
        // The arm's controlled stop answers every status after the fault (never silence),
        // within the torque-rate limit of the command before it.
        let sent = &lp.arm().sent;
        let after: Vec<_> = sent.iter().filter(|s| s.at_us > t).collect();
        assert!(
            after.len() >= 150,
            "{case}: {} stop commands after the fault",
            after.len()
        );
        for w in sent.windows(2).filter(|w| w[1].at_us > t) {
            for j in 0..7 {
                assert!(
                    (w[1].tau[j] - w[0].tau[j]).abs() <= 1.0 + 1e-9,
                    "{case}: joint {j}"
                );
            }
        }
    }
}

#[test]
fn moca_stop_then_resume_commands_again() {
    let (mut lp, mut ev, mut tel) = make_loop(false, RunOptions::default());
    until_running(&mut lp, &mut tel);
    for _ in 0..100 {
        lp.step();
    }
    lp.arm_mut().pending.stop = true;
    for _ in 0..100 {
        lp.step();
    }
    let n = lp.arm().commands_sent;
    for _ in 0..50 {
        lp.step();
    }
    // Stopped, the arm gets the stop on every status (damping, then the hold).
    assert_eq!(
        lp.arm().commands_sent,
        n + 50,
        "the stop is commanded while stopped"
    );
    assert_eq!(lp.master().unwrap().request(), Request::QuickStop);
    lp.arm_mut().pending.resume = Some(moca_core::safety::ACK_ALL);
    for _ in 0..2000 {
        lp.step();
    }
    assert!(
        lp.arm().commands_sent > n + 1000,
        "no torque after the resume"
    );
    assert!(lp.master().unwrap().all_operation_enabled());
    let e = events(&mut ev);
    assert!(e.iter().any(|(_, r)| r.contains("MOCA_STOP")), "{e:?}");
    assert!(e.iter().any(|(_, r)| r == "resumed"), "{e:?}");
}

#[test]
fn a_signal_mid_motion_is_a_controlled_stop() {
    let (mut lp, mut ev, mut tel) = make_loop(true, RunOptions::default());
    until_running(&mut lp, &mut tel);
    for _ in 0..1500 {
        lp.step();
    }
    let t0 = lp.clock().now_us();
    let tau0 = lp.arm().sent.last().unwrap().tau;
    lp.request_stop("SIGTERM");
    let exit = step_until_exit(&mut lp);
    let exit = exit.expect("no exit after the stop");
    assert_eq!(exit.code, 0, "{exit:?}");
    assert!(exit.reason.contains("SIGTERM"));
    // The torque ramps within the rate limit into the stop: damping, then the hold once the
    // arm is still; this fake arm stands still at its pose, so the hold's torque is zero and
    // the loop exits after the hold answered a few statuses.
    let after: Vec<_> = lp.arm().sent.iter().filter(|s| s.at_us > t0).collect();
    let mut prev = tau0;
    for s in &after {
        for j in 0..7 {
            assert!(
                (s.tau[j] - prev[j]).abs() <= 1.0 + 1e-9,
                "jump {prev:?} -> {:?}",
                s.tau
            );
        }
        prev = s.tau;
    }
    let zeros = after.iter().rev().take_while(|s| s.tau == [0.0; 7]).count();
    assert!(zeros >= 10, "{zeros} hold commands (zero here) at the end");
    // The base: quick stop, then disable voltage (controlword 0x0000) before exit.
    assert_quick_stop_then_disable(&lp.base_mut().unwrap().0, t0);
    assert!(matches!(lp.stage(), Stage::Done(_)));
    let e = events(&mut ev);
    assert!(
        e.iter().any(|(_, r)| r.contains("controlled stop")),
        "{e:?}"
    );
}

#[test]
fn exit_after_mission_exits_nonzero_with_the_reason_on_a_fault() {
    let opts = RunOptions {
        exit_after_mission: true,
        ..RunOptions::default()
    };
    let (mut lp, _ev, mut tel) = make_loop(true, opts);
    until_running(&mut lp, &mut tel);
    for _ in 0..100 {
        lp.step();
    }
    lp.arm_mut().silent = true;
    let mut exit = None;
    for _ in 0..2000 {
        if let Some(e) = lp.step() {
            exit = Some(e);
            break;
        }
    }
    let exit = exit.expect("no exit");
    assert_eq!(exit.code, 1);
    assert!(exit.reason.contains("no arm status"), "{}", exit.reason);
}

#[test]
fn a_signal_before_the_wheels_turn_still_quick_stops_before_disabling() {
    // The wheels read still at the stop (velocity actual 0: the base has not started, or
    // moves slower than the standstill threshold), yet the drives are in operation enabled
    // with a target: the quick stop must reach them before the disable (a regression: the
    // disable used to replace the quick stop in the same cycle when the wheels read still).
    let (mut lp, _ev, mut tel) = make_loop(true, RunOptions::default());
    until_running(&mut lp, &mut tel);
    let t0 = lp.clock().now_us();
    lp.request_stop("SIGTERM");
    let exit = step_until_exit(&mut lp);
    assert_eq!(exit.expect("no exit after the stop").code, 0);
    assert_quick_stop_then_disable(&lp.base_mut().unwrap().0, t0);
}

#[test]
fn frames_the_kernel_dropped_are_logged_and_shared() {
    let (mut lp, mut ev, mut tel) = make_loop(true, RunOptions::default());
    until_running(&mut lp, &mut tel);
    lp.base_mut().unwrap().0.rx_dropped = Some(0);
    for _ in 0..100 {
        lp.step();
    }
    let quiet = events(&mut ev);
    assert!(
        !quiet.iter().any(|(_, r)| r.contains("dropped")),
        "{quiet:?}"
    );
    lp.base_mut().unwrap().0.rx_dropped = Some(37);
    for _ in 0..100 {
        lp.step();
    }
    let e = events(&mut ev);
    assert!(
        e.iter().any(|(s, r)| *s == Event::SEVERITY_WARNING
            && r.contains("the kernel dropped 37 received frames")),
        "{e:?}"
    );
    assert_eq!(
        lp.shared()
            .can_rx_dropped
            .load(std::sync::atomic::Ordering::Relaxed),
        37
    );
}
