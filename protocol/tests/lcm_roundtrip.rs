//! Round-trip properties for every LCM type, the typed rejections, the
//! zero-copy view, and decoder fuzzing (proptest).
//!
//! Fuzzing: `fuzz_decoders_short` runs by default; the long run with more
//! than 1 000 000 generated inputs is
//! `cargo test --release -p protocol --test lcm_roundtrip -- --ignored --nocapture`.
//! Each generated input goes through all ten decoders and the view; the
//! counts are printed.

mod lcm_support;
use lcm_support::*;
use proptest::prelude::*;
use protocol::lcm::*;
use std::sync::atomic::{AtomicU64, Ordering};

fn roundtrip<M: LcmMessage + PartialEq + std::fmt::Debug>(seed: u64) {
    let m = M::from_source(&mut Rng(seed));
    let bytes = encode_vec(&m);
    assert!(bytes.len() <= M::MAX_ENCODED_LEN);
    assert_eq!(&bytes[..8], &M::FINGERPRINT.to_be_bytes());
    let back = M::decode(&bytes).unwrap();
    assert_eq!(back, m);
    // Field by field through the visitor too (bit-exact doubles: -0.0).
    assert_eq!(to_json(&back), to_json(&m));
    // A buffer one byte short is refused, not overrun.
    let mut short = vec![0u8; bytes.len() - 1];
    assert_eq!(
        m.encode(&mut short),
        Err(EncodeError::BufferTooSmall {
            needed: bytes.len(),
            available: bytes.len() - 1
        })
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]
    #[test]
    fn roundtrip_every_type(seed in any::<u64>()) {
        for_each_type!(M => { roundtrip::<M>(seed); });
    }

    /// The view reads exactly what `decode` returns.
    #[test]
    fn view_equals_decode(seed in any::<u64>()) {
        let m = PandaStatus::from_source(&mut Rng(seed));
        let bytes = encode_vec(&m);
        let v = PandaStatusView::new_checked(&bytes).unwrap();
        prop_assert_eq!(v.utime(), m.utime);
        prop_assert_eq!(v.num_joints(), m.joint_position.len());
        let arrays = [
            (v.joint_position(), &m.joint_position),
            (v.joint_position_desired(), &m.joint_position_desired),
            (v.joint_velocity(), &m.joint_velocity),
            (v.joint_velocity_desired(), &m.joint_velocity_desired),
            (v.joint_acceleration_desired(), &m.joint_acceleration_desired),
            (v.joint_torque(), &m.joint_torque),
            (v.joint_torque_desired(), &m.joint_torque_desired),
            (v.joint_torque_external(), &m.joint_torque_external),
        ];
        for (a, b) in arrays {
            let got: Vec<u64> = a.iter().map(f64::to_bits).collect();
            let want: Vec<u64> = b.iter().map(|x| x.to_bits()).collect();
            prop_assert_eq!(got, want);
            prop_assert_eq!(a.get(a.len()), None);
        }
        prop_assert_eq!(v.control_command_success_rate().to_bits(), m.control_command_success_rate.to_bits());
        prop_assert_eq!(v.robot_mode(), m.robot_mode);
        prop_assert_eq!(v.robot_utime(), m.robot_utime);
        prop_assert_eq!(v.control_mode(), m.control_mode);
    }
}

fn status7() -> PandaStatus {
    let mut s = PandaStatus::default();
    for i in 0..7 {
        let x = i as f64;
        for a in [
            &mut s.joint_position,
            &mut s.joint_position_desired,
            &mut s.joint_velocity,
            &mut s.joint_velocity_desired,
            &mut s.joint_acceleration_desired,
            &mut s.joint_torque,
            &mut s.joint_torque_desired,
            &mut s.joint_torque_external,
        ] {
            a.push(x).unwrap();
        }
    }
    s.utime = 1_700_000_000_000_000;
    s.robot_mode = PandaStatus::K_MOVE;
    s.control_mode = PandaStatus::CONTROL_MODE_TORQUE;
    s.control_command_success_rate = 0.99;
    s
}

