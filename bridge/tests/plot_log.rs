//! `moca plot LOGFILE`: logs written by `moca_tools::lcmlog::LogWriter` and,
//! separately, recorded by the real `lcm-logger` (Debian's liblcm-bin) from
//! `moca.wholebody_status` messages published with moca-lcm over udpm, read
//! back field by field and plotted by the `moca` executable as a process.
//! The plots are checked without looking at them: valid PNG headers and sizes,
//! and the samples drawn per series (plot_stats.json) equal the samples the
//! test put into the log.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use moca_tools::lcmlog::{LogReader, LogWriter};
use protocol::lcm::WholebodyStatus;
use serde_json::Value;

const PHASES: [i8; 3] = [
    WholebodyStatus::PHASE_LOCOMOTION,
    WholebodyStatus::PHASE_REACH_GRASP,
    WholebodyStatus::PHASE_DOOR_OPENING,
];

/// A status sample of tick `k` of a mission run whose three phases run in
/// `modes` with `per_phase` ticks each: every field set (distinct values per
/// field and tick), a 200-tick sigmoid blend at each phase start.
fn status(k: usize, per_phase: usize, modes: [i8; 3], t0_us: i64) -> WholebodyStatus {
    let p = (k / per_phase).min(2);
    let in_phase = k - p * per_phase;
    let t = k as f64 * 1e-3;
    let prev = if p == 0 { modes[0] } else { modes[p - 1] };
    let blending = p > 0 && in_phase < 200 && prev != modes[p];
    let s = 1.0 / (1.0 + (-(in_phase as f64 - 100.0) / 20.0).exp());
    let base = [0.3 * t, 0.01 * (t * 2.0).sin(), 0.05 * t];
    let mut q = [0.0; 10];
    q[..3].copy_from_slice(&base);
    for (i, qi) in q.iter_mut().enumerate().skip(3) {
        *qi = 0.1 * i as f64 + 0.2 * (t * (0.5 + 0.1 * i as f64)).sin();
    }
    let arr = |n: usize, a: f64| -> Vec<f64> {
        (0..n)
            .map(|i| a * (i as f64 + 1.0) * (t + 0.1).cos())
            .collect()
    };
    let c10 = |a: f64| -> [f64; 10] { arr(10, a).try_into().unwrap() };
    let ee = [
        base[0] + 0.5 + 0.05 * t.sin(),
        base[1] + 0.02 * t.cos(),
        0.9 + 0.01 * t,
    ];
    WholebodyStatus {
        utime: t0_us + (k as i64) * 1000,
        mode: if blending { prev } else { modes[p] },
        mode_from: if blending { prev } else { modes[p] },
        mode_to: modes[p],
        blend: if blending { s } else { 0.0 },
        phase: PHASES[p],
        q,
        dq: c10(0.01),
        base_pose: base,
        base_twist: [0.3, 0.02 * (t * 2.0).cos(), 0.05],
        ee_position: ee,
        ee_quaternion: [1.0, 0.0, 0.0, 0.0],
        ee_target_position: [ee[0] + 0.001 * (t * 40.0).sin(), ee[1], ee[2] - 0.002],
        ee_target_quaternion: [0.0, 1.0, 0.0, 0.0],
        f_c: arr(6, 2.0).try_into().unwrap(),
        tau_task: c10(0.5),
        tau_null: c10(0.1),
        tau: c10(0.6),
        manipulability: 0.4 + 0.1 * (t * (1.0 + modes[p] as f64)).sin(),
        joint_limit_index: -0.2 - 0.05 * (t * (1.0 + modes[p] as f64)).cos(),
        wheel_target: [1.0, -1.0, 1.0 + t, -1.0 - t],
        wheel_actual: [0.9, -0.9, 0.95 + t, -0.95 - t],
        period_us: 1000 + (k % 7) as i32 - 3,
        compute_us: 150 + (k % 13) as i32,
        late_ticks: (k / 400) as i32,
        run_state: WholebodyStatus::RUN_RUNNING,
        fault_flags: 0,
        limit_flags: if k.is_multiple_of(100) {
            WholebodyStatus::LIMIT_ARM_TORQUE
        } else {
            0
        },
        // The bus members (issue 7) are not plotted.
        ..Default::default()
    }
}

