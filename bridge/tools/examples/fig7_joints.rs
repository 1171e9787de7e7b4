//! Where claim 5's omega (joint-limit index, eq. 34) goes in Fig. 7's runs, joint by joint
//! (issue 13): `cargo run --release -p moca-tools --example fig7_joints`.
//!
//! Runs the door-opening phase in MLM and in CLM exactly as `moca demo door` does for
//! Fig. 7 (the door with FIG7_CATCH x its catch and FIG7_DOOR_LOAD x its damping and
//! closer, the hand's wrench not fed to the base) and prints, per mode:
//! - the drop of omega as `comparisons.json`'s `fig7_drop_joint_limit_index` measures it
//!   (its value where the transition ends minus its minimum after), when and at which door
//!   angle the minimum comes, and each joint's share of that drop
//!   (-(x_i^2)/14 at the transition's end minus at the minimum, x_i = (q_i - q_mid,i) /
//!   (q_max,i - q_min,i); > 0: the joint moved toward a limit);
//! - the window of the interaction force after the grasp (from the transition's end until
//!   the door leaves its catch, 1 deg): how far the base moved, the largest handle force,
//!   the indices at its end;
//! - with `EVERY=n` (ms), the state every n ms.
//!
//! Environment (all optional): `CATCH`, `LOAD` (factors on the shipped door, default the
//! FIG7 constants), `EWG` (external-wrench gain, default FIG7_EXTERNAL_WRENCH_GAIN),
//! `SCENARIO`, `MISSION` (files; default the shipped door scenario and mission),
//! `STANDOFF` (m, default 0: the door, its handle and the reach's world-frame waypoints moved
//! this far along +x, so the base parks as far again from the handle and the arm grasps more
//! stretched; the grasp posture claim 5 depends on).
use moca_config::Mode;
use moca_tools::demo::{
    demo_config, fig7_experiment, run_mission, MissionVariant, RunOptions, Sample, FIG7_CATCH,
    FIG7_DOOR_LOAD, FIG7_EXTERNAL_WRENCH_GAIN,
};

fn env(k: &str, d: f64) -> f64 {
    std::env::var(k)
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(d)
}

/// `mission` with its door, its handle and the world-frame waypoints of its reach moved `dx`
/// along +x (toml_edit: the file's comments and layout stay).
fn shift_door(mission: &str, dx: f64) -> Result<String, Box<dyn std::error::Error>> {
    let mut doc: toml_edit::DocumentMut = mission.parse()?;
    let bump = |v: &mut toml_edit::Value| -> Result<(), String> {
        let a = v.as_array_mut().ok_or("not an array")?;
        let x = a.get(0).and_then(|x| x.as_float()).ok_or("no x")?;
        a.replace(0, x + dx);
        Ok(())
    };
    for key in ["hinge", "handle"] {
        let v = doc["door"][key]
            .as_value_mut()
            .ok_or_else(|| format!("mission: [door] {key} missing"))?;
        bump(v).map_err(|e| format!("mission: [door] {key}: {e}"))?;
    }
    let phases = doc["phase"]
        .as_array_of_tables_mut()
        .ok_or("mission: no [[phase]]")?;
    for p in phases.iter_mut() {
        let world = p
            .get("motion")
            .and_then(|m| m.get("frame"))
            .and_then(|f| f.as_str())
            == Some("world");
        if !world {
            continue;
        }
        let Some(wps) = p
            .get_mut("motion")
            .and_then(|m| m.as_inline_table_mut())
            .and_then(|m| m.get_mut("waypoints"))
            .and_then(|w| w.as_array_mut())
        else {
            continue;
        };
        for w in wps.iter_mut() {
            if let Some(pos) = w.as_inline_table_mut().and_then(|t| t.get_mut("position")) {
                bump(pos).map_err(|e| format!("mission: a waypoint's position: {e}"))?;
            }
        }
    }
    Ok(doc.to_string())
}

