//! `moca demo door` in-process (library call into a temporary directory): the
//! mission's phases and modes, the door angle, faults and limit hits, the JSON
//! contracts, the plots (counted from the plot functions' statistics), and the
//! paper's claims 1-5 (paper-notes.md) as inequalities on the measured figures.
use std::path::PathBuf;
use std::sync::OnceLock;

use moca_config::Mode;
use moca_core::mission::{Motion, Until};
use moca_tools::demo::{path_length, run_door, DemoOptions, DemoReport};
use serde_json::Value;

fn out_dir() -> PathBuf {
    std::env::temp_dir().join(format!("moca-demo-door-test-{}", std::process::id()))
}

fn report() -> &'static DemoReport {
    static R: OnceLock<DemoReport> = OnceLock::new();
    R.get_or_init(|| {
        let dir = out_dir();
        let _ = std::fs::remove_dir_all(&dir);
        run_door(&DemoOptions::door(&dir)).expect("the demo runs")
    })
}

fn json(name: &str) -> Value {
    let _ = report();
    let text = std::fs::read_to_string(out_dir().join(name)).expect(name);
    serde_json::from_str(&text).expect("valid JSON")
}

fn keys(v: &Value) -> Vec<String> {
    let mut k: Vec<String> = v.as_object().expect("object").keys().cloned().collect();
    k.sort();
    k
}

#[test]
fn phases_run_in_order_with_their_modes_and_no_fault() {
    let r = report();
    let s = &r.summary;
    let got: Vec<(&str, Mode)> = s.phases.iter().map(|p| (p.name.as_str(), p.mode)).collect();
    assert_eq!(
        got,
        [
            ("locomotion", Mode::Locomotion),
            ("reach", Mode::Manipulation),
            ("grasp", Mode::Manipulation),
            ("open", Mode::Mlm),
        ]
    );
    for w in s.phases.windows(2) {
        assert!(w[0].start_s < w[1].start_s && (w[0].end_s - w[1].start_s).abs() < 1e-9);
    }
    assert!(r.run.done, "mission completed");
    assert!(s.faults.is_empty(), "faults: {:?}", s.faults);
}

#[test]
fn the_door_opens_to_the_missions_angle() {
    let r = report();
    let m = moca_config::mission::door();
    let open = m.spec().phases.last().expect("phases");
    let Motion::DoorArc { angle_deg, .. } = open.motion else {
        panic!("the last phase opens the door")
    };
    let Until::DoorOpened { min_angle_deg, .. } = open.until else {
        panic!("the last phase ends when the door's motion ends")
    };
    // A door you can walk through (issue 13): at least 80 of the commanded 90 deg, in MLM,
    // and the phase ended when the door stopped, not before.
    assert!(min_angle_deg >= 80.0 && angle_deg >= 90.0);
    assert!(
        r.summary.door_angle_deg >= min_angle_deg,
        "door at {:.2} deg, commanded {angle_deg}, at least {min_angle_deg} deg",
        r.summary.door_angle_deg
    );
    assert!(r.summary.door_angle_deg < angle_deg + 2.0);
    assert_eq!(r.summary.door_commanded_deg, Some(angle_deg));
    let last = r.run.samples.last().expect("samples");
    assert!(
        r.run
            .samples
            .iter()
            .rev()
            .take(100)
            .all(|s| (s.door_angle - last.door_angle).abs() < 1e-3),
        "the door was still moving when the phase ended"
    );
}

/// sigma_2 / sigma_1 of the arm's translational TCP Jacobian at `q`: 1 where its two largest
/// singular values cross.
fn top_singular_ratio(q: &[f64; 7]) -> f64 {
    use controller::kinematics::{update, Data};
    use controller::wbc::Vector10;
    let model = moca_config::Config::default().load_model().unwrap();
    let mut d = Data::new(&model);
    let mut x = Vector10::zeros();
    for i in 0..7 {
        x[3 + i] = q[i];
    }
    update(&model, &mut d, &x, &Vector10::zeros());
    let jt = d.arm.jacobian_arm.fixed_rows::<3>(0).into_owned();
    let mut s: Vec<f64> = jt
        .svd(false, false)
        .singular_values
        .iter()
        .copied()
        .collect();
    s.sort_by(|a, b| b.partial_cmp(a).unwrap());
    s[1] / s[0]
}