#[test]
fn panda_status_layout() {
    let b = encode_vec(&status7());
    // 8 fingerprint + 8 utime + 4 count + 8 arrays x 7 doubles + 8 + 1 + 8 + 1
    assert_eq!(b.len(), 8 + 8 + 4 + 8 * 7 * 8 + 18);
    assert_eq!(&b[16..20], &7i32.to_be_bytes());
    assert_eq!(&b[20..28], &0.0f64.to_be_bytes());
    assert_eq!(&b[28..36], &1.0f64.to_be_bytes());
    assert_eq!(*b.last().unwrap(), 4);
}

#[test]
fn torque_command_layout() {
    let c = PandaCommand::torque(42, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]);
    let b = encode_vec(&c);
    assert_eq!(b.len(), 8 + 8 + 4 + 4 + 4 + 7 * 8 + 1);
    assert_eq!(&b[16..20], &0i32.to_be_bytes()); // num_joint_position
    assert_eq!(&b[20..24], &0i32.to_be_bytes()); // num_joint_velocity
    assert_eq!(&b[24..28], &7i32.to_be_bytes()); // num_joint_torque
    assert_eq!(*b.last().unwrap(), 4); // control_mode_expected = torque
    assert_eq!(PandaCommand::decode(&b).unwrap(), c);
}

#[test]
fn typed_rejections() {
    let s = status7();
    let good = encode_vec(&s);

    // Every truncation is Truncated.
    for n in 0..good.len() {
        match PandaStatus::decode(&good[..n]) {
            Err(DecodeError::Truncated { .. }) => {}
            other => panic!("prefix {n}: {other:?}"),
        }
        assert!(matches!(
            PandaStatusView::new_checked(&good[..n]),
            Err(DecodeError::Truncated { .. })
        ));
    }
    // Trailing bytes.
    let mut long = good.clone();
    long.extend_from_slice(&[0, 0, 0]);
    assert_eq!(
        PandaStatus::decode(&long),
        Err(DecodeError::TrailingBytes { extra: 3 })
    );
    assert_eq!(
        PandaStatusView::new_checked(&long).unwrap_err(),
        DecodeError::TrailingBytes { extra: 3 }
    );
    // Wrong fingerprint (another type's message).
    let other = encode_vec(&ModeCommand::default());
    assert_eq!(
        PandaStatus::decode(&other),
        Err(DecodeError::Fingerprint {
            expected: PandaStatus::FINGERPRINT,
            found: ModeCommand::FINGERPRINT
        })
    );
    // Counts beyond capacity or negative.
    for count in [8i32, -1, i32::MAX, i32::MIN] {
        let mut b = good.clone();
        b[16..20].copy_from_slice(&count.to_be_bytes());
        let e = DecodeError::ArrayLength {
            field: "num_joints",
            count,
            capacity: 7,
        };
        assert_eq!(PandaStatus::decode(&b), Err(e));
        assert_eq!(PandaStatusView::new_checked(&b).unwrap_err(), e);
    }
    // Non-finite doubles: refused with the field and index, or accepted on request.
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let mut b = good.clone();
        let off = 20 + 2 * 7 * 8 + 3 * 8; // joint_velocity[3]
        b[off..off + 8].copy_from_slice(&bad.to_be_bytes());
        let e = DecodeError::NonFinite {
            field: "joint_velocity",
            index: 3,
        };
        assert_eq!(PandaStatus::decode(&b), Err(e));
        assert_eq!(PandaStatusView::new_checked(&b).unwrap_err(), e);
        let m = PandaStatus::decode_allow_non_finite(&b).unwrap();
        assert_eq!(m.joint_velocity[3].to_bits(), bad.to_bits());
        assert!(PandaStatusView::new_checked_allow_non_finite(&b).is_ok());
        // And the encoder refuses to send it.
        assert_eq!(
            m.encode(&mut [0u8; 1024]),
            Err(EncodeError::NonFinite {
                field: "joint_velocity",
                index: 3
            })
        );
    }
    let mut b = good.clone();
    let off = 20 + 8 * 7 * 8; // control_command_success_rate
    b[off..off + 8].copy_from_slice(&f64::NAN.to_be_bytes());
    let e = DecodeError::NonFinite {
        field: "control_command_success_rate",
        index: 0,
    };
    assert_eq!(PandaStatus::decode(&b), Err(e));
    assert_eq!(PandaStatusView::new_checked(&b).unwrap_err(), e);

    // Arrays sharing one count must have one length.
    let mut s2 = status7();
    s2.joint_torque.pop();
    assert_eq!(
        s2.encode(&mut [0u8; 1024]),
        Err(EncodeError::LengthMismatch {
            count: "num_joints",
            count_value: 7,
            field: "joint_torque",
            len: 6
        })
    );
}

