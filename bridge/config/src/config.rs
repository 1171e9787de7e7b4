//! [`Config`], the whole file: its sections, and [`Config::validate`], which runs the
//! checks of every section in turn and those that relate two sections.

use serde::Deserialize;

use crate::{
    AdmittanceSection, BaseSection, CanSection, Errors, FieldError, ImpedanceSection, LcmSection,
    LimitsSection, LoggingSection, MissionSection, ModelSection, ModesSection, NullspaceSection,
    RealtimeSection, SafetySection, StopSection, WatchdogSection, WbcSection,
};

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// `[model]`: the robot description.
    pub model: ModelSection,
    /// `[modes]`: the mode table (Table II).
    pub modes: ModesSection,
    /// `[impedance]`: the Cartesian impedance (Table III).
    pub impedance: ImpedanceSection,
    /// `[nullspace]`: the secondary tasks (eqs. 32-34).
    pub nullspace: NullspaceSection,
    /// `[wbc]`: numerical options of the whole-body controller.
    pub wbc: WbcSection,
    /// `[base_admittance]`: the base's admittance (eq. 2).
    pub base_admittance: AdmittanceSection,
    /// `[limits]`: limits on the arm's and the base's commands.
    pub limits: LimitsSection,
    /// `[base]`: geometry and drive units of the mecanum base.
    pub base: BaseSection,
    /// `[can]`: the CAN bus to the drives.
    pub can: CanSection,
    /// `[lcm]`: the LCM link.
    pub lcm: LcmSection,
    /// `[watchdog]`: the arm-status and drive-heartbeat watchdogs.
    pub watchdog: WatchdogSection,
    /// `[mission]`: the mission file.
    pub mission: MissionSection,
    /// `[logging]`: log level, log file and telemetry rate.
    pub logging: LoggingSection,
    /// `[realtime]`: options for the control thread.
    pub realtime: RealtimeSection,
    /// `[safety]`: the e-stop input and the enable output.
    pub safety: SafetySection,
    /// `[stop]`: the arm's controlled stop.
    pub stop: StopSection,
}

impl Config {
    /// Every value error in this configuration (empty when it is valid).
    /// Pure: looks at no file and no interface (`moca check` does that).
    pub fn validate(&self) -> Vec<FieldError> {
        let mut e = Errors::default();
        self.model.validate(&mut e);
        self.modes.validate(&mut e);
        self.impedance.validate(&mut e);
        self.nullspace.validate(&mut e);
        self.wbc.validate(&mut e);
        self.base_admittance.validate(&mut e);
        self.limits.validate(&mut e);
        self.base.validate(&mut e);
        self.can.validate(&mut e);
        self.lcm.validate(&mut e);
        self.watchdog.validate(&mut e);
        self.validate_across(&mut e);
        self.mission.validate(&mut e);
        self.safety.validate(&mut e);
        self.realtime.validate(&mut e);
        self.stop.validate(&mut e);
        e.0
    }

    /// The checks that relate two sections: the drives' heartbeat (`[can]`) against its
    /// consumer time (`[watchdog]`).
    fn validate_across(&self, e: &mut Errors) {
        let (producer, consumer) = (
            self.can.heartbeat_producer_ms,
            self.watchdog.heartbeat_consumer_ms,
        );
        if consumer <= producer {
            e.push(
                "watchdog.heartbeat_consumer_ms",
                format!(
                    "must be longer than can.heartbeat_producer_ms ({producer} ms), \
                     got {consumer} ms"
                ),
            );
        }
        let (mp, mc) = (
            self.watchdog.master_heartbeat_ms,
            self.watchdog.master_consumer_ms,
        );
        if mp > 0 && mc < 2 * mp {
            e.push(
                "watchdog.master_consumer_ms",
                format!(
                    "must be at least twice watchdog.master_heartbeat_ms ({mp} ms), got {mc} ms: \
                     one late heartbeat would quick-stop the base"
                ),
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::load::tests_parse as parse;
    use crate::Mode;

    #[test]
    fn empty_file_is_the_paper() {
        let c = parse("").unwrap();
        assert_eq!(
            c.modes.params(Mode::Locomotion).k_n.as_slice(),
            &[200.0; 10]
        );
        assert_eq!(
            c.modes.params(Mode::Manipulation).s_v_task.as_slice(),
            &[1000.0; 3]
        );
        assert_eq!(c.modes.params(Mode::Mlm).s_v_null.as_slice(), &[1.0; 3]);
        assert_eq!(c.impedance.k_tra.0, [600.0; 3]);
        assert_eq!(c.watchdog.status_timeout_ms, 10.0);
        assert_eq!(c.lcm.channels.moca_resume, "MOCA_RESUME");
    }

    #[test]
    fn all_errors_are_listed() {
        let src = "[watchdog]\nstatus_timeout_ms = 50\nheartbeat_consumer_ms = 10\n\
                   [base.node_ids]\nfront_left = 1\nfront_right = 1\nrear_left = 3\nrear_right = 200\n\
                   [lcm]\nurl = \"udpm://10.0.0.1:7667\"\n[lcm.channels]\nmoca_stop = \"PANDA_STATUS\"\n";
        let err = parse(src).unwrap_err();
        let paths: Vec<_> = err.field_errors().iter().map(|e| e.path.as_str()).collect();
        for want in [
            "watchdog.status_timeout_ms",
            "watchdog.heartbeat_consumer_ms",
            "base.node_ids.front_right",
            "base.node_ids.rear_right",
            "lcm.url",
            "lcm.channels.moca_stop",
        ] {
            assert!(paths.contains(&want), "{want} missing from {paths:?}");
        }
        assert!(
            err.field_errors().iter().all(|e| e.line_col.is_some()),
            "{err}"
        );
    }
}
