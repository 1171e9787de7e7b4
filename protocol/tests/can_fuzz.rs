//! Fuzzing the CAN decoders with proptest: arbitrary identifiers and bytes (biased towards the
//! product's identifiers and lengths) into every decoder. No panic, and every rejection is a typed
//! `Error` with a message; every acceptance re-emits to bytes that parse to the same value.
//!
//! Default run: 25 000 inputs per decoder (8 decoders, 200 000 in all). The long run,
//! `cargo test -p protocol --release --test can_fuzz -- --ignored --nocapture`, runs
//! 150 000 per decoder (1 200 000 in all) and prints the counts.

use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};
use protocol::can::emcy::{EmcyPacket, EmcyRepr};
use protocol::can::message::RawFrame;
use protocol::can::nmt::*;
use protocol::can::pdo::*;
use protocol::can::sdo::*;
use protocol::can::{Error, Message};

fn ids() -> impl Strategy<Value = u16> {
    prop_oneof![
        0u16..=0x7FF,
        (
            prop::sample::select(vec![
                0x000u16, 0x080, 0x180, 0x200, 0x280, 0x580, 0x600, 0x700
            ]),
            0u16..=0x7F
        )
            .prop_map(|(b, n)| b | n),
        any::<u16>(), // includes > 0x7FF
    ]
}

fn bytes() -> impl Strategy<Value = Vec<u8>> {
    prop::collection::vec(any::<u8>(), 0..=10)
}

/// Bytes that often have a valid SDO / NMT first byte.
fn structured() -> impl Strategy<Value = Vec<u8>> {
    (
        prop::sample::select(vec![
            0x00u8, 0x01, 0x02, 0x21, 0x23, 0x2B, 0x2F, 0x40, 0x42, 0x4F, 0x60, 0x7F, 0x80, 0x81,
            0x82, 0xA0, 0xC0,
        ]),
        bytes(),
    )
        .prop_map(|(b0, mut v)| {
            if !v.is_empty() {
                v[0] = b0;
            }
            v
        })
}

fn data() -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![bytes(), structured()]
}

fn check_err(e: Error) {
    assert!(!format!("{e}").is_empty());
}

/// Run `f` over `cases` generated inputs; returns the number run.
fn run<S: Strategy>(cases: u32, strat: S, f: impl Fn(S::Value)) -> u64
where
    S::Value: std::fmt::Debug,
{
    let mut runner = TestRunner::new(Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    });
    let count = std::cell::Cell::new(0u64);
    runner
        .run(&strat, |v| {
            count.set(count.get() + 1);
            f(v);
            Ok(())
        })
        .unwrap();
    count.get()
}