#[test]
fn string_rejections() {
    let mut e = Event::default();
    e.reason.push_str("drive 2 heartbeat timed out").unwrap();
    let good = encode_vec(&e);
    let len_at = 8 + 8 + 1 + 4;
    let set_len = |b: &mut Vec<u8>, n: i32| b[len_at..len_at + 4].copy_from_slice(&n.to_be_bytes());
    for n in [0i32, -5, 122, i32::MAX] {
        let mut b = good.clone();
        set_len(&mut b, n);
        assert_eq!(
            Event::decode(&b),
            Err(DecodeError::StringLength {
                field: "reason",
                length: n,
                capacity: 120
            }),
            "{n}"
        );
    }
    let mut b = good.clone();
    *b.last_mut().unwrap() = b'!';
    assert_eq!(
        Event::decode(&b),
        Err(DecodeError::StringNotTerminated { field: "reason" })
    );
    let mut b = good.clone();
    b[len_at + 4 + 2] = 0;
    assert_eq!(
        Event::decode(&b),
        Err(DecodeError::StringInteriorNul { field: "reason" })
    );
    let mut b = good.clone();
    b[len_at + 4 + 2] = 0xff;
    assert_eq!(
        Event::decode(&b),
        Err(DecodeError::StringNotUtf8 { field: "reason" })
    );
    // Full capacity is fine, one byte more cannot be built.
    let mut full = Event::default();
    for _ in 0..REASON_CAPACITY {
        full.reason.push('x').unwrap();
    }
    assert!(full.reason.push('x').is_err());
    assert_eq!(Event::decode(&encode_vec(&full)).unwrap(), full);
    let mut nul = StopCommand::default();
    nul.reason.push_str("a\0b").unwrap();
    assert_eq!(
        nul.encode(&mut [0u8; 256]),
        Err(EncodeError::StringInteriorNul { field: "reason" })
    );
}

#[test]
fn wholebody_status_is_fixed_size() {
    let a = WholebodyStatus::default();
    let b = WholebodyStatus::from_source(&mut Rng(7));
    assert_eq!(a.encoded_len(), b.encoded_len());
    assert_eq!(a.encoded_len(), WholebodyStatus::MAX_ENCODED_LEN);
    println!("wholebody_status: {} bytes", a.encoded_len());
}

