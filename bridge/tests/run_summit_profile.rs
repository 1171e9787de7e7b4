//! Issue 15, item 3: `config/summit-xl-steel.toml` (the vendor's node order, units and rate) on
//! `moca run`'s loop against the fakes of `run_common` (the sim's virtual drives given the
//! profile's encoder resolution and gear ratio, simulated time): the door mission starts and the
//! base drives with the vendor's node-ids for each wheel (front-left 1, back-left 2, front-right
//! 3, back-right 4), targets in the profile's counts (4000 counts per motor turn x 12.52 per
//! wheel turn, the wheel directions), at its base rate (every 7th 1 kHz tick).

mod run_common;

use moca_config::Config;
use moca_runtime::run::RunOptions;
use protocol::lcm::moca::WholebodyStatus as W;
use run_common::*;

fn steel() -> Config {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/summit-xl-steel.toml");
    Config::load(&p).unwrap()
}

#[test]
fn the_door_mission_drives_the_vendors_nodes_in_its_units_at_its_rate() {
    let cfg = steel();
    // The profile as the vendor's files give it (the figures the file cites).
    let ids = cfg.base.node_ids.as_array(); // fl fr rl rr
    assert_eq!(ids, [1, 3, 2, 4]);
    assert_eq!(cfg.base.encoder_counts_per_rev, 4000);
    assert_eq!(cfg.base.gear_ratio, 12.52);
    assert_eq!(cfg.can.base_divider, 7);
    let (mut lp, _ev, mut tel) = make_loop_with(&cfg, true, RunOptions::default());
    until_running(&mut lp, &mut tel);
    let s = steps(&mut lp, &mut tel, 2000);
    let last = s.last().unwrap();
    assert_eq!(last.run_state, W::RUN_RUNNING);
    assert_eq!(last.fault_flags, 0);
    assert!(
        last.wheel_target.iter().any(|w| w.abs() > 0.5),
        "the base drives: {:?}",
        last.wheel_target
    );
    let bus = &lp.base_mut().unwrap().0;
    // The rate: SYNC every 7 ms.
    let syncs: Vec<u64> = bus
        .trace
        .iter()
        .filter(|t| t.frame.id == 0x080)
        .map(|t| t.at_us)
        .collect();
    let tail = &syncs[syncs.len() - 100..];
    for w in tail.windows(2) {
        assert_eq!(w[1] - w[0], 7000, "SYNC period");
    }
    // The units and the order: each wheel's last target (rad/s, MOCA_STATUS) in counts/s is
    // what its vendor node-id got in the last RPDO1, times its direction.
    let k = 4000.0 * 12.52 / (2.0 * std::f64::consts::PI); // counts/s per wheel rad/s
    let dir = cfg.base.wheel_direction;
    for (i, &node) in ids.iter().enumerate() {
        let rpdo = bus
            .trace
            .iter()
            .rev()
            .find(|t| t.frame.id == 0x200 + node as u16)
            .unwrap();
        let got = i32::from_le_bytes(rpdo.frame.data()[2..6].try_into().unwrap()) as f64;
        let want = last.wheel_target[i] * k * dir[i] as f64;
        println!("wheel {i} -> node {node}: {got} counts/s, target {want:.0}");
        assert!(
            (got - want).abs() <= 0.03 * want.abs() + 5.0,
            "wheel {i} node {node}: {got} vs {want}"
        );
        // The drive follows it: its wheel turns the way the bridge reads it back.
        let actual = last.wheel_actual[i];
        assert!(
            actual.signum() == last.wheel_target[i].signum() && actual.abs() > 0.2,
            "wheel {i}: actual {actual} target {}",
            last.wheel_target[i]
        );
    }
}