#[test]
fn no_limit_hits_beyond_the_start_up_torque_ramp() {
    let r = report();
    // The torque-rate limiter may clip while the first commands ramp up from zero torque and
    // the base starts (first 0.5 s; none from the shipped start posture). Later, the only clip
    // allowed is where the arm's two largest singular values cross: there sigma_min /
    // sigma_max (the base's nullspace objective, eqs. 32-33) has a kink, its gradient steps,
    // and K_n (200 in Locomotion) times the step exceeds Franka's 1 Nm per tick; the limiter
    // holds it to the rate. Measured: 7 ticks between 1.78 and 2.50 s of the locomotion, where
    // the forward motion bends the arm across the ridge (sigma_2 / sigma_1 0.99977-0.99995).
    // Any other limit hit, a clip anywhere else, or more than 10, is a failure.
    let mut hits = 0u64;
    let mut kinks = 0u64;
    for s in &r.run.samples {
        if s.limit_flags != 0 {
            hits += 1;
            assert_eq!(
                s.limit_flags,
                protocol::lcm::moca::WholebodyStatus::LIMIT_ARM_TORQUE_RATE,
                "limit flags {} at {:.3} s",
                s.limit_flags,
                s.t
            );
            if s.t > 0.5 {
                let ratio = top_singular_ratio(&s.q);
                assert!(
                    ratio > 0.999,
                    "torque-rate clip at {:.3} s away from a singular-value crossing \
                     (sigma_2 / sigma_1 = {ratio:.5})",
                    s.t
                );
                kinks += 1;
                println!(
                    "torque-rate clip at {:.3} s, sigma_2 / sigma_1 = {ratio:.5}",
                    s.t
                );
            }
        }
    }
    assert_eq!(
        hits, r.summary.limit_hits,
        "every hit is counted in the summary"
    );
    assert!(hits <= 10, "{hits}");
    assert!(kinks <= 10, "{kinks} clips at singular-value crossings");
}

#[test]
fn summary_json_has_the_contract_keys_and_shapes() {
    let v = json("summary.json");
    assert_eq!(
        keys(&v),
        [
            "base_travel_m",
            "door_angle_deg",
            "door_commanded_deg",
            "faults",
            "limit_hits",
            "max_tracking_error_m",
            "phases",
            "q_at_phase_end_rad"
        ]
    );
    let phases = v["phases"].as_array().expect("phases list");
    assert_eq!(phases.len(), 4);
    let mut names = Vec::new();
    for p in phases {
        assert_eq!(keys(p), ["end_s", "mode", "name", "start_s"]);
        assert!(["clm", "locomotion", "manipulation", "mlm"].contains(&p["mode"].as_str().unwrap()));
        assert!(p["start_s"].as_f64().unwrap() <= p["end_s"].as_f64().unwrap());
        names.push(p["name"].as_str().unwrap().to_string());
    }
    names.sort();
    for k in ["max_tracking_error_m", "base_travel_m"] {
        assert_eq!(keys(&v[k]), names, "{k} is keyed by phase name");
        for n in &names {
            assert!(v[k][n].as_f64().unwrap() >= 0.0);
        }
    }
    assert!(v["door_angle_deg"].as_f64().is_some());
    assert!(v["limit_hits"].as_u64().is_some());
    assert!(v["faults"].as_array().unwrap().is_empty());
}

