//! `moca check`: everything that can be checked before running — the
//! configuration's values, the URDF, the mission, the CAN bus load at the
//! chosen base rate, and that the interfaces exist on this machine.

use std::path::{Path, PathBuf};

use moca_config::{line_col, locate, Config};

/// What to check besides the files.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CheckOptions {
    /// Check that the CAN interface, the LCM multicast route and the CPUs exist here.
    pub interfaces: bool,
}

/// The outcome: problems (any makes the check fail) and notes (figures, things not checked).
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct CheckReport {
    pub problems: Vec<String>,
    /// Valid, but probably not what a robot wants (the check still passes).
    pub warnings: Vec<String>,
    pub notes: Vec<String>,
}

impl CheckReport {
    /// No problem found.
    pub fn ok(&self) -> bool {
        self.problems.is_empty()
    }
}

/// `FILE:LINE:COL: path: reason`, located in the configuration's text.
fn at(file: &Path, src: &str, path: &str, reason: &str) -> String {
    match locate(src, path).map(|s| line_col(src, s.start)) {
        Some((l, c)) => format!("{}:{l}:{c}: {path}: {reason}", file.display()),
        None => format!("{}: {path}: {reason}", file.display()),
    }
}

/// Check the configuration file at `path`.
pub fn check(path: &Path, opts: CheckOptions) -> CheckReport {
    let mut r = CheckReport::default();
    let cfg = match Config::load(path) {
        Ok(c) => c,
        Err(e) => {
            r.problems.extend(e.to_string().lines().map(str::to_string));
            return r;
        }
    };
    let src = std::fs::read_to_string(path).unwrap_or_default();

    match cfg.load_model() {
        Ok(m) => {
            for i in 0..7 {
                let (t, max) = (cfg.limits.arm.tau_max[i], m.tau_max[i]);
                if t > max {
                    r.problems.push(at(
                        path,
                        &src,
                        &format!("limits.arm.tau_max[{i}]"),
                        &format!(
                            "{t} Nm exceeds the URDF's effort limit {max} Nm of joint {}",
                            i + 1
                        ),
                    ));
                }
            }
            r.notes.push(format!(
                "URDF {}: root link {}, TCP link {}",
                m.urdf_path.as_ref().unwrap_or(&cfg.model.urdf).display(),
                m.root_link.as_str(),
                m.tcp_link.as_str()
            ))
        }
        Err(e) => r
            .problems
            .push(at(path, &src, "model.urdf", &e.to_string())),
    }

    driver_expiry(&cfg, path, &src, &mut r);

    if let Err(e) = cfg.controller_config(moca_config::Mode::Clm).validate() {
        r.problems.push(format!(
            "{}: the controller refuses this configuration: {e:?}",
            path.display()
        ));
    }

    match &cfg.mission.file {
        Some(f) => match moca_config::mission::from_file(f) {
            Ok(m) => r.notes.push(format!(
                "mission {}: '{}', {} phases",
                f.display(),
                m.spec().name,
                m.len()
            )),
            Err(e) => {
                r.problems.extend(e.to_string().lines().map(str::to_string));
            }
        },
        None => r
            .notes
            .push("no mission.file: `moca run` waits for live commands".into()),
    }

    bus_load(&cfg, path, &src, &mut r);
    operator_interface(&cfg, &mut r);

    if opts.interfaces {
        interfaces(&cfg, path, &src, &mut r);
    } else {
        r.notes
            .push("interfaces not checked (--no-interfaces)".into());
    }
    r
}

/// The operator interface: who can command the robot (README, "Who may move the robot").
fn operator_interface(cfg: &Config, r: &mut CheckReport) {
    let ttl = |url: &str| {
        url.split_once('?')
            .and_then(|(_, o)| o.split('&').find_map(|kv| kv.strip_prefix("ttl=")))
            .and_then(|v| v.parse::<u8>().ok())
            .unwrap_or(0)
    };
    if cfg.lcm.operator_url == cfg.lcm.url {
        r.notes.push(format!(
            "LCM: the operator interface shares the arm link's URL {} (a test bench's set-up)",
            cfg.lcm.url
        ));
    }
    if ttl(&cfg.lcm.operator_url) > 0 {
        r.warnings.push(format!(
            "lcm.operator_url {}: ttl > 0, the operator interface (MOCA_* commands) is meant to be reached from the LAN; LCM has no authentication: anyone there can command the robot",
            cfg.lcm.operator_url
        ));
    }
}