fn encode(s: &WholebodyStatus) -> Vec<u8> {
    let mut b = vec![0u8; WholebodyStatus::MAX_ENCODED_LEN];
    let n = s.encode(&mut b).unwrap();
    b.truncate(n);
    b
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("moca-plot-log-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn moca_plot(log: &Path, out: &Path) -> (std::process::Output, Value) {
    let o = Command::new(env!("CARGO_BIN_EXE_moca"))
        .arg("plot")
        .arg(log)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    let stats = std::fs::read_to_string(out.join("plot_stats.json"))
        .map(|t| serde_json::from_str(&t).unwrap())
        .unwrap_or(Value::Null);
    (o, stats)
}

/// A PNG with a valid signature and IHDR, of `size`, and not trivially small.
fn check_png(path: &Path, size: (u32, u32)) {
    let b = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n", "{}", path.display());
    assert_eq!(&b[12..16], b"IHDR", "{}", path.display());
    let w = u32::from_be_bytes(b[16..20].try_into().unwrap());
    let h = u32::from_be_bytes(b[20..24].try_into().unwrap());
    assert_eq!((w, h), size, "{}", path.display());
    assert!(
        b.len() > 8_000,
        "{}: only {} bytes",
        path.display(),
        b.len()
    );
}

/// For the PNG named `file` in plot_stats.json: (series name, drawn, given).
fn drawn(stats: &Value, file: &Path) -> Vec<(String, u64, u64)> {
    let p = stats["plots"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["file"].as_str() == Some(file.to_str().unwrap()))
        .unwrap_or_else(|| panic!("{} not in plot_stats.json", file.display()));
    p["series"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            (
                s["name"].as_str().unwrap().to_string(),
                s["drawn"].as_u64().unwrap(),
                s["given"].as_u64().unwrap(),
            )
        })
        .collect()
}

const PER_RUN: [(&str, (u32, u32), usize); 6] = [
    ("fig3.png", (1200, 1100), 9),
    ("mode.png", (1200, 700), 3),
    ("indices.png", (1200, 800), 2),
    ("joints.png", (1200, 600), 7),
    ("wheels.png", (1200, 800), 8),
    ("timing.png", (1200, 800), 3),
];

/// Every per-run figure of `dir` exists, and each series drew `n` samples.
fn check_run_dir(stats: &Value, dir: &Path, n: u64) {
    for (f, size, series) in PER_RUN {
        let p = dir.join(f);
        check_png(&p, size);
        let d = drawn(stats, &p);
        assert_eq!(d.len(), series, "{}: {d:?}", p.display());
        for (name, dr, given) in d {
            assert_eq!((dr, given), (n, n), "{} series {name}", p.display());
        }
    }
    let csv = std::fs::read_to_string(dir.join("status.csv")).unwrap();
    assert_eq!(csv.lines().count() as u64, n + 1);
    assert!(dir.join("summary.json").exists());
}