#[test]
fn comparisons_json_has_the_contract_keys_and_shapes() {
    let v = json("comparisons.json");
    for (k, modes) in [
        ("fig4_joint_range_rad", vec!["clm", "locomotion", "mlm"]),
        ("fig5_tracking_noise_m", vec!["clm", "manipulation", "mlm"]),
        ("fig6_mean_manipulability", vec!["manipulation", "mlm"]),
        ("fig6_mean_joint_limit_index", vec!["manipulation", "mlm"]),
        ("fig7_min_manipulability", vec!["clm", "mlm"]),
        ("fig7_min_joint_limit_index", vec!["clm", "mlm"]),
        ("fig7_drop_manipulability", vec!["clm", "mlm"]),
        ("fig7_drop_joint_limit_index", vec!["clm", "mlm"]),
        ("fig7_max_handle_force_n", vec!["clm", "mlm"]),
    ] {
        assert_eq!(keys(&v[k]), modes, "{k}");
        for m in modes {
            if k == "fig4_joint_range_rad" {
                let a = v[k][m].as_array().expect("7 ranges");
                assert_eq!(a.len(), 7);
                assert!(a.iter().all(|x| x.as_f64().unwrap() >= 0.0));
            } else {
                assert!(v[k][m].as_f64().unwrap().is_finite(), "{k}.{m}");
            }
        }
    }
}

#[test]
fn plots_are_drawn_from_the_series() {
    let r = report();
    let names: Vec<String> = r
        .plots
        .iter()
        .map(|(p, _)| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names,
        ["fig3.png", "fig4.png", "fig5.png", "fig6.png", "fig7.png"]
    );
    for (path, stats) in &r.plots {
        let len = std::fs::metadata(path).expect("png written").len();
        assert!(len > 10_000, "{} is {len} bytes", path.display());
        assert!(!stats.series.is_empty(), "{}", path.display());
        for (_, name, n) in &stats.series {
            let min = if path.ends_with("fig4.png") { 7 } else { 1000 };
            assert!(
                *n >= min,
                "{}: series {name} drew {n} points",
                path.display()
            );
        }
    }
    // Fig. 3: 3 panels x 3 series, every tick of the run, 4 mode bands per panel.
    let (_, f3) = &r.plots[0];
    assert_eq!(f3.series.len(), 9);
    assert!(f3.series.iter().all(|s| s.2 == r.run.samples.len()));
    assert_eq!(f3.bands, 12);
    for csv in ["fig3.csv", "fig4.csv", "fig5.csv", "fig6.csv", "fig7.csv"] {
        let t = std::fs::read_to_string(out_dir().join(csv)).expect(csv);
        assert!(t.lines().count() > 7, "{csv}");
    }
}

#[test]
fn claim_1_base_moves_in_locomotion_stays_in_manipulation_both_in_mlm() {
    let r = report();
    let travel = |n: &str| r.summary.base_travel_m.iter().find(|x| x.0 == n).unwrap().1;
    // P1 -> P2: the paper's 1.312 m, within 1 cm (measured 1.304 m).
    assert!(
        (travel("locomotion") - 1.312).abs() <= 0.01,
        "{}",
        travel("locomotion")
    );
    // Manipulation, once blended in (after the reach's 2 s transition) and in the grasp.
    let reach = r.run.phase("reach").unwrap();
    let pts: Vec<[f64; 2]> = r
        .run
        .samples
        .iter()
        .filter(|s| s.t >= reach.start_s + 2.0 && s.phase <= 2)
        .step_by(100)
        .map(|s| [s.base[0], s.base[1]])
        .collect();
    // Table II's finite weights (1000) leave the base a ~3 % share: it creeps
    // (measured: 1.5 cm net over the 6 s of the reach), it does not travel.
    let (a, b) = (pts.first().unwrap(), pts.last().unwrap());
    let net = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
    assert!(net < 0.025, "base moved {net} m net in Manipulation");
    assert!(
        path_length(&pts) < 0.05,
        "base path {} m in Manipulation",
        path_length(&pts)
    );
    assert!(path_length(&pts) < 0.05 * travel("locomotion"));
    assert!(travel("grasp") < 0.01);
    // MLM: the base backs away and the arm moves the hand along the arc.
    assert!(travel("open") > 0.3, "{}", travel("open"));
    let open: Vec<_> = r.run.phase_samples(3).collect();
    let (a, b) = (open.first().unwrap(), open.last().unwrap());
    let ee =
        ((b.ee_robot[0] - a.ee_robot[0]).powi(2) + (b.ee_robot[1] - a.ee_robot[1]).powi(2)).sqrt();
    assert!(ee > 0.05, "hand moved {ee} m relative to the base in MLM");
}

fn cmp(k: &str, m: &str) -> f64 {
    report().comparisons.as_ref().unwrap().to_json()[k][m]
        .as_f64()
        .unwrap()
}

