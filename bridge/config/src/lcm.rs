//! `[lcm]`: the LCM link to the arm and to the operator (provider URL and channel names).

use serde::Deserialize;

use crate::Errors;

/// `[lcm.channels]`.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ChannelsSection {
    /// The Panda driver's status (in).
    pub panda_status: String,
    /// Torque commands to the Panda driver (out).
    pub panda_command: String,
    /// moca's telemetry (out).
    pub moca_status: String,
    /// moca's events (out).
    pub moca_event: String,
    /// Mode commands (in).
    pub moca_mode_cmd: String,
    /// End-effector target commands (in).
    pub moca_target_cmd: String,
    /// Gripper commands (in; moca's own to the gripper go out on it too).
    pub moca_gripper_cmd: String,
    /// Stop requests (in).
    pub moca_stop: String,
    /// Resume requests (in).
    pub moca_resume: String,
}

impl Default for ChannelsSection {
    fn default() -> Self {
        ChannelsSection {
            panda_status: "PANDA_STATUS".into(),
            panda_command: "PANDA_COMMAND".into(),
            moca_status: "MOCA_STATUS".into(),
            moca_event: "MOCA_EVENT".into(),
            moca_mode_cmd: "MOCA_MODE_CMD".into(),
            moca_target_cmd: "MOCA_TARGET_CMD".into(),
            moca_gripper_cmd: "MOCA_GRIPPER_CMD".into(),
            moca_stop: "MOCA_STOP".into(),
            moca_resume: "MOCA_RESUME".into(),
        }
    }
}

impl ChannelsSection {
    /// (field name, channel) for every channel.
    pub fn all(&self) -> [(&'static str, &str); 9] {
        [
            ("panda_status", &self.panda_status),
            ("panda_command", &self.panda_command),
            ("moca_status", &self.moca_status),
            ("moca_event", &self.moca_event),
            ("moca_mode_cmd", &self.moca_mode_cmd),
            ("moca_target_cmd", &self.moca_target_cmd),
            ("moca_gripper_cmd", &self.moca_gripper_cmd),
            ("moca_stop", &self.moca_stop),
            ("moca_resume", &self.moca_resume),
        ]
    }
}

/// `[lcm.commands]`: the gate every operator command passes (`moca_core::gate`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CommandsSection {
    /// A command whose utime is further than this from this PC's clock is refused (ms): a
    /// replayed log, a delayed message, a sender whose clock is not synchronised.
    pub window_ms: f64,
    /// Commands per second each channel may send, sustained; excess is dropped and counted.
    pub rate_hz: f64,
    /// ... and at once above that rate.
    pub burst: u32,
    /// A live end-effector target must lie in this box around the base (its frame: x
    /// forward, y left, z up from the floor; m) ...
    pub workspace_min: [f64; 3],
    /// ... (the upper corner) ...
    pub workspace_max: [f64; 3],
    /// ... and within this step of the current target (m).
    pub max_step_m: f64,
}

impl Default for CommandsSection {
    fn default() -> Self {
        let g = moca_core::gate::GateConfig::default();
        let t = moca_core::command::TargetBounds::default();
        CommandsSection {
            window_ms: g.window_us as f64 / 1e3,
            rate_hz: g.rate_hz,
            burst: g.burst as u32,
            workspace_min: t.box_min,
            workspace_max: t.box_max,
            max_step_m: t.max_step_m,
        }
    }
}

impl CommandsSection {
    /// The target bounds in the core's types.
    pub fn targets(&self) -> moca_core::command::TargetBounds {
        moca_core::command::TargetBounds {
            box_min: self.workspace_min,
            box_max: self.workspace_max,
            max_step_m: self.max_step_m,
        }
    }

    /// In the core's types.
    pub fn gate(&self) -> moca_core::gate::GateConfig {
        moca_core::gate::GateConfig {
            window_us: (self.window_ms * 1e3) as i64,
            rate_hz: self.rate_hz,
            burst: self.burst as f64,
        }
    }
}

/// `[lcm]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LcmSection {
    /// The arm link's LCM provider URL (PANDA_STATUS in, PANDA_COMMAND out, towards the
    /// driver), e.g. `udpm://239.255.76.67:7667?ttl=1` on the robot's LAN.
    pub url: String,
    /// The operator interface's URL (MOCA_* commands in, MOCA_STATUS and MOCA_EVENT out).
    /// Default: this PC only (`ttl=0`); the same URL as `url` makes one instance carry both
    /// (a test bench). Reaching it from the LAN is a choice `moca check` reports.
    pub operator_url: String,
    /// `[lcm.channels]`: the channel names.
    pub channels: ChannelsSection,
    /// `[lcm.commands]`: what an operator command must pass.
    pub commands: CommandsSection,
}