fn bus_load(cfg: &Config, path: &Path, src: &str, r: &mut CheckReport) {
    use protocol::can::busload::{check_bus_load, BusConfig};
    let c = &cfg.can;
    let mut bus = BusConfig::product(c.bitrate, c.base_rate_hz(), 4);
    bus.heartbeat_ms = c.heartbeat_producer_ms as u32;
    bus.master_heartbeat_ms = cfg.watchdog.master_heartbeat_ms as u32;
    match check_bus_load(&bus, c.max_bus_load) {
        Ok(l) => r.notes.push(format!(
            "CAN bus load {:.1} % worst case at {} Hz base cycle, {} bit/s (limit {:.0} %)",
            l.load * 100.0,
            c.base_rate_hz(),
            c.bitrate,
            c.max_bus_load * 100.0
        )),
        Err(e) => r
            .problems
            .push(at(path, src, "can.base_divider", &e.to_string())),
    }
}

fn interfaces(cfg: &Config, path: &Path, src: &str, r: &mut CheckReport) {
    let iface = &cfg.can.interface;
    let sys = PathBuf::from("/sys/class/net").join(iface);
    if !sys.exists() {
        let hint = if iface.starts_with("vcan") {
            format!("create it: ip link add dev {iface} type vcan && ip link set up {iface}")
        } else {
            "is the CAN adapter plugged in and its driver loaded?".to_string()
        };
        r.problems.push(at(
            path,
            src,
            "can.interface",
            &format!("no network interface '{iface}' on this machine ({hint})"),
        ));
    } else {
        let state = std::fs::read_to_string(sys.join("operstate")).unwrap_or_default();
        let flags = std::fs::read_to_string(sys.join("flags")).unwrap_or_default();
        let up = u32::from_str_radix(flags.trim().trim_start_matches("0x"), 16)
            .map(|f| f & 1 == 1)
            .unwrap_or(false);
        if !up {
            r.problems.push(at(
                path,
                src,
                "can.interface",
                &format!("interface '{iface}' is down (ip link set up {iface})"),
            ));
        } else {
            r.notes
                .push(format!("CAN interface {iface}: up ({})", state.trim()));
        }
    }

    // The e-stop input and the enable output: their GPIO chip must exist here.
    for (field, l) in [
        ("safety.estop.chip", &cfg.safety.estop),
        ("safety.enable.chip", &cfg.safety.enable),
    ] {
        if let Some(l) = l {
            if l.chip.exists() {
                r.notes.push(format!(
                    "{field}: {} line {} (present)",
                    l.chip.display(),
                    l.line
                ));
            } else {
                r.problems.push(at(
                    path,
                    src,
                    field,
                    &format!(
                        "no GPIO chip {} on this machine (ls /dev/gpiochip*; is the GPIO driver \
                         loaded?): moca run would refuse to start",
                        l.chip.display()
                    ),
                ));
            }
        }
    }

    if let Err(e) = moca_lcm::Lcm::new(&cfg.lcm.operator_url) {
        r.problems.push(at(
            path,
            src,
            "lcm.operator_url",
            &format!("liblcm cannot create an instance: {e}"),
        ));
    }
    if let Err(e) = moca_lcm::Lcm::new(&cfg.lcm.url) {
        r.problems.push(at(
            path,
            src,
            "lcm.url",
            &format!("liblcm cannot create an instance: {e}"),
        ));
    }
    if let Some(rest) = cfg.lcm.url.strip_prefix("udpm://") {
        let target = rest.split('?').next().unwrap_or("");
        let addr: std::net::SocketAddrV4 = target
            .parse()
            .unwrap_or_else(|_| "239.255.76.67:7667".parse().expect("literal"));
        let joined = std::net::UdpSocket::bind("0.0.0.0:0")
            .and_then(|s| s.join_multicast_v4(addr.ip(), &std::net::Ipv4Addr::UNSPECIFIED));
        match joined {
            Ok(()) => r.notes.push(format!("LCM multicast group {} joinable", addr.ip())),
            Err(e) => r.problems.push(at(
                path,
                src,
                "lcm.url",
                &format!(
                    "cannot join multicast group {} ({e}): add a route, e.g. ip route add 224.0.0.0/4 dev lo",
                    addr.ip()
                ),
            )),
        }
    }

    for (name, l) in [("estop", &cfg.safety.estop), ("enable", &cfg.safety.enable)] {
        if let Some(l) = l {
            if !l.chip.exists() {
                r.problems.push(at(
                    path,
                    src,
                    &format!("safety.{name}.chip"),
                    &format!("no GPIO chip {} on this machine", l.chip.display()),
                ));
            } else if !cfg!(feature = "gpio") {
                r.problems.push(at(
                    path,
                    src,
                    &format!("safety.{name}"),
                    "this moca was built without the `gpio` feature (cargo build --features gpio)",
                ));
            }
        }
    }
    if cfg.safety.estop.is_none() {
        r.notes
            .push("no safety.estop: no emergency-stop input is read".into());
    }

    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    for (i, &cpu) in cfg.realtime.cpu_affinity.iter().enumerate() {
        if cpu >= cpus {
            r.problems.push(at(
                path,
                src,
                &format!("realtime.cpu_affinity[{i}]"),
                &format!(
                    "CPU {cpu} does not exist here (this machine has CPUs 0..{})",
                    cpus - 1
                ),
            ));
        }
    }
    if let Some(f) = &cfg.logging.file {
        match f.parent() {
            Some(d) if !d.as_os_str().is_empty() && !d.is_dir() => r.problems.push(at(
                path,
                src,
                "logging.file",
                &format!("directory {} does not exist", d.display()),
            )),
            _ => {}
        }
    }
}

