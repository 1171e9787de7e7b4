//! Shared helpers for the LCM tests: running lcm-gen, a deterministic
//! value source, and fields as JSON.
#![allow(dead_code)]

use protocol::lcm::{FieldSource, FieldValue, FieldVisitor, LcmMessage};
use std::path::{Path, PathBuf};
use std::process::Command;

/// `protocol/lcm`, the .lcm sources.
pub fn lcm_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("lcm")
}

/// Every .lcm file, sorted.
pub fn lcm_files() -> Vec<PathBuf> {
    let mut out = Vec::new();
    for pkg in ["drake", "moca"] {
        for e in std::fs::read_dir(lcm_dir().join(pkg)).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "lcm") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// A fresh empty directory under the system temp dir.
pub fn temp_dir(tag: &str) -> PathBuf {
    static N: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let k = N.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
    let d = std::env::temp_dir().join(format!("moca-lcm-{}-{}-{}", tag, std::process::id(), k));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs `lcm-gen` with `args` on every .lcm file.
pub fn lcm_gen(args: &[&str]) {
    let out = Command::new("lcm-gen")
        .args(args)
        .args(lcm_files())
        .output()
        .expect("lcm-gen not found: install Debian's liblcm-bin");
    assert!(
        out.status.success(),
        "lcm-gen {args:?} failed: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The venv Python that has PyPI `lcm` (override with MOCA_PYTHON).
pub fn python() -> PathBuf {
    if let Ok(p) = std::env::var("MOCA_PYTHON") {
        return p.into();
    }
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python");
    assert!(p.exists(), "{} missing (set MOCA_PYTHON)", p.display());
    p
}

/// splitmix64: a deterministic source of message values, biased towards
/// edge cases (extreme integers, -0.0, subnormals, huge doubles, full and
/// empty arrays, multi-byte UTF-8).
pub struct Rng(pub u64);

impl Rng {
    pub fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
}

impl FieldSource for Rng {
    fn int(&mut self, _: &'static str) -> i64 {
        match self.next() % 6 {
            0 => 0,
            1 => -1,
            2 => i64::MIN,
            3 => i64::MAX,
            _ => self.next() as i64,
        }
    }
    fn float(&mut self, _: &'static str) -> f64 {
        match self.next() % 10 {
            0 => 0.0,
            1 => -0.0,
            2 => f64::MAX,
            3 => f64::MIN_POSITIVE / 3.0, // subnormal
            4 => -f64::MIN_POSITIVE,
            5 => (self.next() as i64 as f64) * 1e-12,
            _ => loop {
                let x = f64::from_bits(self.next());
                if x.is_finite() {
                    break x;
                }
            },
        }
    }
    fn len(&mut self, _: &'static str, capacity: usize) -> usize {
        match self.next() % 4 {
            0 => capacity,
            1 => 0,
            _ => (self.next() % (capacity as u64 + 1)) as usize,
        }
    }
    fn char(&mut self, _: &'static str) -> char {
        const SET: [char; 8] = ['a', 'Z', ' ', '"', '\\', 'é', '✓', '🤖'];
        match self.next() % 3 {
            0 => SET[(self.next() % 8) as usize],
            _ => char::from(b' ' + (self.next() % 95) as u8),
        }
    }
}

/// Builds the JSON object of a message's wire fields. Doubles travel as
/// `{"f64": "<16 hex digits of the IEEE bits>"}` so that the comparison is
/// bit-exact (-0.0, subnormals) and needs no decimal round trip.
pub struct Json(pub serde_json::Map<String, serde_json::Value>);

pub fn f64_json(x: f64) -> serde_json::Value {
    serde_json::json!({ "f64": format!("{:016x}", x.to_bits()) })
}

impl FieldVisitor for Json {
    fn field(&mut self, name: &'static str, value: FieldValue<'_>) {
        let v = match value {
            FieldValue::Int(i) => serde_json::Value::from(i),
            FieldValue::Float(x) => f64_json(x),
            FieldValue::Bool(b) => serde_json::Value::from(b),
            FieldValue::Str(s) => serde_json::Value::from(s),
            FieldValue::Floats(xs) => xs.iter().map(|x| f64_json(*x)).collect(),
            FieldValue::Ints(xs) => xs.iter().map(serde_json::Value::from).collect(),
        };
        self.0.insert(name.to_string(), v);
    }
}

pub fn to_json<M: LcmMessage>(m: &M) -> serde_json::Value {
    let mut j = Json(serde_json::Map::new());
    m.visit(&mut j);
    serde_json::Value::Object(j.0)
}

pub fn encode_vec<M: LcmMessage>(m: &M) -> Vec<u8> {
    let mut buf = vec![0u8; M::MAX_ENCODED_LEN];
    let n = m.encode(&mut buf).expect("encode");
    assert_eq!(n, m.encoded_len());
    buf.truncate(n);
    buf
}

/// Calls `$body` with the type alias `M` bound to every LCM message type.
#[macro_export]
macro_rules! for_each_type {
    ($m:ident => $body:block) => {{
        {
            type $m = protocol::lcm::PandaStatus;
            $body
        }
        {
            type $m = protocol::lcm::PandaCommand;
            $body
        }
        {
            type $m = protocol::lcm::WholebodyStatus;
            $body
        }
        {
            type $m = protocol::lcm::ModeCommand;
            $body
        }
        {
            type $m = protocol::lcm::EeTargetCommand;
            $body
        }
        {
            type $m = protocol::lcm::GripperCommand;
            $body
        }
        {
            type $m = protocol::lcm::StopCommand;
            $body
        }
        {
            type $m = protocol::lcm::ResumeCommand;
            $body
        }
        {
            type $m = protocol::lcm::Event;
            $body
        }
        {
            type $m = protocol::lcm::SimGroundTruth;
            $body
        }
    }};
}

/// Number of LCM message types (the .lcm files).
pub const TYPE_COUNT: usize = 10;
