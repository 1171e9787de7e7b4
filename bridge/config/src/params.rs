//! The configuration in one place that maps onto the pure layers' parameters: every
//! function that turns the file's sections into a `controller` or `moca-core` type.

use moca_core::drives::{Drives, N_DRIVES};

use crate::{Config, Diag, DriveMode, IdentityCheckMode, Level, Mode, ModesSection};

impl ModesSection {
    /// The effective parameters of `mode`: Table II with this file's overrides.
    pub fn params(&self, mode: Mode) -> controller::modes::ModeParams {
        let o = &self.overrides[mode.index()];
        let mut p = controller::modes::ModeParams::table2(mode);
        if let Some(Diag(v)) = o.s_v_task {
            p.s_v_task = v.into();
        }
        if let Some(Diag(v)) = o.s_v_null {
            p.s_v_null = v.into();
        }
        if let Some(Diag(v)) = o.s_r {
            p.s_r = v.into();
        }
        if let Some(Diag(v)) = o.k_n {
            p.k_n = v.into();
        }
        p
    }
}

/// Conversions into the controller crate's types.
impl Config {
    /// The model overrides for [`controller::model::Model::from_urdf_file`].
    pub fn model_config(&self) -> controller::model::ModelConfig {
        let m = &self.model;
        controller::model::ModelConfig {
            mount_xyz: m.mount_xyz,
            mount_rpy: m.mount_rpy,
            payload_mass: m.payload_mass,
            payload_com: m.payload_com,
            payload_inertia: m.payload_inertia,
            tcp_offset: m.tcp_offset,
            tcp_link: m.tcp_link.as_deref().map(controller::model::name),
        }
    }

    /// Load the URDF with this configuration's overrides.
    pub fn load_model(&self) -> Result<controller::model::Model, controller::model::ModelError> {
        controller::model::Model::from_urdf_file(&self.model.urdf, &self.model_config())
    }

    /// The effective parameters of `mode` in the controller's types.
    pub fn mode_params(&self, mode: Mode) -> controller::modes::ModeParams {
        self.modes.params(mode)
    }

    /// The whole mode table in the controller's types.
    pub fn mode_table(&self) -> controller::modes::ModeTable {
        let mut t = controller::modes::ModeTable::default();
        for m in Mode::ALL {
            *t.get_mut(m) = self.mode_params(m);
        }
        t
    }

    /// Stiffness K = blockdiag(K_tra, K_rot) (Table III).
    pub fn stiffness(&self) -> nalgebra::Matrix6<f64> {
        controller::impedance::stiffness(
            &self.impedance.k_tra.0.into(),
            &self.impedance.k_rot.0.into(),
        )
    }

    /// M_v of the base admittance (Table III).
    pub fn m_v(&self) -> nalgebra::Vector3<f64> {
        self.base_admittance.m_v.into()
    }

    /// The gains of tau0 in the controller's types.
    pub fn nullspace_config(&self) -> controller::nullspace::NullspaceConfig {
        let n = &self.nullspace;
        controller::nullspace::NullspaceConfig {
            manipulability_gain: n.manipulability_gain,
            joint_limit_gain: n.joint_limit_gain,
            step: n.gradient_step,
            pinv_damping: n.pinv_damping,
            joint_damping: n.joint_damping.0.into(),
        }
    }

    /// Arm output limits in the controller's types.
    pub fn arm_limits(&self) -> controller::limits::ArmLimits {
        controller::limits::ArmLimits {
            tau_max: self.limits.arm.tau_max.into(),
            tau_rate_max: self.limits.arm.tau_rate_max,
        }
    }

    /// Base output limits in the controller's types.
    pub fn base_limits(&self) -> controller::limits::BaseLimits {
        let b = &self.limits.base;
        controller::limits::BaseLimits {
            v_max: b.max_velocity,
            w_max: b.max_angular_velocity,
            a_max: b.max_acceleration,
            alpha_max: b.max_angular_acceleration,
        }
    }
}