#[test]
fn three_runs_written_by_the_writer_with_malformed_messages_and_junk() {
    let dir = tmp("writer");
    let log = dir.join("runs.lcmlog");
    // Run k: its phases' modes and ticks per phase (different lengths, so a
    // mix-up between runs shows in the counts).
    let runs: [([i8; 3], usize); 3] = [
        ([1, 2, 3], 500), // the paper: Locomotion -> Manipulation -> MLM
        ([0, 0, 2], 400), // CLM, CLM, Manipulation
        ([3, 3, 0], 300), // MLM, MLM, CLM
    ];
    // Run 1 into one buffer, runs 2 and 3 into another: junk goes between.
    let mut parts = [LogWriter::new(Vec::new()), LogWriter::new(Vec::new())];
    let mut malformed = 0;
    let mut t = 1_700_000_000_000_000i64;
    for (r, (modes, per)) in runs.iter().enumerate() {
        let w = &mut parts[r.min(1)];
        for k in 0..3 * per {
            let s = status(k, *per, *modes, 1_000_000 * r as i64);
            w.write_event(t, "MOCA_STATUS", &encode(&s)).unwrap();
            t += 1000;
            if k % 250 == 7 {
                w.write_event(t, "PANDA_STATUS", b"not ours").unwrap();
            }
            if k == 100 {
                // Short, wrong type, non-finite: counted, not fatal.
                w.write_event(t, "MOCA_STATUS", &encode(&s)[..100]).unwrap();
                w.write_event(t, "MOCA_STATUS", &[0u8; 700]).unwrap();
                let mut b = encode(&s);
                // blend follows the fingerprint (8), utime (8) and three i8.
                b[19..27].copy_from_slice(&f64::NAN.to_be_bytes());
                w.write_event(t, "MOCA_STATUS", &b).unwrap();
                malformed += 3;
            }
        }
    }
    let [a, b] = parts;
    let a = a.finish().unwrap();
    let b = b.finish().unwrap();
    let mut all = a.clone();
    all.extend_from_slice(b"garbage bytes of a broken disk"); // 30 bytes
    all.extend_from_slice(&b);
    all.extend_from_slice(&a[..40]); // a truncated event: the logger was killed
    std::fs::write(&log, &all).unwrap();

    let out = dir.join("out");
    let (o, stats) = moca_plot(&log, &out);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(stats["malformed"].as_u64(), Some(malformed), "{stdout}");
    assert_eq!(stats["skipped_bytes"].as_u64(), Some(30), "{stdout}");
    assert!(
        stats["log_error"].as_str().unwrap().contains("truncated"),
        "{stdout}"
    );
    assert_eq!(
        stats["other_channels"]["PANDA_STATUS"].as_u64(),
        Some(6 + 5 + 4),
        "{stdout}"
    );
    let rs = stats["runs"].as_array().unwrap();
    assert_eq!(rs.len(), 3, "{stdout}");
    for (r, (modes, per)) in runs.iter().enumerate() {
        let n = 3 * *per as u64;
        assert_eq!(rs[r]["samples"].as_u64(), Some(n));
        let span = rs[r]["span_s"].as_f64().unwrap();
        assert!((span - (n - 1) as f64 * 1e-3).abs() < 1e-9, "{span}");
        let ph = rs[r]["phases"].as_array().unwrap();
        assert_eq!(ph.len(), 3);
        let name = |m: i8| ["clm", "locomotion", "manipulation", "mlm"][m as usize];
        for p in 0..3 {
            assert_eq!(ph[p]["mode"].as_str(), Some(name(modes[p])));
        }
        check_run_dir(&stats, &out.join(format!("run{}", r + 1)), n);
        assert!(
            stdout.contains(&format!("run {}: {n} samples", r + 1)),
            "{stdout}"
        );
    }
    // Comparisons: Fig. 4 over three locomotion modes (7 joints each),
    // Fig. 5 over three reach modes, Fig. 6 MLM (run 1) vs Manipulation
    // (run 2), Fig. 7 MLM (run 1) vs CLM (run 3) over the door phase.
    assert_eq!(
        stats["comparisons"],
        serde_json::json!(["fig4", "fig5", "fig6", "fig7"])
    );
    let f4 = drawn(&stats, &out.join("fig4.png"));
    assert_eq!(f4.len(), 3);
    assert!(f4.iter().all(|s| s.1 == 7 && s.2 == 7), "{f4:?}");
    let f5 = drawn(&stats, &out.join("fig5.png"));
    // After the 200-tick transition: run 1 changes mode into reach (500 - 200
    // ticks), runs 2 (400) and 3 (300) do not.
    let mut f5n: Vec<u64> = f5.iter().map(|s| s.1).collect();
    f5n.sort();
    assert_eq!(f5n, vec![300, 300, 400], "{f5:?}");
    let f6 = drawn(&stats, &out.join("fig6.png"));
    assert_eq!(
        f6.iter().map(|s| (s.0.as_str(), s.1)).collect::<Vec<_>>(),
        vec![
            ("mlm (run 1)", 500),
            ("manipulation (run 2)", 400),
            ("mlm (run 1)", 500),
            ("manipulation (run 2)", 400)
        ]
    );
    let f7 = drawn(&stats, &out.join("fig7.png"));
    assert_eq!(
        f7.iter().map(|s| (s.0.as_str(), s.1)).collect::<Vec<_>>(),
        vec![
            ("mlm (run 1)", 500),
            ("clm (run 3)", 300),
            ("mlm (run 1)", 500),
            ("clm (run 3)", 300)
        ]
    );
    for (f, size) in [
        ("fig4.png", (900, 600)),
        ("fig5.png", (900, 600)),
        ("fig6.png", (900, 800)),
        ("fig7.png", (900, 800)),
    ] {
        check_png(&out.join(f), size);
    }
    let c: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("comparisons.json")).unwrap())
            .unwrap();
    // Mean manipulability of run 1's door phase, recomputed here.
    let mean: f64 = (1000..1500)
        .map(|k| status(k, 500, [1, 2, 3], 0).manipulability)
        .sum::<f64>()
        / 500.0;
    let got = c["fig6_mean_manipulability"]["mlm"].as_f64().unwrap();
    assert!((got - mean).abs() < 1e-12, "{got} vs {mean}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn no_samples_exits_1_and_missing_file_exits_2() {
    let dir = tmp("empty");
    let log = dir.join("other.lcmlog");
    let mut w = LogWriter::create(&log).unwrap();
    w.write_event(0, "MOCA_STATUS", b"\x00\x01").unwrap();
    w.write_event(0, "X", b"").unwrap();
    w.finish().unwrap();
    let (o, _) = moca_plot(&log, &dir.join("out"));
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("no decodable MOCA_STATUS sample (2 events, 1 malformed)"),
        "{err}"
    );
    let (o, _) = moca_plot(&dir.join("missing.lcmlog"), &dir.join("out"));
    assert_eq!(o.status.code(), Some(2));
    let _ = std::fs::remove_dir_all(&dir);
}

