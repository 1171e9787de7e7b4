//! One source of truth for the LCM channels (issue 12): the channel names and the telemetry
//! rate that `protocol/lcm/README.md` and the `.lcm` comments give are the bridge's defaults
//! (`[lcm.channels]`, `logging.telemetry_divider`). A user who follows the documentation
//! commands the robot.
use std::path::Path;

use moca_config::ChannelsSection;

fn repo() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

fn read(rel: &str) -> String {
    std::fs::read_to_string(repo().join(rel)).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

/// The channel a `.lcm` file's comment names: "(channel NAME)", across comment lines.
fn lcm_comment_channel(rel: &str) -> Option<String> {
    let text: String = read(rel)
        .lines()
        .map(|l| l.trim().trim_start_matches("//").trim())
        .collect::<Vec<_>>()
        .join(" ");
    let i = text.find("(channel ")? + "(channel ".len();
    let rest = &text[i..];
    let end = rest.find(|c: char| !(c.is_ascii_uppercase() || c == '_'))?;
    Some(rest[..end].to_string())
}

/// The README table's rows: (channel, type, rate); a "A / B" row gives two channels.
fn readme_rows() -> Vec<(String, String, String)> {
    let mut out = vec![];
    for line in read("protocol/lcm/README.md").lines() {
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        if cells.len() < 5 || !cells[1].starts_with('`') {
            continue;
        }
        let names: Vec<&str> = cells[1]
            .split('/')
            .map(|c| c.trim().trim_matches('`'))
            .collect();
        let types: Vec<&str> = cells[2]
            .split('/')
            .map(|c| c.trim().trim_matches('`'))
            .collect();
        for (k, n) in names.iter().enumerate() {
            let t = types.get(k).or(types.first()).copied().unwrap_or("");
            out.push((n.to_string(), t.to_string(), cells[3].to_string()));
        }
    }
    out
}

#[test]
fn the_documentation_names_the_channels_the_bridge_uses() {
    let ch = ChannelsSection::default();
    // type -> the bridge's channel for it
    let expected = [
        (
            "drake.lcmt_panda_status",
            ch.panda_status.as_str(),
            "drake/lcmt_panda_status.lcm",
        ),
        (
            "drake.lcmt_panda_command",
            &ch.panda_command,
            "drake/lcmt_panda_command.lcm",
        ),
        (
            "moca.wholebody_status",
            &ch.moca_status,
            "moca/wholebody_status.lcm",
        ),
        ("moca.event", &ch.moca_event, "moca/event.lcm"),
        (
            "moca.mode_command",
            &ch.moca_mode_cmd,
            "moca/mode_command.lcm",
        ),
        (
            "moca.ee_target_command",
            &ch.moca_target_cmd,
            "moca/ee_target_command.lcm",
        ),
        (
            "moca.gripper_command",
            &ch.moca_gripper_cmd,
            "moca/gripper_command.lcm",
        ),
        ("moca.stop_command", &ch.moca_stop, "moca/stop_command.lcm"),
        (
            "moca.resume_command",
            &ch.moca_resume,
            "moca/resume_command.lcm",
        ),
    ];
    let rows = readme_rows();
    for (ty, channel, file) in expected {
        let row = rows.iter().find(|r| r.1 == ty);
        let row = row.unwrap_or_else(|| panic!("protocol/lcm/README.md has no row for {ty}"));
        assert_eq!(
            row.0, channel,
            "README: {ty} on {} but the bridge uses {channel}",
            row.0
        );
        let rel = format!("protocol/lcm/{file}");
        let text = read(&rel);
        match lcm_comment_channel(&rel) {
            Some(c) => assert_eq!(
                c, channel,
                "{rel}: its comment names {c}, the bridge uses {channel}"
            ),
            // The drake types name their channel in the first comment line.
            None => assert!(
                text.contains(channel),
                "{rel} does not name its channel {channel}"
            ),
        }
    }
    // Every documented channel is one the bridge or the sim uses.
    let all: Vec<&str> = ch.all().iter().map(|(_, c)| *c).collect();
    for (name, _, _) in &rows {
        assert!(
            all.contains(&name.as_str()) || name == "MOCA_SIM_TRUTH",
            "README documents {name}, which nothing uses"
        );
    }
}

#[test]
fn the_documented_telemetry_rate_is_the_default() {
    let divider = moca_config::Config::default().logging.telemetry_divider;
    let hz = 1000 / divider;
    let rows = readme_rows();
    let row = rows
        .iter()
        .find(|r| r.1 == "moca.wholebody_status")
        .expect("MOCA_STATUS row");
    assert!(
        row.2.starts_with(&format!("{hz} Hz")),
        "README says MOCA_STATUS runs at '{}', the default divider {divider} gives {hz} Hz",
        row.2
    );
    assert!(
        row.2.contains(&format!("{divider} by default")),
        "README: '{}' should give the default divider {divider}",
        row.2
    );
    let lcm = read("protocol/lcm/moca/wholebody_status.lcm");
    assert!(
        lcm.contains(&format!("({hz} Hz")) && !lcm.contains("1 kHz"),
        "wholebody_status.lcm's comment gives another rate than {hz} Hz"
    );
}
