//! Latency of `moca run`'s loop over real LCM on loopback (`udpm://...?ttl=0`, a port of its
//! own): the bench plays the arm in a second thread, publishing `lcmt_panda_status` at 1 kHz by
//! absolute deadlines and receiving `lcmt_panda_command`; the bridge's [`RunLoop`] (the door
//! mission, no base) answers each status. Two figures, each p50 / p99 / max:
//! - in the loop: status handled -> command published (`RunLoop`'s own histogram), the figure
//!   the target (p99 <= 200 us) is about;
//! - round trip at the arm: status published -> command received (two LCM hops more).
//!
//! `cargo bench -p bridge --bench latency [-- TICKS]` (default 60 000 ticks after start-up).
//!
//! With `flood` (`-- TICKS flood`), issue 12's measurement in one run: the operator interface
//! on a port of its own (as `config/moca-robot.toml` has it), then three phases of TICKS each:
//! quiet; a flood of 20 000 MOCA_MODE_CMD a second on the operator port; the same flood on the
//! arm link's port (a sender on the arm's LAN). Each flood is bounded (20 000 x the phase's
//! seconds, loopback only, `ttl=0`). Printed: the round trip's p50 / p99 per phase and the
//! ratio to the quiet one.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use moca_config::{Config, Mode};
use moca_core::safety::NoPin;
use moca_core::tick::Core;
use moca_core::units::DriveUnits;
use moca_lcm::{Channel, Lcm};
use moca_runtime::run::lcm_link::LcmArm;
use moca_runtime::run::{BaseBus, BusRx, LinkError, RunLoop, RunOptions, Stage, SystemClock};
use protocol::can::message::RawFrame;
use protocol::lcm::drake::{PandaCommand, PandaStatus};
use protocol::lcm::moca::{Event, ResumeCommand};

/// No base in this bench.
struct NoBus;
impl BaseBus for NoBus {
    fn recv(&mut self) -> Result<Option<BusRx>, LinkError> {
        Ok(None)
    }
    fn send(&mut self, _: &RawFrame) -> Result<(), LinkError> {
        Ok(())
    }
}

fn wall_us() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_micros() as i64
}

fn pct(v: &mut [u64], p: f64) -> u64 {
    if v.is_empty() {
        return 0;
    }
    v.sort_unstable();
    let i = ((v.len() as f64 * p).ceil() as usize).clamp(1, v.len()) - 1;
    v[i]
}