struct Logger(Child);

impl Drop for Logger {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn lcm_logger_available() -> bool {
    Command::new("lcm-logger")
        .arg("-h")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok()
}

#[test]
fn recorded_by_lcm_logger_read_back_field_by_field_and_plotted() {
    assert!(
        lcm_logger_available(),
        "lcm-logger is missing: apt-get install liblcm-bin"
    );
    let dir = tmp("logger");
    let log = dir.join("run.lcmlog");
    // A port of our own (other tests use 7667 and nearby).
    let port = 7740 + std::process::id() % 50;
    let url = format!("udpm://239.255.76.67:{port}?ttl=0");
    // The logger asks for a 4 MB socket buffer (capped by net.core.rmem_max).
    let logger_url = format!("{url}&recv_buf_size=4194304");
    let mut logger = Logger(
        Command::new("lcm-logger")
            .arg("-q")
            .arg(format!("--lcm-url={logger_url}"))
            .arg("-c")
            .arg("MOCA_.*")
            .arg(&log)
            .stdout(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let lcm = moca_lcm::Lcm::new(&url).unwrap();
    let probe = moca_lcm::Channel::new("MOCA_PROBE").unwrap();
    let status_ch = moca_lcm::Channel::new("MOCA_STATUS").unwrap();
    // Wait until the logger has subscribed: a probe shows up in its file.
    let t0 = Instant::now();
    while std::fs::metadata(&log).map_or(0, |m| m.len()) == 0 {
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "lcm-logger wrote nothing"
        );
        lcm.publish(&probe, b"probe").unwrap();
        std::thread::sleep(Duration::from_millis(50));
    }
    let per = 200;
    let sent: Vec<WholebodyStatus> = (0..3 * per)
        .map(|k| status(k, per, [1, 2, 3], 5_000_000))
        .collect();
    let mut buf = vec![0u8; WholebodyStatus::MAX_ENCODED_LEN];
    for (k, s) in sent.iter().enumerate() {
        lcm.publish_message(&status_ch, s, &mut buf).unwrap();
        if k == 50 {
            lcm.publish(&status_ch, b"malformed").unwrap();
        }
        std::thread::sleep(Duration::from_micros(700));
    }
    // Let the logger catch up before it is stopped (it exits on SIGINT without draining
    // its socket): until its file holds nine in ten of the messages sent (each event is
    // its 737-byte message plus a header of 28 bytes and the channel's name) or stops
    // growing for a second, at most 10 s. A fixed 0.4 s recorded none of 600 on a loaded
    // 2-core machine.
    let want = (sent.len() as u64 * 9 / 10) * (WholebodyStatus::MAX_ENCODED_LEN as u64 + 28);
    let (t0, mut last, mut still) = (Instant::now(), 0u64, Instant::now());
    while t0.elapsed() < Duration::from_secs(10) {
        let len = std::fs::metadata(&log).map_or(0, |m| m.len());
        if len >= want {
            break;
        }
        if len != last {
            (last, still) = (len, Instant::now());
        } else if still.elapsed() > Duration::from_secs(1) {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    // SIGINT: the logger flushes and exits.
    unsafe { libc::kill(logger.0.id() as i32, libc::SIGINT) };
    let t0 = Instant::now();
    while logger.0.try_wait().unwrap().is_none() {
        assert!(
            t0.elapsed() < Duration::from_secs(5),
            "lcm-logger did not exit on SIGINT"
        );
        std::thread::sleep(Duration::from_millis(20));
    }

    // Read back with our reader: strict mode, no error.
    let events: Vec<_> = LogReader::open(&log).unwrap().map(|e| e.unwrap()).collect();
    for (i, e) in events.iter().enumerate() {
        assert_eq!(e.event_number, i as u64, "lcm-logger numbers events from 0");
    }
    assert!(events
        .windows(2)
        .all(|w| w[0].timestamp_us <= w[1].timestamp_us));
    let now_us = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_micros() as i64;
    assert!(
        (now_us - events[0].timestamp_us).abs() < 120_000_000,
        "timestamps are wall clock µs"
    );
    let status: Vec<_> = events
        .iter()
        .filter(|e| e.channel == "MOCA_STATUS")
        .collect();
    // UDP multicast may drop datagrams when the logger is starved of CPU (a
    // loaded machine, even with a 4 MB receive buffer): require nearly all,
    // in order, and compare each recorded one with the sample it was sent as.
    let decoded: Vec<_> = status
        .iter()
        .map(|e| WholebodyStatus::decode(&e.data))
        .collect();
    let malformed = decoded.iter().filter(|d| d.is_err()).count() as u64;
    assert!(malformed <= 1);
    let got: Vec<WholebodyStatus> = decoded.into_iter().filter_map(Result::ok).collect();
    assert!(
        got.len() * 10 >= sent.len() * 9,
        "only {} of {} recorded",
        got.len(),
        sent.len()
    );
    assert!(got.windows(2).all(|w| w[0].utime < w[1].utime));
    for g in &got {
        let s = &sent[((g.utime - 5_000_000) / 1000) as usize];
        assert_eq!(g.utime, s.utime);
        assert_eq!(
            (g.mode, g.mode_from, g.mode_to, g.phase),
            (s.mode, s.mode_from, s.mode_to, s.phase)
        );
        assert_eq!(g.blend.to_bits(), s.blend.to_bits());
        assert_eq!(g.q, s.q);
        assert_eq!(g.ee_position, s.ee_position);
        assert_eq!(g.wheel_actual, s.wheel_actual);
        assert_eq!(
            (g.period_us, g.compute_us, g.late_ticks),
            (s.period_us, s.compute_us, s.late_ticks)
        );
        assert_eq!(g, s, "every other field");
    }
    println!(
        "lcm-logger recorded {} of {} samples",
        got.len(),
        sent.len()
    );

    let out = dir.join("out");
    let (o, stats) = moca_plot(&log, &out);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(stats["malformed"].as_u64(), Some(malformed), "{stdout}");
    assert!(stats["other_channels"]["MOCA_PROBE"].as_u64().unwrap() >= 1);
    assert_eq!(stats["runs"].as_array().unwrap().len(), 1);
    check_run_dir(&stats, &out, got.len() as u64);
    println!("{stdout}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn fig6_means_leave_out_the_statuses_of_a_stopped_core() {
    // Run 1 the paper (MLM opens the door), run 2 opens in Manipulation and a guard stops it
    // 250 ticks into the opening: its last 150 statuses report a stopped core (zeros for both
    // indices, as the bridge sends them). Fig. 6's means are over the running statuses only.
    let dir = tmp("stopped");
    let log = dir.join("runs.lcmlog");
    let mut w = LogWriter::new(Vec::new());
    let mut t = 1_700_000_000_000_000i64;
    for k in 0..1500 {
        let s = status(k, 500, [1, 2, 3], 0);
        w.write_event(t, "MOCA_STATUS", &encode(&s)).unwrap();
        t += 1000;
    }
    t += 2_000_000; // a new run after a gap
    for k in 0..1200 {
        let mut s = status(k, 400, [0, 0, 2], 1_000_000);
        if k >= 1050 {
            s.run_state = WholebodyStatus::RUN_FAULT;
            s.fault_flags = 1024;
            s.manipulability = 0.0;
            s.joint_limit_index = 0.0;
        }
        w.write_event(t, "MOCA_STATUS", &encode(&s)).unwrap();
        t += 1000;
    }
    std::fs::write(&log, w.finish().unwrap()).unwrap();
    let out = dir.join("out");
    let (o, _) = moca_plot(&log, &out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let c: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("comparisons.json")).unwrap())
            .unwrap();
    let mean = |f: fn(&WholebodyStatus) -> f64| {
        (800..1050)
            .map(|k| f(&status(k, 400, [0, 0, 2], 0)))
            .sum::<f64>()
            / 250.0
    };
    for (key, want) in [
        ("fig6_mean_manipulability", mean(|s| s.manipulability)),
        ("fig6_mean_joint_limit_index", mean(|s| s.joint_limit_index)),
    ] {
        let got = c[key]["manipulation"].as_f64().unwrap();
        assert!((got - want).abs() < 1e-12, "{key}: {got} vs {want}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
