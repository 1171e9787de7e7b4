//! Issue 7: messages *published* by Rust (moca-lcm over udpm on loopback)
//! are received and decoded by lcm.jar's own Java LCM client with the
//! classes from `scripts/build-lcm-jar.sh` (what lcm-spy does), field for
//! field, for a 1 kHz status type and a string-carrying type.

#[path = "../../../protocol/tests/lcm_support/mod.rs"]
mod lcm_support;
use lcm_support::*;
use moca_lcm::{Channel, Lcm};
use protocol::lcm::LcmMessage;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Builds the jar and the dumper; returns the Java class path.
fn java_classpath(dir: &Path) -> String {
    let out = Command::new(root().join("scripts/build-lcm-jar.sh"))
        .arg(dir)
        .output()
        .expect("scripts/build-lcm-jar.sh");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let cp = format!(
        "{}:/usr/share/java/lcm.jar",
        dir.join("moca_lcmtypes.jar").display()
    );
    let classes = dir.join("dump");
    let st = Command::new("javac")
        .args(["-nowarn", "-cp", &cp, "-d"])
        .arg(&classes)
        .arg(root().join("tests/peers/lcm/LcmDump.java"))
        .status()
        .expect("javac");
    assert!(st.success());
    format!("{cp}:{}", classes.display())
}

fn published_to_java<M: LcmMessage + std::fmt::Debug>(
    cp: &str,
    port: u16,
    channel: &str,
    n: usize,
) {
    let url = format!("udpm://239.255.76.67:{port}?ttl=0");
    let mut child = Command::new("java")
        .args([
            "-cp",
            cp,
            "LcmDump",
            "--listen",
            &url,
            channel,
            M::LCM_TYPE,
            &n.to_string(),
        ])
        .stdout(Stdio::piped())
        .spawn()
        .expect("java");
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    assert_eq!(lines.next().unwrap().unwrap(), "READY");

    let lcm = Lcm::new(&url).unwrap();
    let ch = Channel::new(channel).unwrap();
    let mut buf = vec![0u8; M::MAX_ENCODED_LEN];
    let mut rng = Rng(port as u64);
    let msgs: Vec<M> = (0..n).map(|_| M::from_source(&mut rng)).collect();
    for m in &msgs {
        lcm.publish_message(&ch, m, &mut buf).unwrap();
        std::thread::sleep(Duration::from_millis(5));
    }
    let mut got = 0;
    for (line, m) in lines.by_ref().zip(&msgs) {
        let v: serde_json::Value = serde_json::from_str(&line.unwrap()).unwrap();
        assert_eq!(
            v,
            to_json(m),
            "{}: Java received different fields",
            M::LCM_TYPE
        );
        got += 1;
    }
    assert!(child.wait().unwrap().success());
    assert_eq!(got, n, "{}: Java received {got} of {n}", M::LCM_TYPE);
    println!(
        "{}: {n} Rust-published messages decoded by Java",
        M::LCM_TYPE
    );
}

#[test]
fn java_lcm_client_decodes_rust_published_messages() {
    let dir = temp_dir("spy");
    let cp = java_classpath(&dir);
    published_to_java::<protocol::lcm::WholebodyStatus>(&cp, 7714, "MOCA_STATUS", 100);
    published_to_java::<protocol::lcm::Event>(&cp, 7715, "MOCA_EVENT", 50);
    published_to_java::<protocol::lcm::PandaStatus>(&cp, 7716, "PANDA_STATUS", 50);
    let _ = std::fs::remove_dir_all(&dir);
}
