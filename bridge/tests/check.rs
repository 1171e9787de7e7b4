//! `moca check` as a process, on the shipped and on broken configurations.
use std::path::PathBuf;
use std::process::Command;

const MOCA: &str = env!("CARGO_BIN_EXE_moca");

fn shipped(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../config")
        .join(name)
}

fn check(path: &std::path::Path, extra: &[&str]) -> (bool, String, String) {
    let out = Command::new(MOCA)
        .args(["check", "--config"])
        .arg(path)
        .args(extra)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn shipped_configs_are_valid() {
    for name in ["moca-robot.toml", "moca-sim.toml", "summit-xl-steel.toml"] {
        let (ok, out, err) = check(&shipped(name), &["--no-interfaces"]);
        assert!(ok, "{name}: {err}");
        assert!(
            out.contains("is valid") && out.contains("CAN bus load"),
            "{out}"
        );
        assert!(out.contains("mission"), "{out}");
    }
}

fn broken(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("moca-check-test-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("moca.toml");
    // Keep the shipped URDF reachable from the temporary directory.
    let urdf = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../controller/urdf/moca.urdf");
    std::fs::write(
        &p,
        format!("[model]\nurdf = {:?}\n{text}", urdf.display().to_string()),
    )
    .unwrap();
    p
}

#[test]
fn broken_configs_name_file_line_field_and_reason() {
    let cases = [
        (
            "[limits.base]\nmax_velocity = -0.5\n",
            ":4:",
            "limits.base.max_velocity",
            "must be in (0, 3]",
        ),
        (
            "[watchdog]\nstatus_timeout_ms = 25\n",
            ":4:",
            "watchdog.status_timeout_ms",
            "[1, 10] ms",
        ),
        (
            "[can]\nbitrat = 500000\n",
            ":4:",
            "can.bitrat",
            "unknown field",
        ),
        (
            "[can]\nbase_divider = 1\n",
            ":4:",
            "can.base_divider",
            "bus load",
        ),
        (
            "[lcm]\nurl = \"udpm://10.1.2.3:7667\"\n",
            ":4:",
            "lcm.url",
            "not a multicast address",
        ),
        (
            "[mission]\nfile = \"missing.toml\"\n",
            "",
            "missing.toml",
            "cannot read",
        ),
        (
            "[modes.mlm]\ns_v_task = [1000, 0, 1000]\n",
            ":4:",
            "modes.mlm.s_v_task[1]",
            "positive",
        ),
    ];
    for (i, (text, line, field, reason)) in cases.iter().enumerate() {
        let p = broken(&format!("c{i}"), text);
        let (ok, _out, err) = check(&p, &["--no-interfaces"]);
        assert!(!ok, "{text} passed");
        let first = err.lines().next().unwrap_or("");
        assert!(
            first.starts_with(&p.display().to_string()) || first.contains("missing.toml"),
            "{first}"
        );
        assert!(
            first.contains(line) && first.contains(field) && first.contains(reason),
            "{text}: {err}"
        );
        assert!(err.contains("1 problem"), "{err}");
    }
}

#[test]
fn a_missing_can_interface_fails_the_check() {
    let p = broken("iface", "[can]\ninterface = \"nosuchcan9\"\n");
    let (ok, _out, err) = check(&p, &[]);
    assert!(!ok);
    assert!(
        err.contains("can.interface") && err.contains("no network interface 'nosuchcan9'"),
        "{err}"
    );
}

/// A configured e-stop whose GPIO chip does not exist fails the check, naming the field and
/// line (this machine has no /dev/gpiochip*: `moca run` would refuse to start).
#[test]
fn a_missing_gpio_chip_fails_the_check() {
    let p = broken(
        "gpio",
        "[safety]\nestop = { chip = \"/dev/gpiochip-moca-none\", line = 17, active = \"low\" }\n",
    );
    let (ok, _out, err) = check(&p, &[]);
    assert!(!ok);
    let line = err
        .lines()
        .find(|l| l.contains("safety.estop.chip"))
        .unwrap_or_else(|| panic!("no safety.estop.chip problem: {err}"));
    assert!(
        line.contains(":4:") && line.contains("no GPIO chip /dev/gpiochip-moca-none"),
        "{line}"
    );
}

#[test]
fn an_operator_interface_reachable_from_the_lan_is_a_warning() {
    let p = broken(
        "operator-lan.toml",
        "[lcm]\noperator_url = \"udpm://239.255.76.67:7668?ttl=1\"\n",
    );
    let (_, out, err) = check(&p, &["--no-interfaces"]);
    let all = format!("{out}{err}");
    assert!(
        all.contains("lcm.operator_url") && all.contains("anyone there can command the robot"),
        "{all}"
    );
    // The shipped robot configuration keeps it on this PC.
    let (_, out, err) = check(&shipped("moca-robot.toml"), &["--no-interfaces"]);
    assert!(
        !format!("{out}{err}").contains("anyone there can command"),
        "{out}{err}"
    );
}
