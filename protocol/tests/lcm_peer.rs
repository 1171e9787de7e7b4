//! Generated-peer interop: lcm-gen's Python classes (PyPI `lcm` runtime)
//! against the Rust codec, both directions, field for field, for every
//! type. The peer is `tests/peers/lcm/peer.py`; it reads and writes fields
//! by name through the generated classes, knowing no layout itself.

mod lcm_support;
use lcm_support::*;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// Messages per type and direction.
const SAMPLES: usize = 300;

fn peer_script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/peers/lcm/peer.py")
}

fn peer(pydir: &Path, cmd: &str, lcm_type: &str, input: &[u8]) -> Vec<u8> {
    let mut child = Command::new(python())
        .arg(peer_script())
        .args([cmd, lcm_type])
        .env("PYTHONPATH", pydir)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn python peer");
    child.stdin.take().unwrap().write_all(input).unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "peer {cmd} {lcm_type} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out.stdout
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

fn python_types() -> PathBuf {
    let dir = temp_dir("py");
    lcm_gen(&["--python", "--ppath", dir.to_str().unwrap()]);
    dir
}

#[test]
fn python_fingerprints_equal_rust() {
    let dir = python_types();
    for_each_type!(M => {
        let hex = String::from_utf8(peer(&dir, "fingerprint", M::LCM_TYPE, b"")).unwrap();
        assert_eq!(hex.trim(), format!("{:016x}", M::FINGERPRINT), "{}", M::LCM_TYPE);
    });
    let _ = std::fs::remove_dir_all(&dir);
}

/// Rust encodes, lcm-gen's Python decodes: every field equal, bit for bit.
#[test]
fn rust_to_python() {
    let dir = python_types();
    let mut n = 0;
    for_each_type!(M => {
        let mut rng = Rng(0xC0FFEE ^ M::FINGERPRINT);
        let msgs: Vec<M> = (0..SAMPLES).map(|_| M::from_source(&mut rng)).collect();
        let hex: Vec<String> = msgs.iter().map(|m| hex(&encode_vec(m))).collect();
        // One message alone, then the batch (one interpreter start per type).
        let one: serde_json::Value =
            serde_json::from_slice(&peer(&dir, "decode", M::LCM_TYPE, &encode_vec(&msgs[0]))).unwrap();
        assert_eq!(one, to_json(&msgs[0]), "{}", M::LCM_TYPE);
        let got: Vec<serde_json::Value> = serde_json::from_slice(&peer(
            &dir,
            "decode-batch",
            M::LCM_TYPE,
            &serde_json::to_vec(&hex).unwrap(),
        ))
        .unwrap();
        assert_eq!(got.len(), msgs.len());
        for (g, m) in got.iter().zip(&msgs) {
            assert_eq!(g, &to_json(m), "{}: Python decoded different fields", M::LCM_TYPE);
            n += 1;
        }
    });
    println!("rust -> python: {n} messages");
    let _ = std::fs::remove_dir_all(&dir);
}

/// lcm-gen's Python encodes the fields of a Rust value; Rust decodes the
/// same value, and the bytes equal Rust's own encoding.
#[test]
fn python_to_rust() {
    let dir = python_types();
    let mut n = 0;
    for_each_type!(M => {
        let mut rng = Rng(0xBEEF ^ M::FINGERPRINT);
        let msgs: Vec<M> = (0..SAMPLES).map(|_| M::from_source(&mut rng)).collect();
        let fields: Vec<serde_json::Value> = msgs.iter().map(to_json).collect();
        let out: Vec<String> = serde_json::from_slice(&peer(
            &dir,
            "encode-batch",
            M::LCM_TYPE,
            &serde_json::to_vec(&fields).unwrap(),
        ))
        .unwrap();
        assert_eq!(out.len(), msgs.len());
        for (h, m) in out.iter().zip(&msgs) {
            let bytes = unhex(h);
            let back = M::decode(&bytes)
                .unwrap_or_else(|e| panic!("{}: Rust refused Python's bytes: {e}", M::LCM_TYPE));
            assert!(&back == m, "{}: decoded {back:?} != {m:?}", M::LCM_TYPE);
            assert_eq!(bytes, encode_vec(m), "{}", M::LCM_TYPE);
            n += 1;
        }
    });
    println!("python -> rust: {n} messages");
    let _ = std::fs::remove_dir_all(&dir);
}
