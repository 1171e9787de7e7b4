//! The whole door mission in-process (`moca_core::tick::Core` + `sim::world::World`,
//! 1 kHz, base every 10th tick): real-time factor = simulated s / wall s, and
//! the same per CPU second of this thread (the machine is shared: wall time
//! includes waiting for a core). Target (issue 4): >= 50x.
//! Run: `cargo bench -p bridge --bench mission`.
use std::time::Instant;

use moca_config::mission::DOOR_MISSION;
use moca_tools::demo::{demo_config, run_mission, MissionVariant, RunOptions};
use sim::scenario::Scenario;

/// CPU time of this thread, s.
fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

fn main() {
    let cfg = demo_config();
    let model = cfg.load_model().expect("model");
    let scenario = Scenario::door();
    let variant = MissionVariant::new(DOOR_MISSION);
    let opts = RunOptions::default();
    // Warm-up run (page faults, caches), then timed runs.
    let warm = run_mission(&cfg, &model, &scenario, &variant, &opts).expect("run");
    assert!(warm.done, "the mission completes: {:?}", warm.faults);
    let runs = 5;
    let mut wall_rtf = Vec::new();
    let mut cpu_rtf = Vec::new();
    let mut sim_s = 0.0;
    for _ in 0..runs {
        let (t, c) = (Instant::now(), thread_cpu_s());
        let r = run_mission(&cfg, &model, &scenario, &variant, &opts).expect("run");
        let (wall, cpu) = (t.elapsed().as_secs_f64(), thread_cpu_s() - c);
        sim_s = r.end_s();
        wall_rtf.push(sim_s / wall);
        cpu_rtf.push(sim_s / cpu);
    }
    for v in [&mut wall_rtf, &mut cpu_rtf] {
        v.sort_by(|a, b| a.total_cmp(b));
    }
    let (w, c) = (wall_rtf[runs / 2], cpu_rtf[runs / 2]);
    println!(
        "door mission in-process: {sim_s:.3} s simulated ({:.1} k ticks of 1 ms), {runs} timed runs",
        sim_s
    );
    println!(
        "real-time factor (wall): median {w:.1}x, min {:.1}x, max {:.1}x (target >= 50x)",
        wall_rtf[0],
        wall_rtf[runs - 1]
    );
    println!(
        "real-time factor (thread CPU): median {c:.1}x, min {:.1}x, max {:.1}x",
        cpu_rtf[0],
        cpu_rtf[runs - 1]
    );
    println!(
        "per 1 ms tick (core + world + recording): {:.1} us wall, {:.1} us CPU",
        1e3 / w,
        1e3 / c
    );
}