impl Config {
    /// The CANopen master's configuration for the drives (in
    /// [`Wheel::ALL`](moca_core::drives::Wheel::ALL) order). Call on a validated
    /// configuration: node-ids are in 1..=127.
    pub fn master_config(
        &self,
    ) -> Result<moca_core::canopen_master::MasterConfig<N_DRIVES>, protocol::can::Error> {
        use protocol::can::NodeId;
        let ids = self.base.node_ids.as_array();
        let mut nodes = [NodeId::new(1)?; N_DRIVES];
        for (n, &id) in nodes.iter_mut().zip(ids.iter()) {
            *n = NodeId::new(id)?;
        }
        let mut m = moca_core::canopen_master::MasterConfig::new(nodes);
        m.heartbeat_producer_ms = self.can.heartbeat_producer_ms;
        m.heartbeat_consumer_ms = self.watchdog.heartbeat_consumer_ms;
        m.sdo_timeout_ms = self.can.sdo_timeout_ms;
        m.sdo_retries = self.can.sdo_retries;
        m.boot_timeout_ms = self.can.boot_timeout_ms;
        m.mode_of_operation = match self.can.mode_of_operation {
            DriveMode::CyclicSynchronousVelocity => protocol::can::od::MODE_CYCLIC_SYNC_VELOCITY,
            DriveMode::ProfileVelocity => protocol::can::od::MODE_PROFILE_VELOCITY,
        };
        m.configure_pdo_mapping = self.can.configure_pdo_mapping;
        m.master_heartbeat_ms = self.watchdog.master_heartbeat_ms;
        m.master_consumer_ms = self.watchdog.master_consumer_ms;
        m.profile_acceleration = self.can.profile_acceleration;
        m.profile_deceleration = self.can.profile_deceleration;
        // the base cycle: every base_divider-th tick of 1 kHz
        m.cycle_period_us = self.can.base_divider.saturating_mul(1000);
        use moca_core::canopen_master::{Identity, IdentityCheck};
        m.identity_check = match self.base.identity_check {
            IdentityCheckMode::Off => IdentityCheck::Off,
            IdentityCheckMode::Warn => IdentityCheck::Warn,
            IdentityCheckMode::Strict => IdentityCheck::Strict,
        };
        m.identity = self.base.identity.per_wheel().map(|f| Identity {
            device_type: f.device_type,
            vendor_id: f.vendor_id,
            product_code: f.product_code,
            revision: f.revision,
            serial_number: f.serial_number,
        });
        m.fault_reset_retry_ms = self.can.fault_reset_retry_ms;
        m.fault_reset_retry_max_ms = self.can.fault_reset_retry_max_ms;
        m.error_history_len = self.can.error_history_len;
        Ok(m)
    }
}

impl Config {
    /// The drives of `[base.node_ids]`.
    pub fn drives(&self) -> Drives {
        self.base.node_ids.0
    }

    /// The drive units of `[base]`.
    pub fn unit_params(&self) -> moca_core::units::UnitParams {
        let b = &self.base;
        moca_core::units::UnitParams {
            gear_ratio: b.gear_ratio,
            encoder_counts_per_rev: b.encoder_counts_per_rev,
            velocity_unit: b.velocity_unit,
            wheel_direction: b.wheel_direction,
        }
    }

    /// The watchdogs of `[watchdog]` and the e-stop level of `[safety]`.
    pub fn safety_params(&self) -> moca_core::safety::SafetyConfig {
        use embedded_hal::digital::PinState;
        moca_core::safety::SafetyConfig {
            status_timeout_us: (self.watchdog.status_timeout_ms * 1000.0) as u64,
            heartbeat_timeout_us: self.watchdog.heartbeat_consumer_ms as u64 * 1000,
            estop_active: match &self.safety.estop {
                Some(l) if l.active == Level::High => PinState::High,
                _ => PinState::Low,
            },
        }
    }

    /// The tick's own parameters (everything but the controller's).
    pub fn core_params(&self) -> moca_core::tick::CoreParams {
        moca_core::tick::CoreParams {
            base_divider: self.can.base_divider,
            drives: self.drives(),
            safety: self.safety_params(),
            stop: self.stop.gains(),
            resume_ramp_s: self.stop.resume_ramp_s,
            joint_limit_guard_rad: self.stop.joint_limit_guard_rad,
            targets: self.lcm.commands.targets(),
        }
    }