fn round(v: &[f64; 7], scale: f64) -> [f64; 7] {
    v.map(|x| (x * scale).round() / scale)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let cfg0 = demo_config();
    let model = cfg0.load_model()?;
    let mission = match std::env::var("MISSION") {
        Ok(p) => std::fs::read_to_string(p)?,
        Err(_) => moca_config::mission::DOOR_MISSION.to_string(),
    };
    let mut sc = match std::env::var("SCENARIO") {
        Ok(p) => moca_scenario::Scenario::from_file(std::path::Path::new(&p))?,
        Err(_) => moca_scenario::Scenario::door(),
    };
    let standoff = env("STANDOFF", 0.0);
    let mission = if standoff != 0.0 {
        sc.door.hinge[0] += standoff;
        shift_door(&mission, standoff)?
    } else {
        mission
    };
    // Fig. 7's experiment as `moca demo door` runs it, then the factors asked for.
    let (mut cfg, mut sc) = fig7_experiment(&cfg0, &sc);
    let load = env("LOAD", FIG7_DOOR_LOAD) / FIG7_DOOR_LOAD;
    sc.door.damping *= load;
    sc.door.spring *= load;
    sc.door.catch_torque *= env("CATCH", FIG7_CATCH) / FIG7_CATCH;
    cfg.base_admittance.external_wrench_gain = env("EWG", FIG7_EXTERNAL_WRENCH_GAIN);
    let (qmin, qmax) = (model.q_min, model.q_max);
    let share = |q: &[f64; 7]| -> [f64; 7] {
        std::array::from_fn(|j| {
            let x = (q[j] - 0.5 * (qmin[j] + qmax[j])) / (qmax[j] - qmin[j]);
            -x * x / 14.0
        })
    };
    let every = env("EVERY", 0.0) as usize;
    // The door-opening phase: the mission's last (door_arc) phase.
    let open =
        moca_config::mission::from_toml_str(&mission, std::path::Path::new("m.toml"))?.len() - 1;
    for m in [Mode::Mlm, Mode::Clm] {
        let r = run_mission(
            &cfg,
            &model,
            &sc,
            &MissionVariant::phase_in(&mission, open, m),
            &RunOptions::default(),
        )?;
        let spec = moca_config::mission::from_toml_str(&r.mission, std::path::Path::new("m"))?;
        let t0 =
            r.phases.get(open).map_or(0.0, |p| p.start_s) + spec.spec().phases[open].transition_s;
        let after: Vec<&Sample> = r
            .phase_samples(open)
            .filter(|s| s.t >= t0 && s.controlled)
            .collect();
        println!(
            "== {}: door {:.1} deg, mission {}, faults {:?}",
            m.name(),
            r.door_angle_deg,
            if r.done { "complete" } else { "not complete" },
            r.faults
        );
        let (Some(s0), Some(lo)) = (
            after.first(),
            after
                .iter()
                .min_by(|a, b| a.joint_limit_index.total_cmp(&b.joint_limit_index)),
        ) else {
            continue;
        };
        let (c0, c1) = (share(&s0.q), share(&lo.q));
        println!(
            "omega drop {:.5}: {:.5} at the transition's end ({:.3} s), minimum {:.5} at {:.3} s (door {:.1} deg)",
            s0.joint_limit_index - lo.joint_limit_index,
            s0.joint_limit_index,
            s0.t,
            lo.joint_limit_index,
            lo.t,
            lo.door_angle.to_degrees()
        );
        println!("  q at the transition's end {:?}", round(&s0.q, 1e3));
        println!("  q at the minimum          {:?}", round(&lo.q, 1e3));
        println!(
            "  share of the drop, joints 1-7 {:?}",
            round(&std::array::from_fn(|j| c0[j] - c1[j]), 1e5)
        );
        let m_min = after
            .iter()
            .map(|s| s.manipulability)
            .fold(f64::INFINITY, f64::min);
        println!(
            "manipulability drop {:.5} ({:.4} -> min {:.4}); max handle force {:.1} N",
            s0.manipulability - m_min,
            s0.manipulability,
            m_min,
            after.iter().map(|s| s.contact_force).fold(0.0, f64::max)
        );
        // The catch's window: until the door has turned 1 deg.
        let held: Vec<&&Sample> = after
            .iter()
            .take_while(|s| s.door_angle < 1f64.to_radians())
            .collect();
        if let Some(e) = held.last() {
            println!(
                "catch window {:.3}-{:.3} s: base moved ({:+.3}, {:+.3}) m, {:+.3} rad; max handle force {:.1} N; \
                 omega {:.5} -> {:.5} (max {:.5}); manipulability {:.4} -> {:.4} (min {:.4})",
                s0.t,
                e.t,
                e.base[0] - s0.base[0],
                e.base[1] - s0.base[1],
                e.base[2] - s0.base[2],
                held.iter().map(|s| s.contact_force).fold(0.0, f64::max),
                s0.joint_limit_index,
                e.joint_limit_index,
                held.iter().map(|s| s.joint_limit_index).fold(f64::NEG_INFINITY, f64::max),
                s0.manipulability,
                e.manipulability,
                held.iter().map(|s| s.manipulability).fold(f64::INFINITY, f64::min),
            );
            println!("  q at the catch's release  {:?}", round(&e.q, 1e3));
        }
        if every > 0 {
            for s in r.phase_samples(open).step_by(every) {
                println!(
                    "t {:6.2} omega {:.5} manip {:.3} F {:5.1} N door {:5.1} deg base ({:.3}, {:.3}, {:.3}) q {:?}",
                    s.t,
                    s.joint_limit_index,
                    s.manipulability,
                    s.contact_force,
                    s.door_angle.to_degrees(),
                    s.base[0],
                    s.base[1],
                    s.base[2],
                    round(&s.q, 1e2)
                );
            }
        }
    }
    Ok(())
}
