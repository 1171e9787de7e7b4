//! Modes (Table II), parameter validation, the sigmoid and the blend state machine.
use controller::modes::*;
use controller::wbc::{Vector10, Vector7};
use nalgebra::Vector3;

#[test]
fn table2_defaults() {
    let t = ModeTable::default();
    let c = t.get(Mode::Clm);
    assert_eq!(c.s_v_task, Vector3::repeat(1.0));
    assert_eq!(c.k_n, Vector10::repeat(100.0));
    assert_eq!(t.get(Mode::Locomotion).k_n, Vector10::repeat(200.0));
    assert_eq!(t.get(Mode::Locomotion).s_r, Vector7::repeat(1.0));
    let m = t.get(Mode::Manipulation);
    assert_eq!(
        (m.s_v_task, m.s_v_null),
        (Vector3::repeat(1000.0), Vector3::repeat(1000.0))
    );
    let l = t.get(Mode::Mlm);
    assert_eq!(
        (l.s_v_task, l.s_v_null),
        (Vector3::repeat(1000.0), Vector3::repeat(1.0))
    );
    t.validate().unwrap();
}

#[test]
fn validation_names_field_and_index() {
    let mut p = ModeParams::table2(Mode::Clm);
    p.s_r[4] = 0.0;
    assert_eq!(
        p.validate(),
        Err(ModeParamError::NotPositive {
            field: ParamField::Sr,
            index: 4
        })
    );
    p.s_r[4] = 1.0;
    p.k_n[9] = f64::INFINITY;
    assert_eq!(
        p.validate(),
        Err(ModeParamError::NotFinite {
            field: ParamField::Kn,
            index: 9
        })
    );
    p.k_n[9] = 1.0;
    p.s_v_null[1] = -2.0;
    let mut t = ModeTable::default();
    *t.get_mut(Mode::Mlm) = p;
    assert_eq!(
        t.validate(),
        Err((
            Mode::Mlm,
            ModeParamError::NotPositive {
                field: ParamField::SvNull,
                index: 1
            }
        ))
    );
}

#[test]
fn mode_names_round_trip() {
    for m in Mode::ALL {
        assert_eq!(Mode::from_name(m.name()), Some(m));
    }
    assert_eq!(Mode::from_name("MLM"), Some(Mode::Mlm));
    assert_eq!(Mode::from_name("walk"), None);
}

#[test]
fn sigmoid_is_exact_at_ends_monotone_and_symmetric() {
    for a in [1.0, 5.0, 10.0, 20.0] {
        assert_eq!(sigmoid(0.0, a), 0.0);
        assert_eq!(sigmoid(1.0, a), 1.0);
        assert_eq!(sigmoid(-1.0, a), 0.0);
        assert_eq!(sigmoid(2.0, a), 1.0);
        assert!((sigmoid(0.5, a) - 0.5).abs() < 1e-15);
        let mut prev = 0.0;
        for i in 1..=1000 {
            let u = i as f64 / 1000.0;
            let s = sigmoid(u, a);
            assert!(s >= prev, "monotone");
            assert!((s + sigmoid(1.0 - u, a) - 1.0).abs() < 1e-12, "symmetric");
            prev = s;
        }
    }
    assert_eq!(sigmoid(f64::NAN, 10.0), 0.0);
}

#[test]
fn blend_runs_a_transition_over_its_duration() {
    let mut b = ModeBlend::new(Mode::Locomotion);
    assert!(b.settled());
    b.command(Mode::Manipulation, 2.0);
    assert_eq!((b.from, b.to), (Mode::Locomotion, Mode::Manipulation));
    assert_eq!(b.s(), 0.0);
    let dt = 0.001;
    let mut prev = 0.0;
    for _ in 0..1999 {
        b.advance(dt);
        let s = b.s();
        assert!(s >= prev && s < 1.0);
        prev = s;
    }
    assert!(!b.settled());
    b.advance(dt);
    b.advance(dt);
    assert!(b.settled());
    assert_eq!(b.to, Mode::Manipulation);
    assert_eq!(b.s(), 1.0);
}

#[test]
fn zero_duration_switches_immediately() {
    let mut b = ModeBlend::new(Mode::Clm);
    b.command(Mode::Mlm, 0.0);
    assert!(b.settled());
    assert_eq!(b.to, Mode::Mlm);
}

#[test]
fn reversal_is_continuous_and_other_commands_are_latched() {
    let mut b = ModeBlend::new(Mode::Clm);
    b.command(Mode::Mlm, 1.0);
    for _ in 0..300 {
        b.advance(0.001);
    }
    let s_before = b.s(); // weight of MLM
    b.command(Mode::Clm, 1.0); // reverse
    assert_eq!((b.from, b.to), (Mode::Mlm, Mode::Clm));
    let w_mlm_after = 1.0 - b.s();
    assert!(
        (w_mlm_after - s_before).abs() < 1e-12,
        "continuous reversal"
    );
    // A third mode is latched, the running transition continues.
    b.command(Mode::Manipulation, 0.5);
    assert_eq!(b.pending, Some((Mode::Manipulation, 0.5)));
    assert_eq!(b.target(), Mode::Manipulation);
    for _ in 0..600 {
        b.advance(0.001);
    }
    assert_eq!((b.from, b.to), (Mode::Clm, Mode::Manipulation));
    assert!(b.pending.is_none());
    for _ in 0..600 {
        b.advance(0.001);
    }
    assert!(b.settled());
    assert_eq!(b.to, Mode::Manipulation);
}
