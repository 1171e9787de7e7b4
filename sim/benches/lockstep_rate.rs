//! Lockstep tick rate over real LCM on this host: the runner (no base) in lockstep, and a peer
//! thread that answers every PANDA_STATUS with a zero-torque PANDA_COMMAND stamped with the
//! status' utime. Prints ticks per second. `cargo bench -p sim --bench lockstep_rate`
//! (MOCA_BENCH_TICKS, default 20000; the URL uses its own port and ttl=0).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;

use controller::model::Model;
use moca_lcm::{Channel, Lcm};
use protocol::lcm::{PandaCommand, PandaStatusView};
use sim::runner::{world_for, ClockMode, RunConfig, Runner};
use sim::scenario::Scenario;

fn main() {
    let ticks: u64 = std::env::var("MOCA_BENCH_TICKS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20_000);
    let url = "udpm://239.255.76.67:7791?ttl=0";
    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = mpsc::channel();
    let s2 = stop.clone();
    let peer = std::thread::spawn(move || {
        let mut lcm = Lcm::new(url).expect("LCM (multicast route?)");
        let (tx, rx) = mpsc::channel::<i64>();
        lcm.subscribe("PANDA_STATUS", move |m| {
            if let Ok(v) = PandaStatusView::new_checked(m.data) {
                let _ = tx.send(v.utime());
            }
        })
        .unwrap();
        let ch = Channel::new("PANDA_COMMAND").unwrap();
        let mut buf = vec![0u8; PandaCommand::MAX_ENCODED_LEN];
        let mut cmd = PandaCommand::torque(0, &[0.0; 7]);
        ready_tx.send(()).unwrap();
        let mut answered = 0u64;
        while !s2.load(Ordering::Relaxed) {
            if lcm.handle_timeout(Duration::from_millis(50)).unwrap() {
                while let Ok(u) = rx.try_recv() {
                    cmd.utime = u;
                    lcm.publish_message(&ch, &cmd, &mut buf).unwrap();
                    answered += 1;
                }
            }
        }
        answered
    });
    ready_rx.recv().unwrap();
    let sc = Scenario::door();
    let world = world_for(Model::moca_default(), &sc, false).unwrap();
    let mut cfg = RunConfig::new(url);
    cfg.clock = ClockMode::Lockstep {
        timeout: Duration::from_millis(500),
    };
    cfg.duration = Some(ticks as f64 * cfg.dt);
    let mut r = Runner::new(world, &sc, cfg).unwrap();
    let report = r.run(&AtomicBool::new(false)).unwrap();
    stop.store(true, Ordering::Relaxed);
    let answered = peer.join().unwrap();
    println!("{report}");
    println!(
        "lockstep_rate: {} ticks in {:.3} s = {:.0} ticks/s ({:.1}x real time), {} lockstep timeouts, peer answered {}",
        report.ticks,
        report.wall.as_secs_f64(),
        report.ticks_per_second(),
        report.ticks_per_second() / 1000.0,
        report.lockstep_timeouts,
        answered
    );
}