fn main() {
    let ticks: u64 = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(60_000);
    let flood = std::env::args().any(|a| a == "flood");
    let port = 7800 + (std::process::id() % 150) * 2;
    let url = format!("udpm://239.255.76.67:{port}?ttl=0");
    let op_url = if flood {
        format!("udpm://239.255.76.67:{}?ttl=0", port + 1)
    } else {
        url.clone()
    };
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/moca-sim.toml");
    let mut cfg = Config::load(&path).expect("config/moca-sim.toml");
    cfg.lcm.url = url.clone();
    let model = cfg.load_model().expect("model");
    let mission =
        moca_config::mission::from_file(cfg.mission.file.as_ref().unwrap()).expect("mission");
    let mut cc = cfg.controller_config(moca_config::Mode::default());
    cc.initial_mode = Mode::Locomotion;
    let core = Core::new(
        &cfg.core_params(),
        model,
        cc,
        Some(mission),
        NoPin,
        NoPin,
        [0.0; 3],
    )
    .expect("core");
    let arm = LcmArm::open(&url, &op_url, &cfg.lcm.channels, cfg.lcm.commands.gate())
        .expect("LCM (is the multicast route set?)");
    let lp: RunLoop<LcmArm, NoBus, SystemClock, NoPin, NoPin> = RunLoop::new(
        core,
        arm,
        None,
        SystemClock::new(),
        DriveUnits::new(&cfg.unit_params()),
        cfg.base.node_ids.as_array(),
        RunOptions::default(),
    );
    let (etx, mut erx) = moca_runtime::telemetry::channel::<Event>();
    let mut lp = lp.with_events(etx);
    let mut faults: Vec<String> = Vec::new();

    // The arm.
    let stop = Arc::new(AtomicBool::new(false));
    let rtts = Arc::new(Mutex::new(Vec::<u64>::with_capacity(
        ticks as usize + 10_000,
    )));
    let arm_thread = {
        let (stop, rtts, url) = (stop.clone(), rtts.clone(), url.clone());
        let status_ch = cfg.lcm.channels.panda_status.clone();
        let command_ch = cfg.lcm.channels.panda_command.clone();
        let resume_ch = cfg.lcm.channels.moca_resume.clone();
        std::thread::spawn(move || {
            // The arm's driver runs real-time on a robot: so does this stand-in, a step below
            // the control thread (where permitted).
            let p = libc::sched_param { sched_priority: 70 };
            // SAFETY: the calling thread, a valid parameter.
            let _ =
                unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &p) };
            let mut lcm = Lcm::new(&url).unwrap();
            let resume = Channel::new(&resume_ch).unwrap();
            let mut rbuf = vec![0u8; ResumeCommand::MAX_ENCODED_LEN];
            let mut misses_in_a_row = 0u32;
            let mut resumes = 0u64;
            let got = Arc::new(Mutex::new(None::<(i64, Instant)>));
            let g = got.clone();
            lcm.subscribe(&command_ch, move |m| {
                if let Ok(c) = PandaCommand::decode(m.data) {
                    *g.lock().unwrap() = Some((c.utime, Instant::now()));
                }
            })
            .unwrap();
            let chan = Channel::new(&status_ch).unwrap();
            let mut s = PandaStatus {
                robot_mode: PandaStatus::K_MOVE,
                control_mode: PandaStatus::CONTROL_MODE_TORQUE,
                control_command_success_rate: 1.0,
                ..Default::default()
            };
            let q = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];
            for qi in q {
                let _ = s.joint_position.push(qi);
                for a in [
                    &mut s.joint_position_desired,
                    &mut s.joint_velocity,
                    &mut s.joint_velocity_desired,
                    &mut s.joint_acceleration_desired,
                    &mut s.joint_torque,
                    &mut s.joint_torque_desired,
                    &mut s.joint_torque_external,
                ] {
                    let _ = a.push(0.0);
                }
            }
            let mut buf = vec![0u8; PandaStatus::MAX_ENCODED_LEN];
            let period = Duration::from_millis(1);
            let mut next = Instant::now() + period;
            let mut missing = 0u64;
            while !stop.load(Ordering::Relaxed) {
                let now = Instant::now();
                if next > now {
                    std::thread::sleep(next - now);
                }
                next += period;
                s.utime = wall_us();
                s.robot_utime = s.utime;
                let t_pub = Instant::now();
                lcm.publish_message(&chan, &s, &mut buf).unwrap();
                // Wait for the answer until the next tick.
                let deadline = next;
                loop {
                    let left = deadline.saturating_duration_since(Instant::now());
                    if left.is_zero() {
                        missing += 1;
                        misses_in_a_row += 1;
                        // The bridge stopped (a fault): resume as an operator would, and go on.
                        if misses_in_a_row == 50 {
                            let r = ResumeCommand {
                                utime: wall_us(),
                                acknowledge_faults: moca_core::safety::ACK_ALL,
                            };
                            let _ = lcm.publish_message(&resume, &r, &mut rbuf);
                            resumes += 1;
                            misses_in_a_row = 0;
                        }
                        break;
                    }
                    let mut fds = [libc::pollfd {
                        fd: lcm.fileno(),
                        events: libc::POLLIN,
                        revents: 0,
                    }];
                    let ts = libc::timespec {
                        tv_sec: 0,
                        tv_nsec: left.as_nanos() as libc::c_long,
                    };
                    // SAFETY: one valid pollfd and timespec.
                    let r = unsafe { libc::ppoll(fds.as_mut_ptr(), 1, &ts, core::ptr::null()) };
                    if r > 0 {
                        lcm.handle().unwrap();
                    }
                    if let Some((u, t)) = got.lock().unwrap().take() {
                        if u >= s.utime {
                            misses_in_a_row = 0;
                            rtts.lock().unwrap().push((t - t_pub).as_micros() as u64);
                            break;
                        }
                    }
                }
            }
            (missing, resumes)
        })
    };

    let rt = moca_runtime::rt::apply(&cfg.realtime);
    eprintln!("real-time: {rt}");
    lp.begin();
    let t0 = Instant::now();
    while *lp.stage() == Stage::Starting {
        if lp.step().is_some() || t0.elapsed() > Duration::from_secs(10) {
            panic!("did not start: {:?}", lp.stage());
        }
    }
    // Measure from here.
    let warm = lp.stats().clone();
    rtts.lock().unwrap().clear();
    let start = Instant::now();
    // The flood phases: (name, the URL flooded); the first is quiet.
    let phases: Vec<(&str, Option<String>)> = if flood {
        vec![
            ("quiet", None),
            ("flood on the operator port", Some(op_url.clone())),
            ("flood on the arm link's port", Some(url.clone())),
        ]
    } else {
        vec![("quiet", None)]
    };
    let mut phase_marks = vec![];
    for (name, target) in &phases {
        let flooding = Arc::new(AtomicBool::new(target.is_some()));
        let flooder = target.clone().map(|t| {
            let (f, ch) = (flooding.clone(), cfg.lcm.channels.moca_mode_cmd.clone());
            std::thread::spawn(move || {
                let lcm = Lcm::new(&t).unwrap();
                let chan = Channel::new(&ch).unwrap();
                let mut b = [0u8; 64];
                let t0 = Instant::now();
                let mut n = 0u64;
                // 20 000 a second, in bursts of 20 every ms, until told to stop (bounded: the phase)
                while f.load(Ordering::Relaxed) && n < 20_000 * 600 {
                    for _ in 0..20 {
                        let m = protocol::lcm::moca::ModeCommand {
                            utime: wall_us(),
                            mode: 2,
                            transition_s: 1.0,
                        };
                        let _ = lcm.publish_message(&chan, &m, &mut b);
                        n += 1;
                    }
                    let due = t0 + Duration::from_micros(n * 50);
                    let now = Instant::now();
                    if due > now {
                        std::thread::sleep(due - now);
                    }
                }
                (n, t0.elapsed())
            })
        });
        let from = lp.stats().status_ticks;
        let rtt_from = rtts.lock().unwrap().len();
        while lp.stats().status_ticks - from < ticks {
            if let Some(e) = lp.step() {
                panic!("loop exited: {e:?}");
            }
            if matches!(lp.stats().ticks % 500, 0) {
                while let Some(e) = erx.pop() {
                    if e.severity == Event::SEVERITY_FAULT && faults.len() < 5 {
                        faults.push(e.reason.as_str().to_string());
                    }
                }
            }
        }
        flooding.store(false, Ordering::Relaxed);
        let sent = flooder.map(|h| h.join().unwrap());
        phase_marks.push((name.to_string(), rtt_from, rtts.lock().unwrap().len(), sent));
    }
    let wall = start.elapsed();
    stop.store(true, Ordering::Relaxed);
    let (missing, resumes) = arm_thread.join().unwrap();
    let st = lp.stats();
    let l = &st.latency;
    let mut r = rtts.lock().unwrap().clone();
    let n_rtt = r.len();
    println!(
        "latency: {} ticks in {:.1} s ({}), faults {} (each resumed by the bench: {resumes})",
        st.status_ticks - warm.status_ticks,
        wall.as_secs_f64(),
        url,
        lp.shared().faults.load(Ordering::Relaxed)
    );
    println!(
        "  in the loop (status handled -> command published): p50 {} us, p99 {} us, max {} us over {} commands (10 us bins, start-up included); late (> 1 ms) {}",
        l.quantile_us(0.5),
        l.quantile_us(0.99),
        l.max_us(),
        l.count(),
        st.late
    );
    let (p50, p99, max) = (pct(&mut r, 0.5), pct(&mut r, 0.99), pct(&mut r, 1.0));
    println!(
        "  round trip at the arm (status published -> command received): p50 {p50} us, p99 {p99} us, max {max} us over {n_rtt}; no answer within the tick: {missing}"
    );
    if flood {
        let all = rtts.lock().unwrap().clone();
        let mut quiet = None;
        for (name, a, b, sent) in &phase_marks {
            let mut v = all[*a..*b].to_vec();
            let (p50, p99) = (pct(&mut v, 0.5), pct(&mut v, 0.99));
            let q = *quiet.get_or_insert(p99.max(1));
            let rate = sent.map_or(String::new(), |(n, d)| {
                format!(", {n} messages sent ({:.0}/s)", n as f64 / d.as_secs_f64())
            });
            println!(
                "  {name}: round trip p50 {p50} us, p99 {p99} us over {} ({:.2}x the quiet p99{rate})",
                v.len(),
                p99 as f64 / q as f64
            );
        }
        let c = moca_runtime::run::ArmLink::counters(lp.arm());
        println!(
            "  operator commands refused {} (of them above the rate {}), status refused {}",
            c.commands_refused,
            c.commands_rate_limited,
            c.status_refused()
        );
    }
    // Where the loop's time goes (issue 16), stage by stage over the same ticks, ns.
    let sg = &st.stages;
    println!("  stages of a status tick (ns, 100 ns bins; p50 / p99 / max over the run, start-up included):");
    let mut p50_sum = 0;
    for (name, h) in [
        (
            "receive (lcm_handle: recvfrom, dispatch, gate, decode)",
            &sg.receive,
        ),
        ("read (stop requests, base, resume, start)", &sg.read),
        ("tick (Core::tick)", &sg.tick),
        ("write (encode, lcm_publish: sendto)", &sg.write),
    ] {
        p50_sum += h.quantile_ns(0.5);
        println!(
            "    {name:56} {:>7} / {:>7} / {:>8} over {}",
            h.quantile_ns(0.5),
            h.quantile_ns(0.99),
            h.max_ns(),
            h.count()
        );
    }
    println!(
        "    sum of the medians {:.1} us (the loop's figure above spans read + tick + write, in 10 us bins)",
        p50_sum as f64 * 1e-3
    );
    // The publish alone, with and without a subscriber on the port, in this run: how much of
    // `write` is the kernel delivering a loopback multicast to the sockets that joined it.
    {
        let cmd = PandaCommand::torque(1, &[0.0; 7]);
        let mut b = vec![0u8; PandaCommand::MAX_ENCODED_LEN];
        let ch = Channel::new("LATENCY_BENCH_PUBLISH").unwrap();
        let mut time_publish = |url: &str, listeners: usize| {
            let lcm = Lcm::new(url).unwrap();
            // liblcm joins the group when a receive descriptor is first asked for.
            let mut subs: Vec<Lcm> = (0..listeners).map(|_| Lcm::new(url).unwrap()).collect();
            for s in &subs {
                let _ = s.fileno();
            }
            let mut v: Vec<u64> = Vec::with_capacity(20_000);
            for _ in 0..20_000 {
                let t = Instant::now();
                lcm.publish_message(&ch, &cmd, &mut b).unwrap();
                v.push(t.elapsed().as_nanos() as u64);
                // Keep the listeners' buffers from filling (dropped messages cost less).
                if v.len().is_multiple_of(64) {
                    for s in subs.iter_mut() {
                        while s.handle_timeout(Duration::ZERO).unwrap_or(false) {}
                    }
                }
            }
            drop(subs);
            (pct(&mut v, 0.5), pct(&mut v, 0.99))
        };
        let free = format!("udpm://239.255.76.68:{}?ttl=0", port + 100);
        let (a50, a99) = time_publish(&free, 0);
        let (b50, b99) = time_publish(&free, 2);
        // The same with a thread blocked in ppoll on a joined socket, as the arm's driver
        // waits for the command: each sendto then also wakes that thread.
        let waiting = Arc::new(AtomicBool::new(true));
        let waiter = {
            let (w, u) = (waiting.clone(), free.clone());
            std::thread::spawn(move || {
                let mut l = Lcm::new(&u).unwrap();
                let fd = l.fileno();
                while w.load(Ordering::Relaxed) {
                    let mut fds = [libc::pollfd {
                        fd,
                        events: libc::POLLIN,
                        revents: 0,
                    }];
                    let ts = libc::timespec {
                        tv_sec: 0,
                        tv_nsec: 10_000_000,
                    };
                    // SAFETY: one valid pollfd and timespec.
                    if unsafe { libc::ppoll(fds.as_mut_ptr(), 1, &ts, core::ptr::null()) } > 0 {
                        let _ = l.handle();
                    }
                }
            })
        };
        std::thread::sleep(Duration::from_millis(20));
        let (c50, c99) = {
            let lcm = Lcm::new(&free).unwrap();
            let mut v: Vec<u64> = Vec::with_capacity(20_000);
            for _ in 0..20_000 {
                let t = Instant::now();
                lcm.publish_message(&ch, &cmd, &mut b).unwrap();
                v.push(t.elapsed().as_nanos() as u64);
                // Let the waiter go back to sleep, as between two ticks.
                std::thread::sleep(Duration::from_micros(200));
            }
            (pct(&mut v, 0.5), pct(&mut v, 0.99))
        };
        waiting.store(false, Ordering::Relaxed);
        let _ = waiter.join();
        println!(
            "  lcm_publish of a PANDA_COMMAND alone (20 000 each): the publisher only on the group p50 {a50} ns, p99 {a99} ns; with two more sockets joined (the bridge and the arm, as in the loop) p50 {b50} ns, p99 {b99} ns; with a thread asleep in ppoll on a joined socket, woken by each publish p50 {c50} ns, p99 {c99} ns"
        );
    }
    for f in &faults {
        println!("  {f}");
    }
    println!(
        "  target p99 <= 200 us (in the loop): {}",
        if l.quantile_us(0.99) <= 200 {
            "met"
        } else {
            "NOT met"
        }
    );
}