/// Issue 7 appended the bus members, then `robot_utime`, issue 12 the refusal counters, issue 15 the CAN state: every earlier member
/// keeps the offset it had (the 737-byte message before them, which `moca
/// plot`, the HIL checks and recorded logs read), and the new ones follow in
/// order.
#[test]
fn wholebody_status_bus_members_are_appended() {
    // The layout before issue 7, summed by hand from the .lcm file:
    // fingerprint, utime, 3 modes, blend, phase, q, dq, base pose and twist,
    // ee position/quaternion and targets, f_c, tau_task/null/tau,
    // manipulability, joint-limit index, wheels, 3 timing ints, run_state,
    // fault and limit flags.
    let old_len =
        8 + 8 + 3 + 8 + 1 + 8 * (10 + 10 + 3 + 3 + 3 + 4 + 3 + 4 + 6 + 30) + 16 + 64 + 12 + 1 + 8;
    assert_eq!(old_len, 737);
    assert_eq!(
        WholebodyStatus::MAX_ENCODED_LEN,
        old_len + 8 + 4 + 4 + 4 + 16 + 4 + 8 + 12 + 1 + 4 + 8
    );
    let s = WholebodyStatus {
        utime: 0x0102_0304_0506_0708,
        limit_flags: 0x1122_3344,
        can_bus_load: 0.25,
        can_error_frames: 7,
        can_rx_malformed: 9,
        can_rx_unknown: 11,
        heartbeat_age_ms: [-1, 0, 100, 0x7FFF_FFFF],
        drive_state: [
            WholebodyStatus::DRIVE_UNKNOWN,
            WholebodyStatus::DRIVE_OPERATION_ENABLED,
            WholebodyStatus::DRIVE_FAULT,
            WholebodyStatus::DRIVE_SWITCH_ON_DISABLED,
        ],
        robot_utime: -0x0807_0605_0403_0201,
        commands_refused: 3,
        commands_gated: 2,
        status_refused: 0x0102_0304,
        can_bus_state: WholebodyStatus::CAN_STATE_PASSIVE,
        can_bus_warnings: 0x0A0B_0C0D,
        drive_statusword: [0x0637, 0x0250, -0x7FC9, 0],
        ..Default::default()
    };
    let b = encode_vec(&s);
    assert_eq!(&b[8..16], &s.utime.to_be_bytes());
    assert_eq!(&b[old_len - 4..old_len], &s.limit_flags.to_be_bytes());
    let tail = &b[old_len..];
    assert_eq!(&tail[0..8], &0.25f64.to_be_bytes());
    assert_eq!(&tail[8..12], &7i32.to_be_bytes());
    assert_eq!(&tail[12..16], &9i32.to_be_bytes());
    assert_eq!(&tail[16..20], &11i32.to_be_bytes());
    assert_eq!(&tail[20..24], &(-1i32).to_be_bytes());
    assert_eq!(&tail[32..36], &0x7FFF_FFFFi32.to_be_bytes());
    assert_eq!(&tail[36..40], &[0xFF, 4, 7, 1]);
    assert_eq!(&tail[40..48], &s.robot_utime.to_be_bytes());
    assert_eq!(&tail[48..52], &3i32.to_be_bytes());
    assert_eq!(&tail[52..56], &2i32.to_be_bytes());
    assert_eq!(&tail[56..60], &0x0102_0304i32.to_be_bytes());
    // Issue 15: the CAN controller's state and the error frames counted without a stop.
    assert_eq!(tail[60], 2);
    assert_eq!(&tail[61..65], &0x0A0B_0C0Di32.to_be_bytes());
    assert_eq!(&tail[65..67], &0x0637i16.to_be_bytes());
    assert_eq!(&tail[67..69], &0x0250i16.to_be_bytes());
    assert_eq!(&tail[69..71], &(-0x7FC9i16).to_be_bytes());
    assert_eq!(tail.len(), 73);
    assert_eq!(WholebodyStatus::decode(&b).unwrap(), s);
    // Truncated inside the int8 array: refused, not half-read.
    assert!(matches!(
        WholebodyStatus::decode(&b[..b.len() - 1]),
        Err(DecodeError::Truncated { .. })
    ));
}

// ---------------------------------------------------------------- fuzzing

static INPUTS: AtomicU64 = AtomicU64::new(0);
static DECODES: AtomicU64 = AtomicU64::new(0);
static ACCEPTED: AtomicU64 = AtomicU64::new(0);

/// Runs every decoder on `bytes`. Never panics by contract; an accepted
/// input must re-encode to exactly the same bytes (the encoding is canonical).
fn decode_all(bytes: &[u8]) {
    INPUTS.fetch_add(1, Ordering::Relaxed);
    let mut ok = 0;
    for_each_type!(M => {
        DECODES.fetch_add(2, Ordering::Relaxed);
        if let Ok(m) = M::decode(bytes) {
            ok += 1;
            assert_eq!(encode_vec(&m), bytes, "{}: accepted input not canonical", M::LCM_TYPE);
        }
        let lax = M::decode_allow_non_finite(bytes);
        if let Err(e) = lax {
            // The lax decoder refuses a subset of what the strict one does.
            assert!(!matches!(e, DecodeError::NonFinite { .. }));
            assert!(M::decode(bytes).is_err());
        }
    });
    DECODES.fetch_add(2, Ordering::Relaxed);
    let view = PandaStatusView::new_checked(bytes);
    assert_eq!(view.is_ok(), PandaStatus::decode(bytes).is_ok());
    // Same reason where the reason is unambiguous (the view checks the
    // total length before the doubles, so truncation and NaN may swap).
    if let (Err(a), Err(b)) = (view, PandaStatus::decode(bytes)) {
        if matches!(
            b,
            DecodeError::Fingerprint { .. } | DecodeError::ArrayLength { .. }
        ) {
            assert_eq!(a, b, "view and decoder disagree on why");
        }
    }
    let _ = PandaStatusView::new_checked_allow_non_finite(bytes);
    ACCEPTED.fetch_add(ok, Ordering::Relaxed);
}