impl Default for LcmSection {
    fn default() -> Self {
        LcmSection {
            url: "udpm://239.255.76.67:7667?ttl=0".into(),
            operator_url: "udpm://239.255.76.67:7667?ttl=0".into(),
            channels: ChannelsSection::default(),
            commands: CommandsSection::default(),
        }
    }
}

impl LcmSection {
    /// The checks of `[lcm]`: the URL, then every channel name (valid, each used once).
    pub(crate) fn validate(&self, e: &mut Errors) {
        if let Err(why) = check_lcm_url(&self.url) {
            e.push("lcm.url", why);
        }
        if let Err(why) = check_lcm_url(&self.operator_url) {
            e.push("lcm.operator_url", why);
        }
        e.in_range(
            "lcm.commands.window_ms",
            self.commands.window_ms,
            1.0,
            60_000.0,
        );
        e.in_range("lcm.commands.rate_hz", self.commands.rate_hz, 0.1, 10_000.0);
        if self.commands.burst == 0 {
            e.push("lcm.commands.burst", "must be >= 1");
        }
        for i in 0..3 {
            let (lo, hi) = (
                self.commands.workspace_min[i],
                self.commands.workspace_max[i],
            );
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                e.push(
                    format!("lcm.commands.workspace_min[{i}]"),
                    format!("{lo} must be finite and below workspace_max[{i}] = {hi}"),
                );
            }
        }
        e.in_range(
            "lcm.commands.max_step_m",
            self.commands.max_step_m,
            0.001,
            3.0,
        );
        let chans = self.channels.all();
        for (i, (name, ch)) in chans.iter().enumerate() {
            let path = format!("lcm.channels.{name}");
            if ch.is_empty() || ch.len() > 63 {
                e.push(
                    &path,
                    format!("must be 1 to 63 characters, got {}", ch.len()),
                );
            } else if !ch.chars().all(|c| c.is_ascii_graphic()) {
                e.push(
                    &path,
                    format!("'{ch}' must be printable ASCII without spaces"),
                );
            }
            if let Some((other, _)) = chans[..i].iter().find(|(_, o)| o == ch) {
                e.push(
                    &path,
                    format!("channel '{ch}' is already used by lcm.channels.{other}"),
                );
            }
        }
    }
}

/// Check an LCM provider URL: `udpm://ADDR:PORT[?opts]` (multicast address),
/// `memq://`, or `file://PATH[?opts]`.
pub fn check_lcm_url(url: &str) -> Result<(), String> {
    let Some((scheme, rest)) = url.split_once("://") else {
        return Err(format!(
            "'{url}' is not an LCM URL (expected udpm://ADDR:PORT?ttl=N)"
        ));
    };
    let (target, opts) = rest.split_once('?').unwrap_or((rest, ""));
    for opt in opts.split('&').filter(|o| !o.is_empty()) {
        let Some((k, v)) = opt.split_once('=') else {
            return Err(format!("option '{opt}' is not key=value"));
        };
        if k == "ttl" {
            match v.parse::<u8>() {
                Ok(_) => {}
                Err(_) => return Err(format!("ttl must be 0..=255, got '{v}'")),
            }
        }
    }
    match scheme {
        "udpm" => {
            if target.is_empty() {
                return Ok(()); // liblcm's default group and port
            }
            let addr: std::net::SocketAddrV4 = target
                .parse()
                .map_err(|_| format!("'{target}' is not IPV4:PORT (e.g. 239.255.76.67:7667)"))?;
            if !addr.ip().is_multicast() {
                return Err(format!(
                    "{} is not a multicast address (224.0.0.0/4)",
                    addr.ip()
                ));
            }
            if addr.port() == 0 {
                return Err("port must be > 0".into());
            }
            Ok(())
        }
        "memq" => Ok(()),
        "file" => {
            if target.is_empty() {
                Err("file:// needs a path".into())
            } else {
                Ok(())
            }
        }
        other => Err(format!(
            "unknown LCM provider '{other}' (expected udpm, memq or file)"
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lcm_urls() {
        assert!(check_lcm_url("udpm://239.255.76.67:7667?ttl=0").is_ok());
        assert!(check_lcm_url("memq://").is_ok());
        assert!(check_lcm_url("udpm://239.255.76.67:7667?ttl=300").is_err());
        assert!(check_lcm_url("udpm://127.0.0.1:7667").is_err());
        assert!(check_lcm_url("tcp://x").is_err());
        assert!(check_lcm_url("239.255.76.67").is_err());
    }
}
