//! Issue 7: the jar that `scripts/build-lcm-jar.sh` builds (lcm-gen --java,
//! then javac against /usr/share/java/lcm.jar) decodes Rust-encoded messages
//! of every type field for field (`tests/peers/lcm/LcmDump.java` prints the
//! fields the generated classes decoded, by reflection).

mod lcm_support;
use lcm_support::*;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

const SAMPLES: usize = 200;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

#[test]
fn jar_decodes_rust_messages() {
    let dir = temp_dir("java");
    let out = Command::new(root().join("scripts/build-lcm-jar.sh"))
        .arg(&dir)
        .output()
        .expect("run scripts/build-lcm-jar.sh");
    assert!(
        out.status.success(),
        "build-lcm-jar.sh: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let jar = dir.join("moca_lcmtypes.jar");
    assert_eq!(
        String::from_utf8_lossy(&out.stdout).trim(),
        jar.to_str().unwrap()
    );

    let classes = dir.join("dump");
    let cp = format!("{}:/usr/share/java/lcm.jar", jar.display());
    let st = Command::new("javac")
        .args(["-nowarn", "-cp", &cp, "-d"])
        .arg(&classes)
        .arg(root().join("tests/peers/lcm/LcmDump.java"))
        .status()
        .expect("javac");
    assert!(st.success());
    let cp = format!("{cp}:{}", classes.display());

    let mut n = 0;
    for_each_type!(M => {
        // The class in the jar has the Rust fingerprint.
        let fp = Command::new("java").args(["-cp", &cp, "LcmDump", "--fingerprint", M::LCM_TYPE]).output().unwrap();
        assert!(fp.status.success(), "{}", String::from_utf8_lossy(&fp.stderr));
        assert_eq!(String::from_utf8_lossy(&fp.stdout).trim(), format!("{:016x}", M::FINGERPRINT));

        let mut rng = Rng(0x7A7A ^ M::FINGERPRINT);
        let msgs: Vec<M> = (0..SAMPLES).map(|_| M::from_source(&mut rng)).collect();
        let input: String = msgs.iter().map(|m| hex(&encode_vec(m)) + "\n").collect();
        let mut child = Command::new("java")
            .args(["-cp", &cp, "LcmDump", M::LCM_TYPE])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // Feed stdin from a thread: Java answers line by line, so writing
        // everything first would fill both pipes.
        let mut stdin = child.stdin.take().unwrap();
        let feeder = std::thread::spawn(move || stdin.write_all(input.as_bytes()));
        let out = child.wait_with_output().unwrap();
        feeder.join().unwrap().unwrap();
        assert!(out.status.success(), "{}: {}", M::LCM_TYPE, String::from_utf8_lossy(&out.stderr));
        let lines: Vec<&str> = std::str::from_utf8(&out.stdout).unwrap().lines().collect();
        assert_eq!(lines.len(), msgs.len());
        for (line, m) in lines.iter().zip(&msgs) {
            let got: serde_json::Value = serde_json::from_str(line).unwrap();
            assert_eq!(got, to_json(m), "{}: Java decoded different fields", M::LCM_TYPE);
            n += 1;
        }
    });
    println!("java decoded {n} Rust-encoded messages");
    let _ = std::fs::remove_dir_all(&dir);
}