/// One mutation of a valid encoding.
#[derive(Clone, Debug)]
enum Mutation {
    Set(usize, u8),
    SetI32(usize, i32),
    SetF64(usize, u64),
    Truncate(usize),
    Append(Vec<u8>),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Mutation::Set(i, b)),
        (
            any::<usize>(),
            prop_oneof![
                Just(-1),
                Just(0),
                Just(1),
                Just(7),
                Just(8),
                Just(121),
                Just(i32::MAX),
                any::<i32>()
            ]
        )
            .prop_map(|(i, v)| Mutation::SetI32(i, v)),
        (
            any::<usize>(),
            prop_oneof![
                Just(f64::NAN.to_bits()),
                Just(f64::INFINITY.to_bits()),
                any::<u64>()
            ]
        )
            .prop_map(|(i, v)| Mutation::SetF64(i, v)),
        any::<usize>().prop_map(Mutation::Truncate),
        proptest::collection::vec(any::<u8>(), 1..16).prop_map(Mutation::Append),
    ]
}

fn apply(b: &mut Vec<u8>, m: &Mutation) {
    let n = b.len().max(1);
    match m {
        Mutation::Set(i, v) => {
            if let Some(x) = b.get_mut(i % n) {
                *x = *v;
            }
        }
        Mutation::SetI32(i, v) => {
            let i = i % n;
            if i + 4 <= b.len() {
                b[i..i + 4].copy_from_slice(&v.to_be_bytes());
            }
        }
        Mutation::SetF64(i, v) => {
            let i = i % n;
            if i + 8 <= b.len() {
                b[i..i + 8].copy_from_slice(&v.to_be_bytes());
            }
        }
        Mutation::Truncate(i) => b.truncate(i % n),
        Mutation::Append(x) => b.extend_from_slice(x),
    }
}

/// A valid message of type `k` (0..10) built from `seed`.
fn valid(k: usize, seed: u64) -> Vec<u8> {
    let mut i = 0;
    let mut out = Vec::new();
    for_each_type!(M => {
        if i == k {
            out = encode_vec(&M::from_source(&mut Rng(seed)));
        }
        i += 1;
    });
    out
}

fn fuzz(cases: u32) {
    let config = ProptestConfig {
        cases,
        failure_persistence: None,
        ..ProptestConfig::default()
    };
    let mut runner = proptest::test_runner::TestRunner::new(config.clone());
    // Structure-aware: valid messages of every type with 1..4 mutations.
    runner
        .run(
            &(
                0..TYPE_COUNT,
                any::<u64>(),
                proptest::collection::vec(mutation(), 1..4),
            ),
            |(k, seed, muts)| {
                let mut b = valid(k, seed);
                decode_all(&b); // the unmutated message too
                for m in &muts {
                    apply(&mut b, m);
                    decode_all(&b);
                }
                Ok(())
            },
        )
        .unwrap();
    // Unstructured: arbitrary bytes, half of them behind a real fingerprint.
    let mut runner = proptest::test_runner::TestRunner::new(config);
    runner
        .run(
            &(
                0..TYPE_COUNT,
                any::<bool>(),
                proptest::collection::vec(any::<u8>(), 0..900),
            ),
            |(k, prefix, tail)| {
                let mut b = Vec::new();
                if prefix {
                    b.extend_from_slice(&valid(k, 0)[..8]);
                }
                b.extend_from_slice(&tail);
                decode_all(&b);
                Ok(())
            },
        )
        .unwrap();
}

fn report() {
    println!(
        "LCM fuzz: {} generated inputs, {} decoder runs, {} accepted by a strict decoder",
        INPUTS.load(Ordering::Relaxed),
        DECODES.load(Ordering::Relaxed),
        ACCEPTED.load(Ordering::Relaxed)
    );
}

#[test]
fn fuzz_decoders_short() {
    fuzz(3000);
    report();
    assert!(INPUTS.load(Ordering::Relaxed) >= 9000);
}

#[test]
#[ignore = "long: >= 1 000 000 inputs; run with --release -- --ignored"]
fn fuzz_decoders_long() {
    fuzz(300_000);
    report();
    assert!(INPUTS.load(Ordering::Relaxed) >= 1_000_000);
}