#[test]
fn claim_2_arm_joints_move_least_in_locomotion_mode() {
    let c = report().comparisons.as_ref().unwrap();
    let r = &c.fig4_joint_range_rad;
    // Every joint moves less in Locomotion than in CLM and in MLM (the paper's Fig. 4), the arm
    // starting at the nullspace's equilibrium (the scenario's q). Measured: joints 2, 4, 6 (the
    // ones the forward motion bends) 0.292 / 0.226 / 0.138 rad against CLM 1.034 / 1.148 /
    // 0.182 and MLM 1.470 / 1.836 / 0.342. Joints 1, 3, 5, 7 move 4-21 mrad in every mode,
    // jitter from the wheels' ripple: their order is this seed's draw (seed 3 reverses joints
    // 1, 5 and 7 by at most 1 mrad; over seeds 1-8 they hold in 6, 5, 6 and 4, with no noise
    // joints 1 and 5 move more in Locomotion than in CLM by 0.6 and 0.2 mrad:
    // `cargo run --release -p moca-tools --example fig4_joints`), so those four hold for the
    // shipped run, not as a law.
    let (l, c, m) = (&r["locomotion"], &r["clm"], &r["mlm"]);
    for (j, ((l, c), m)) in l.iter().zip(c).zip(m).enumerate() {
        assert!(
            l < c && l < m,
            "joint {}: locomotion {l} clm {c} mlm {m}",
            j + 1
        );
    }
    // The bent joints by a clear factor.
    for j in [1, 3] {
        assert!(
            3.0 * r["locomotion"][j] < r["clm"][j],
            "joint {}: locomotion {} clm {}",
            j + 1,
            r["locomotion"][j],
            r["clm"][j]
        );
    }
}

#[test]
fn claim_3_tracking_is_least_noisy_in_manipulation_mode() {
    let (m, c, l) = (
        cmp("fig5_tracking_noise_m", "manipulation"),
        cmp("fig5_tracking_noise_m", "clm"),
        cmp("fig5_tracking_noise_m", "mlm"),
    );
    assert!(m < c && m < l, "manipulation {m} clm {c} mlm {l}");
}

#[test]
fn claim_4_indices_stay_higher_in_mlm_than_in_manipulation() {
    for k in ["fig6_mean_manipulability", "fig6_mean_joint_limit_index"] {
        let (a, b) = (cmp(k, "mlm"), cmp(k, "manipulation"));
        assert!(a > b, "{k}: mlm {a} manipulation {b}");
    }
}

/// Claim 5 as the paper reads it (issue 13): each index's drop after the transition into
/// the opening, CLM against MLM, with large interaction forces after the grasp (the door stuck
/// in its catch: 30 N to break it away; its damping and spring x10, up to 39 N at the handle)
/// in the paper's configuration (the hand's wrench not fed to the base:
/// `moca_tools::demo::FIG7_EXTERNAL_WRENCH_GAIN`). The manipulability half: while the door
/// holds the hand, CLM's base backs away by itself (measured: 145 mm in 2 s against MLM's
/// 37 mm) and sigma_min/sigma_max drops by 0.020; MLM's does not drop.
#[test]
fn claim_5_manipulability_drops_in_clm_not_in_mlm_under_interaction_force() {
    let (a, b) = (
        cmp("fig7_drop_manipulability", "clm"),
        cmp("fig7_drop_manipulability", "mlm"),
    );
    assert!(
        moca_tools::demo::fig7_drop_holds(a, b),
        "drop of sigma_min/sigma_max: clm {a} mlm {b} (handle force up to {} N)",
        cmp("fig7_max_handle_force_n", "clm")
    );
}