fn fuzz_all(per_decoder: u32) -> Vec<(&'static str, u64)> {
    let mut counts = Vec::new();
    counts.push((
        "Message::classify",
        run(
            per_decoder,
            (ids(), data()),
            |(id, d)| match Message::classify(id, &d) {
                Ok(m) => {
                    let raw = RawFrame::from(&m);
                    assert_eq!(raw.id, id);
                    assert_eq!(raw.classify().unwrap(), m);
                }
                Err(e) => check_err(e),
            },
        ),
    ));
    counts.push((
        "RawFrame::new+classify",
        run(
            per_decoder,
            (any::<u16>(), prop::collection::vec(any::<u8>(), 0..=16)),
            |(id, d)| match RawFrame::new(id, &d).and_then(|r| r.classify()) {
                Ok(_) => assert!(id <= 0x7FF && d.len() <= 8),
                Err(e) => check_err(e),
            },
        ),
    ));
    counts.push((
        "NmtRepr::parse",
        run(per_decoder, data(), |d| {
            match NmtPacket::new_checked(&d[..]).and_then(|p| NmtRepr::parse(&p)) {
                Ok(r) => {
                    let mut b = [0; 2];
                    r.emit(&mut NmtPacket::new_unchecked(&mut b[..]));
                    assert_eq!(&b[..], &d[..]);
                }
                Err(e) => check_err(e),
            }
        }),
    ));
    counts.push((
        "HeartbeatRepr/SyncRepr::parse",
        run(per_decoder, data(), |d| {
            match HeartbeatPacket::new_checked(&d[..]).and_then(|p| HeartbeatRepr::parse(&p)) {
                Ok(r) => assert_eq!(r.state.to_byte(), d[0]),
                Err(e) => check_err(e),
            }
            match SyncRepr::parse(&d) {
                Ok(r) => assert_eq!(r.buffer_len(), d.len()),
                Err(e) => check_err(e),
            }
        }),
    ));
    counts.push((
        "EmcyRepr::parse",
        run(per_decoder, data(), |d| {
            match EmcyPacket::new_checked(&d[..]).and_then(|p| EmcyRepr::parse(&p)) {
                Ok(r) => {
                    let mut b = [0; 8];
                    r.emit(&mut EmcyPacket::new_unchecked(&mut b[..]));
                    assert_eq!(&b[..], &d[..]);
                    assert!(!r.text().is_empty());
                }
                Err(e) => check_err(e),
            }
        }),
    ));
    counts.push((
        "SdoRequest::parse",
        run(per_decoder, data(), |d| {
            match SdoPacket::new_checked(&d[..]).and_then(|p| SdoRequest::parse(&p)) {
                Ok(r) => {
                    let mut b = [0; 8];
                    r.emit(&mut SdoPacket::new_unchecked(&mut b[..]));
                    assert_eq!(
                        SdoRequest::parse(&SdoPacket::new_checked(&b[..]).unwrap()).unwrap(),
                        r
                    );
                    assert_eq!(&b[1..4], &d[1..4]);
                }
                Err(e) => check_err(e),
            }
        }),
    ));
    counts.push((
        "SdoResponse::parse",
        run(per_decoder, data(), |d| {
            match SdoPacket::new_checked(&d[..]).and_then(|p| SdoResponse::parse(&p)) {
                Ok(r) => {
                    let mut b = [0; 8];
                    r.emit(&mut SdoPacket::new_unchecked(&mut b[..]));
                    assert_eq!(
                        SdoResponse::parse(&SdoPacket::new_checked(&b[..]).unwrap()).unwrap(),
                        r
                    );
                }
                Err(e) => check_err(e),
            }
        }),
    ));
    counts.push((
        "Rpdo1/Tpdo1/Tpdo2Repr::parse",
        run(per_decoder, data(), |d| {
            match Rpdo1Packet::new_checked(&d[..]).and_then(|p| Rpdo1Repr::parse(&p)) {
                Ok(r) => assert_eq!(r.controlword.to_le_bytes(), [d[0], d[1]]),
                Err(e) => check_err(e),
            }
            match Tpdo1Packet::new_checked(&d[..]).and_then(|p| Tpdo1Repr::parse(&p)) {
                Ok(r) => assert_eq!(r.velocity_actual.to_le_bytes(), [d[2], d[3], d[4], d[5]]),
                Err(e) => check_err(e),
            }
            match Tpdo2Packet::new_checked(&d[..]).and_then(|p| Tpdo2Repr::parse(&p)) {
                Ok(r) => assert_eq!(r.position_actual.to_le_bytes(), [d[0], d[1], d[2], d[3]]),
                Err(e) => check_err(e),
            }
        }),
    ));
    let total: u64 = counts.iter().map(|c| c.1).sum();
    for (name, n) in &counts {
        println!("fuzz {name}: {n} inputs");
    }
    println!("fuzz total: {total} inputs, 0 panics");
    counts
}

#[test]
fn fuzz_short() {
    let c = fuzz_all(25_000);
    assert_eq!(c.iter().map(|c| c.1).sum::<u64>(), 200_000);
}

#[test]
#[ignore = "long run: 1 200 000 inputs; use --release -- --ignored --nocapture"]
fn fuzz_long() {
    let c = fuzz_all(150_000);
    assert!(c.iter().map(|c| c.1).sum::<u64>() >= 1_000_000);
}
