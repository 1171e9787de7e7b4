//! Where claim 2's small joints come from (issue 13): the locomotion phase run in
//! Locomotion, CLM and MLM over several noise seeds, and once with the wheels' ripple and slip
//! turned off, printing each joint's range as `comparisons.json`'s `fig4_joint_range_rad`
//! measures it (max - min over the phase) and, per joint, in how many seeds Locomotion moves it
//! less than both CLM and MLM.
//!
//! `cargo run --release -p moca-tools --example fig4_joints` (environment, optional: `SEEDS`,
//! the number of seeds from 1, default 8).
use moca_config::Mode;
use moca_tools::demo::{demo_config, joint_ranges, run_mission, MissionVariant, RunOptions};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let cfg = demo_config();
    let model = cfg.load_model()?;
    let mission = moca_config::mission::DOOR_MISSION;
    let seeds: u64 = std::env::var("SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(8);
    let modes = [Mode::Locomotion, Mode::Clm, Mode::Mlm];
    let ranges =
        |sc: &moca_scenario::Scenario| -> Result<Vec<[f64; 7]>, Box<dyn std::error::Error>> {
            let mut out = Vec::new();
            for m in modes {
                let r = run_mission(
                    &cfg,
                    &model,
                    sc,
                    &MissionVariant::phase_in(mission, 0, m),
                    &RunOptions::default(),
                )?;
                out.push(joint_ranges(r.phase_samples(0).map(|s| &s.q)));
            }
            Ok(out)
        };
    let show = |label: &str, r: &[[f64; 7]]| {
        for (m, v) in modes.iter().zip(r) {
            let mrad: Vec<String> = v.iter().map(|x| format!("{:7.1}", x * 1e3)).collect();
            println!("{label:>10} {:>10}: {} mrad", m.name(), mrad.join(" "));
        }
    };
    let mut holds = [0u32; 7];
    for seed in 1..=seeds {
        let mut sc = moca_scenario::Scenario::door();
        sc.seed = seed;
        let r = ranges(&sc)?;
        show(&format!("seed {seed}"), &r);
        for (j, h) in holds.iter_mut().enumerate() {
            if r[0][j] < r[1][j] && r[0][j] < r[2][j] {
                *h += 1;
            }
        }
    }
    println!("seeds (of {seeds}) in which Locomotion moves the joint least, joints 1-7: {holds:?}");
    let mut quiet = moca_scenario::Scenario::door();
    quiet.base.wheels.velocity_noise_std = 0.0;
    quiet.base.wheels.slip_std = 0.0;
    quiet.base.wheels.slip_mean = 0.0;
    show("no noise", &ranges(&quiet)?);
    Ok(())
}