#[test]
#[ignore = "claim 5's joint-limit half does not reproduce in the sim, for a physical reason \
            (issue 13; `cargo run --release -p moca-tools --example fig7_joints`): omega drops \
            0.0042 in CLM and 0.0057 in MLM, and neither minimum is the interaction force's. \
            Both come late in the arc (MLM 31.9 s, door 36 deg; CLM 36.2 s, door 68 deg), where \
            the base's manipulability gradient (33) has turned the arm to its well-conditioned \
            posture (joint 6 from 2.58 to 0.66 rad, joint 2 from -0.75 to -1.1 rad: omega -0.022 \
            to -0.024 in both modes), load or not: 0.0057 and 0.0050 with the shipped door, MLM \
            0.0057-0.0059 with 1-6 x its catch. Under the force after the grasp (the catch, up \
            to 35 N at the handle) CLM's base does move unexpectedly, 0.17 m back against MLM's \
            0.06 m, and sigma_min/sigma_max falls (0.281 -> 0.266, the half that holds); but \
            from the folded grasp (joint 4 at -2.51, joint 2 at -0.75 rad) the arm unfolds, \
            joints 2 and 4 toward mid-range: omega rises, -0.0180 -> -0.0098. Only 18 or 20 x \
            the shipped closer and hinge damping (68-75 N at the handle) give CLM twice MLM's \
            drop, by the base wandering at the arc's end (joint 1 near its limit; 14, 16 and \
            22 x fault or fail the mission), not after the grasp: not the paper's mechanism. \
            Nor does another grasp posture give it (STANDOFF=0.2, 0.35, 0.45 m: the door that \
            much farther, joint 4 at -2.27, -1.84, -1.63 rad at the grasp): while the catch \
            holds, CLM's omega still rises at 0.2 (-0.0137 -> -0.0093) and barely moves at 0.35 \
            and 0.45, while MLM's base closes in 0.16-0.21 m to raise sigma_min/sigma_max and \
            MLM's omega falls (-0.0104 -> -0.0157 at 0.35): the base's gradient (33) seeks a \
            bent elbow, omega (34) mid-range, so no grasp makes both fall in CLM and neither in \
            MLM"]
fn claim_5_joint_limit_index_drops_in_clm_not_in_mlm_under_interaction_force() {
    let (a, b) = (
        cmp("fig7_drop_joint_limit_index", "clm"),
        cmp("fig7_drop_joint_limit_index", "mlm"),
    );
    assert!(
        moca_tools::demo::fig7_drop_holds(a, b),
        "drop of omega: clm {a} mlm {b}"
    );
}