    /// The controller's configuration, starting in `initial_mode`.
    pub fn controller_config(
        &self,
        initial_mode: Mode,
    ) -> controller::controller::ControllerConfig {
        use controller::base::{AdmittanceConfig, MecanumGeometry};
        use controller::controller::ControllerConfig;
        use controller::wbc::SingularityConfig;
        ControllerConfig {
            modes: self.mode_table(),
            k_tra: self.impedance.k_tra.0.into(),
            k_rot: self.impedance.k_rot.0.into(),
            xi: nalgebra::Vector6::repeat(self.impedance.damping_ratio),
            admittance: AdmittanceConfig {
                m_v: self.base_admittance.m_v.into(),
                d_v: self.base_admittance.d_v.into(),
            },
            base_limits: self.base_limits(),
            arm_limits: self.arm_limits(),
            nullspace: self.nullspace_config(),
            singularity: SingularityConfig {
                threshold: self.wbc.singularity_threshold,
                max_damping: self.wbc.singularity_max_damping,
            },
            mecanum: MecanumGeometry {
                wheel_radius: self.base.wheel_radius,
                lx: self.base.lx,
                ly: self.base.ly,
            },
            external_wrench_gain: self.base_admittance.external_wrench_gain,
            external_wrench_damping: self.base_admittance.external_wrench_damping,
            coriolis_compensation: self.wbc.coriolis_compensation,
            initial_mode,
            sigmoid_steepness: self.wbc.sigmoid_steepness,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::load::tests_parse as parse;
    use crate::AdmittanceSection;

    #[test]
    fn mode_override_keeps_the_other_table_values() {
        let c = parse("[modes.manipulation]\nk_n = [1,2,3,4,5,6,7,8,9,10]\n").unwrap();
        let p = c.modes.params(Mode::Manipulation);
        assert_eq!(p.k_n[9], 10.0);
        assert_eq!(p.s_v_task.as_slice(), &[1000.0; 3]);
    }

    #[test]
    fn defaults_agree_with_the_controller() {
        let c = Config::default();
        for m in Mode::ALL {
            assert_eq!(
                c.mode_params(m),
                controller::modes::ModeParams::table2(m),
                "{m}"
            );
            assert_eq!(m, m);
        }
        assert_eq!(
            c.nullspace_config(),
            controller::nullspace::NullspaceConfig::default()
        );
        assert_eq!(c.arm_limits(), controller::limits::ArmLimits::default());
        assert_eq!(c.stiffness(), controller::impedance::default_stiffness());
        assert_eq!(c.model_config(), controller::model::ModelConfig::default());
        let cc = c.controller_config(Mode::Mlm);
        let want = controller::controller::ControllerConfig {
            initial_mode: controller::modes::Mode::Mlm,
            base_limits: cc.base_limits,
            ..Default::default()
        };
        assert_eq!(cc, want);
        assert!(cc.validate().is_ok());
        let model = c.load_model().expect("the shipped URDF loads");
        assert_eq!(model.tcp_link.as_str(), controller::model::DEFAULT_TCP_LINK);
    }

    #[test]
    fn master_config_follows_the_file() {
        let c = parse(
            "[can]\nheartbeat_producer_ms = 25\nmode_of_operation = \"profile_velocity\"\n\
             [watchdog]\nheartbeat_consumer_ms = 80\n[base.node_ids]\nfront_left = 11\n\
             front_right = 12\nrear_left = 13\nrear_right = 14\n",
        )
        .unwrap();
        let m = c.master_config().unwrap();
        assert_eq!(m.nodes.map(|n| n.get()), [11, 12, 13, 14]);
        assert_eq!((m.heartbeat_producer_ms, m.heartbeat_consumer_ms), (25, 80));
        assert_eq!(
            m.mode_of_operation,
            protocol::can::od::MODE_PROFILE_VELOCITY
        );
        let c = parse(
            "[can]\nbase_divider = 4\nprofile_acceleration = 1000\nprofile_deceleration = 2000\n",
        )
        .unwrap();
        let m = c.master_config().unwrap();
        assert_eq!(
            (
                m.profile_acceleration,
                m.profile_deceleration,
                m.cycle_period_us
            ),
            (1000, 2000, 4000)
        );
        assert!(parse("[can]\nprofile_deceleration = 0\n").is_err());
        let d = Config::default().master_config().unwrap();
        assert_eq!(d.cycle_period_us, 10_000);
        assert_eq!(
            d.mode_of_operation,
            protocol::can::od::MODE_CYCLIC_SYNC_VELOCITY
        );
    }

    #[test]
    fn identity_check_follows_the_file_per_wheel_over_all() {
        use moca_core::canopen_master::IdentityCheck;
        let c = parse(
            "[base]\nidentity_check = \"strict\"\n[base.identity]\nvendor_id = 0x0000029C\n\
             product_code = 7\n[base.identity.rear_left]\nserial_number = 1003\nproduct_code = 8\n",
        )
        .unwrap();
        let m = c.master_config().unwrap();
        assert_eq!(m.identity_check, IdentityCheck::Strict);
        assert_eq!(m.identity[0].vendor_id, Some(0x29C));
        assert_eq!(m.identity[0].product_code, Some(7));
        assert_eq!(m.identity[0].serial_number, None);
        assert_eq!(m.identity[2].product_code, Some(8));
        assert_eq!(m.identity[2].serial_number, Some(1003));
        assert_eq!(m.identity[2].vendor_id, Some(0x29C));
        // the default keeps the existing files working: read and reported, nothing expected
        let d = Config::default().master_config().unwrap();
        assert_eq!(d.identity_check, IdentityCheck::Warn);
        assert!(d.identity.iter().all(|i| *i == Default::default()));
    }

    /// The file's default for the external wrench gain is the controller's (the paper's
    /// behaviour: tau_v_ext of eq. 2 drives the base), so a file that leaves it out behaves as
    /// the controller documents.
    #[test]
    fn external_wrench_gain_default_is_the_controllers() {
        let want = controller::controller::ControllerConfig::default().external_wrench_gain;
        assert_eq!(AdmittanceSection::default().external_wrench_gain, want);
        let c = parse("[base_admittance]\nm_v = [40.0, 40.0, 8.0]\n").unwrap();
        assert_eq!(c.base_admittance.external_wrench_gain, want);
        assert_eq!(c.controller_config(Mode::Clm).external_wrench_gain, want);
        assert_eq!(want, 1.0);
    }
}