/// The driver's expiry against moca's watchdog: drake-franka-driver applies moca's last command
/// until it is `--expire_sec` old, then damps (franka_driver.cc, DoTorqueControl).
fn driver_expiry(cfg: &Config, path: &Path, src: &str, r: &mut CheckReport) {
    let (expire, watchdog) = (
        cfg.watchdog.driver_expire_ms,
        cfg.watchdog.status_timeout_ms,
    );
    if expire > 100.0 {
        r.warnings.push(at(
            path,
            src,
            "watchdog.driver_expire_ms",
            &format!(
                "the driver keeps applying moca's last command for {expire} ms after moca falls \
                 silent (a crash, SIGKILL, a cable): run it with --expire_sec 0.1 or less \
                 (the driver's default 0.1 s; its README uses 0.05)"
            ),
        ));
    }
    if expire <= watchdog {
        r.warnings.push(at(
            path,
            src,
            "watchdog.driver_expire_ms",
            &format!(
                "the driver's expiry ({expire} ms) is not longer than moca's status watchdog \
                 ({watchdog} ms): a stall the watchdog tolerates already makes the driver drop \
                 commands and damp the arm under a running mission"
            ),
        ));
    }
    r.notes.push(format!(
        "drake-franka-driver expiry {expire} ms (watchdog.driver_expire_ms), status watchdog {watchdog} ms"
    ));
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str, text: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("moca-check-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("moca.toml");
        std::fs::write(&p, text).unwrap();
        p
    }

    const OFF: CheckOptions = CheckOptions { interfaces: false };

    #[test]
    fn default_config_passes_without_interfaces() {
        let p = tmp(
            "ok",
            &format!(
                "[model]\nurdf = \"{}\"\n",
                moca_config::default_urdf_path().display()
            ),
        );
        let r = check(&p, OFF);
        assert!(r.ok(), "{:?}", r.problems);
        assert!(
            r.notes.iter().any(|n| n.contains("CAN bus load")),
            "{:?}",
            r.notes
        );
    }

    #[test]
    fn a_missing_urdf_is_named() {
        let p = tmp("urdf", "[model]\nurdf = \"nope.urdf\"\n");
        let r = check(&p, OFF);
        assert_eq!(r.problems.len(), 1, "{:?}", r.problems);
        assert!(
            r.problems[0].contains(":2:") && r.problems[0].contains("model.urdf"),
            "{}",
            r.problems[0]
        );
    }

    #[test]
    fn a_base_rate_too_fast_for_the_bus_is_named() {
        let p = tmp(
            "bus",
            &format!(
                "[model]\nurdf = \"{}\"\n[can]\nbase_divider = 1\n",
                moca_config::default_urdf_path().display()
            ),
        );
        let r = check(&p, OFF);
        assert_eq!(r.problems.len(), 1, "{:?}", r.problems);
        assert!(
            r.problems[0].contains("can.base_divider") && r.problems[0].contains("bus load"),
            "{}",
            r.problems[0]
        );
    }

    #[test]
    fn a_missing_can_interface_is_named() {
        let p = tmp(
            "iface",
            &format!(
                "[model]\nurdf = \"{}\"\n[can]\ninterface = \"nosuchcan7\"\n",
                moca_config::default_urdf_path().display()
            ),
        );
        let r = check(&p, CheckOptions { interfaces: true });
        assert!(
            r.problems
                .iter()
                .any(|p| p.contains(":4:") && p.contains("no network interface 'nosuchcan7'")),
            "{:?}",
            r.problems
        );
    }
}