/// Why claim 5's omega half does not hold (the ignore above), asserted so that a change of
/// the grasp, the door or the controller that alters the mechanism shows here. Fig. 7's runs
/// (`fig7_experiment`, as `moca demo door` runs them; the figures are from
/// `cargo run --release -p moca-tools --example fig7_joints`):
/// - while the catch holds the door after the grasp, CLM's base backs away (0.174 m, MLM's
///   0.058 m): the paper's "unexpected movement of the base in the CLM control mode", and
///   sigma_min/sigma_max falls (0.2811 -> 0.2661);
/// - but from the folded grasp the arm unfolds: joints 2 and 4 move toward mid-range and
///   omega rises (-0.0180 -> -0.0098);
/// - omega's minimum after the transition comes from the arc in both modes (door at 36 and
///   68 deg), at the posture the base's manipulability gradient turns the arm to, about the
///   same in both (-0.0238 MLM, -0.0222 CLM).
#[test]
fn claim_5_omega_rises_in_clm_after_the_grasp_and_falls_in_the_arc_in_both_modes() {
    use moca_tools::demo::{fig7_experiment, run_mission, MissionVariant, RunOptions, Sample};
    let cfg = moca_tools::demo::demo_config();
    let model = cfg.load_model().expect("model");
    let (cfg, door) = fig7_experiment(&cfg, &moca_scenario::Scenario::door());
    let mission = moca_config::mission::door();
    let open = mission.len() - 1;
    let transition_s = mission.spec().phases[open].transition_s;
    let (q_min, q_max) = (model.q_min, model.q_max);
    // |q_i - q_mid,i| / (q_max,i - q_min,i): 0 at mid-range, 0.5 at a limit.
    let off_mid =
        |q: &[f64; 7], i: usize| (q[i] - 0.5 * (q_min[i] + q_max[i])).abs() / (q_max[i] - q_min[i]);
    struct Measured {
        backed_m: f64,
        omega: [f64; 3], // at the transition's end, at the catch's release, minimum after
        manip: [f64; 2], // at the transition's end, minimum in the catch's window
        q: [[f64; 7]; 2], // at the transition's end, at the catch's release
        door_at_min_deg: f64,
    }
    let measure = |m: Mode| -> Measured {
        let r = run_mission(
            &cfg,
            &model,
            &door,
            &MissionVariant::phase_in(moca_config::mission::DOOR_MISSION, open, m),
            &RunOptions::default(),
        )
        .expect("runs");
        let t0 = r.phases[open].start_s + transition_s;
        let after: Vec<&Sample> = r
            .phase_samples(open)
            .filter(|s| s.t >= t0 && s.controlled)
            .collect();
        // The catch's window: until the door has turned 1 deg.
        let held: Vec<&Sample> = after
            .iter()
            .copied()
            .take_while(|s| s.door_angle < 1f64.to_radians())
            .collect();
        let (s0, rel) = (after[0], held[held.len() - 1]);
        let lo = after
            .iter()
            .min_by(|a, b| a.joint_limit_index.total_cmp(&b.joint_limit_index))
            .expect("samples");
        Measured {
            backed_m: s0.base[0] - rel.base[0],
            omega: [
                s0.joint_limit_index,
                rel.joint_limit_index,
                lo.joint_limit_index,
            ],
            manip: [
                s0.manipulability,
                held.iter()
                    .map(|s| s.manipulability)
                    .fold(f64::INFINITY, f64::min),
            ],
            q: [s0.q, rel.q],
            door_at_min_deg: lo.door_angle.to_degrees(),
        }
    };
    let (mlm, clm) = (measure(Mode::Mlm), measure(Mode::Clm));
    assert!(
        clm.backed_m > 0.1 && clm.backed_m > 2.0 * mlm.backed_m,
        "in the catch's window CLM's base backs away {:.3} m, MLM's {:.3} m",
        clm.backed_m,
        mlm.backed_m
    );
    assert!(
        clm.manip[1] < clm.manip[0] - 0.01,
        "CLM's sigma_min/sigma_max in the catch's window: {:?}",
        clm.manip
    );
    for i in [1, 3] {
        assert!(
            off_mid(&clm.q[1], i) < off_mid(&clm.q[0], i),
            "CLM's joint {} at the catch's release {:.3} rad, at the transition's end {:.3}",
            i + 1,
            clm.q[1][i],
            clm.q[0][i]
        );
    }
    assert!(
        clm.omega[1] > clm.omega[0] + 0.005,
        "CLM's omega over the catch's window: {:?}",
        clm.omega
    );
    for (name, x) in [("mlm", &mlm), ("clm", &clm)] {
        assert!(
            x.door_at_min_deg > 30.0,
            "{name}'s omega minimum comes with the door at {:.1} deg",
            x.door_at_min_deg
        );
    }
    assert!(
        (mlm.omega[2] - clm.omega[2]).abs() < 0.003,
        "omega's minimum after the transition: mlm {:.5}, clm {:.5}",
        mlm.omega[2],
        clm.omega[2]
    );
}

/// `moca demo door` prints the claims as a person reads them, and what it prints is what
/// the figures say (claims 3 and 4 hold, as asserted above).
#[test]
fn the_claims_are_printed_for_people_from_the_figures() {
    let c = report().comparisons.as_ref().unwrap();
    let claims = c.claims();
    assert_eq!(
        claims.iter().map(|c| c.number).collect::<Vec<_>>(),
        [2, 3, 4, 5]
    );
    let text = c.claims_text();
    for cl in &claims {
        let head = format!(
            "claim {} ({}): {}",
            cl.number,
            cl.figure,
            if cl.holds { "HOLDS" } else { "DOES NOT HOLD" }
        );
        assert!(text.contains(&head), "{head} in\n{text}");
        assert!(text.contains(cl.paper));
    }
    assert!(claims[1].holds && claims[2].holds, "{text}");
    assert_eq!(
        claims[0].holds,
        (0..7).all(|j| {
            let r = &c.fig4_joint_range_rad;
            r["locomotion"][j] < r["clm"][j] && r["locomotion"][j] < r["mlm"][j]
        })
    );
}
