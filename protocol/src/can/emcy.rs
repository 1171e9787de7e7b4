//! Emergency object (CiA 301, COB-ID 0x080 + node-id): error code u16 LE, error register u8,
//! five manufacturer-specific bytes. Error code 0x0000 means "error reset / no error".

use super::{packet_view, Result};

packet_view!(
    /// Zero-copy view of an EMCY frame's 8 data bytes.
    EmcyPacket,
    8
);

impl<T: AsRef<[u8]>> EmcyPacket<T> {
    pub fn error_code(&self) -> u16 {
        u16::from_le_bytes(self.bytes_at(0))
    }
    pub fn error_register(&self) -> u8 {
        self.u8_at(2)
    }
    pub fn vendor(&self) -> [u8; 5] {
        self.bytes_at(3)
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> EmcyPacket<T> {
    pub fn set_error_code(&mut self, c: u16) {
        self.set_bytes_at(0, c.to_le_bytes());
    }
    pub fn set_error_register(&mut self, r: u8) {
        self.set_u8_at(2, r);
    }
    pub fn set_vendor(&mut self, v: [u8; 5]) {
        self.set_bytes_at(3, v);
    }
}

/// An EMCY message, parsed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct EmcyRepr {
    pub error_code: u16,
    pub error_register: ErrorRegister,
    pub vendor: [u8; 5],
}

impl EmcyRepr {
    pub fn parse<T: AsRef<[u8]>>(p: &EmcyPacket<T>) -> Result<EmcyRepr> {
        p.check_len()?;
        Ok(EmcyRepr {
            error_code: p.error_code(),
            error_register: ErrorRegister(p.error_register()),
            vendor: p.vendor(),
        })
    }
    pub const fn buffer_len(&self) -> usize {
        8
    }
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, p: &mut EmcyPacket<T>) {
        p.set_error_code(self.error_code);
        p.set_error_register(self.error_register.0);
        p.set_vendor(self.vendor);
    }
    /// An error reset (code 0x0000): the producer has no error any more.
    pub fn is_reset(&self) -> bool {
        self.error_code == 0
    }
    pub fn text(&self) -> &'static str {
        error_code_text(self.error_code)
    }
    /// What the master does with this EMCY: see [`EmcySeverity`] for the rule.
    pub fn severity(&self) -> EmcySeverity {
        if self.is_reset() {
            EmcySeverity::Reset
        } else if self.error_register.0 & !ErrorRegister::WARNING_BITS == 0
            && is_warning_code(self.error_code)
        {
            EmcySeverity::Warning
        } else {
            EmcySeverity::Fault
        }
    }
}

/// How an EMCY is classified, from its error code and its error register (CiA 301: the EMCY
/// carries the error register 0x1001 in byte 2; bit 0 "generic" is set on any error, bit 4
/// is "communication error (overrun, error state)").
///
/// The rule: code 0x0000 is an error reset. A warning is an EMCY whose error register has no bit
/// set other than generic (0) and communication (4) AND whose code is one of the recoverable
/// CAN-state codes of CiA 301's communication class ([`is_warning_code`]: 0x8110 CAN overrun,
/// 0x8120 error passive, 0x8140 recovered from bus-off): the drive still controls its motor, the
/// bus told it something. Everything else is a fault: any current, voltage, temperature,
/// device-profile (bit 5) or manufacturer (bit 7) bit, and every other code (0x8130 heartbeat
/// error among them: the drive reacts to it with 0x6007; 0x82xx: a PDO the drive did not
/// process).
///
/// For comparison, ros_canopen (canopen_master `EMCYHandler::handleEMCY`) ignores the code and
/// calls an EMCY an error when the register has any bit other than bit 5 (device profile)
/// set; it leaves CiA 402 errors to the statusword's fault bit. This rule is stricter for bit 5
/// and for codes, and does not stop the base for the CAN-state warnings above.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EmcySeverity {
    /// Code 0x0000: the producer's error is gone.
    Reset,
    /// Counted and reported, no stop.
    Warning,
    /// Latched: the base stops until a reset.
    Fault,
}

/// The codes an EMCY may carry and still be a warning ([`EmcySeverity`]): CAN overrun (0x8110),
/// CAN error passive (0x8120), recovered from bus-off (0x8140).
pub const fn is_warning_code(c: u16) -> bool {
    matches!(
        c,
        code::CAN_OVERRUN | code::CAN_ERROR_PASSIVE | code::CAN_BUS_OFF_RECOVERED
    )
}

/// The error register (object 0x1001), bit by bit (CiA 301).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct ErrorRegister(pub u8);

impl ErrorRegister {
    pub const GENERIC: u8 = 1 << 0;
    pub const CURRENT: u8 = 1 << 1;
    pub const VOLTAGE: u8 = 1 << 2;
    pub const TEMPERATURE: u8 = 1 << 3;
    pub const COMMUNICATION: u8 = 1 << 4;
    pub const DEVICE_PROFILE: u8 = 1 << 5;
    pub const MANUFACTURER: u8 = 1 << 7;
    /// The bits a warning EMCY may carry ([`EmcySeverity`]): generic and communication.
    pub const WARNING_BITS: u8 = Self::GENERIC | Self::COMMUNICATION;
    pub fn generic(self) -> bool {
        self.0 & Self::GENERIC != 0
    }
}

/// The pre-defined error field (CiA 301 0x1003): sub 0 the number of errors recorded (0-254;
/// writing 0 deletes them), subs 1.. the errors, newest at sub 1, each u32 with the error code
/// in the low 16 bits and manufacturer-specific information in the high 16 bits.
pub const PRE_DEFINED_ERROR_FIELD: u16 = 0x1003;

/// Common CiA 301 / CiA 402 emergency error codes.
pub mod code {
    pub const NO_ERROR: u16 = 0x0000;
    pub const GENERIC: u16 = 0x1000;
    pub const CONTINUOUS_OVER_CURRENT: u16 = 0x2310;
    pub const SHORT_CIRCUIT: u16 = 0x2320;
    pub const MAINS_OVER_VOLTAGE: u16 = 0x3110;
    pub const DC_LINK_OVER_VOLTAGE: u16 = 0x3210;
    pub const DC_LINK_UNDER_VOLTAGE: u16 = 0x3220;
    pub const DEVICE_TEMPERATURE: u16 = 0x4210;
    pub const DRIVE_TEMPERATURE: u16 = 0x4310;
    pub const MOTOR_TEMPERATURE: u16 = 0x4410;
    pub const DEVICE_HARDWARE: u16 = 0x5000;
    pub const DEVICE_SOFTWARE: u16 = 0x6000;
    pub const WATCHDOG_RESET: u16 = 0x6010;
    pub const MOTOR_BLOCKED: u16 = 0x7121;
    pub const SENSOR: u16 = 0x7300;
    pub const ENCODER: u16 = 0x7305;
    pub const CAN_OVERRUN: u16 = 0x8110;
    pub const CAN_ERROR_PASSIVE: u16 = 0x8120;
    pub const HEARTBEAT_ERROR: u16 = 0x8130;
    pub const CAN_BUS_OFF_RECOVERED: u16 = 0x8140;
    pub const PDO_LENGTH_ERROR: u16 = 0x8210;
    pub const PDO_LENGTH_EXCEEDED: u16 = 0x8220;
    pub const VELOCITY_CONTROLLER: u16 = 0x8400;
    pub const FOLLOWING_ERROR: u16 = 0x8611;
    pub const EXTERNAL: u16 = 0x9000;
    pub const DEVICE_SPECIFIC: u16 = 0xFF00;
}

/// A person-readable text for an emergency error code: the exact code where known (CiA 301 and the
/// CiA 402 drive codes), otherwise its class (the high nibble / byte), never empty.
pub fn error_code_text(c: u16) -> &'static str {
    match c {
        code::NO_ERROR => "no error (error reset)",
        code::GENERIC => "generic error",
        0x2000 => "current",
        0x2100 => "current, device input side",
        code::CONTINUOUS_OVER_CURRENT => "continuous over-current (motor side)",
        code::SHORT_CIRCUIT => "short circuit / earth leakage (motor side)",
        0x2330 => "earth leakage (motor side)",
        0x3000 => "voltage",
        code::MAINS_OVER_VOLTAGE => "mains over-voltage",
        0x3120 => "mains under-voltage",
        code::DC_LINK_OVER_VOLTAGE => "DC link over-voltage",
        code::DC_LINK_UNDER_VOLTAGE => "DC link under-voltage",
        0x4000 => "temperature",
        code::DEVICE_TEMPERATURE => "excess temperature, device",
        code::DRIVE_TEMPERATURE => "excess temperature, drive (power stage)",
        code::MOTOR_TEMPERATURE => "excess temperature, motor",
        code::DEVICE_HARDWARE => "device hardware",
        0x5530 => "data storage (non-volatile memory)",
        code::DEVICE_SOFTWARE => "device software",
        code::WATCHDOG_RESET => "software reset (watchdog)",
        0x6320 => "parameter error",
        0x7000 => "additional modules",
        0x7100 => "motor",
        code::MOTOR_BLOCKED => "motor blocked",
        code::SENSOR => "sensor",
        code::ENCODER => "incremental sensor (encoder) 1 fault",
        0x8000 => "monitoring",
        0x8100 => "communication",
        code::CAN_OVERRUN => "CAN overrun (objects lost)",
        code::CAN_ERROR_PASSIVE => "CAN in error passive mode",
        code::HEARTBEAT_ERROR => "life guard or heartbeat error",
        code::CAN_BUS_OFF_RECOVERED => "recovered from bus off",
        0x8150 => "CAN-ID collision",
        0x8200 => "protocol error",
        code::PDO_LENGTH_ERROR => "PDO not processed due to length error",
        code::PDO_LENGTH_EXCEEDED => "PDO length exceeded",
        0x8300 => "torque control",
        code::VELOCITY_CONTROLLER => "velocity speed controller",
        0x8500 => "position controller",
        0x8600 => "positioning controller",
        code::FOLLOWING_ERROR => "following error",
        0x8612 => "reference limit",
        code::EXTERNAL => "external error",
        code::DEVICE_SPECIFIC => "device specific",
        _ => match c >> 12 {
            0x1 => "generic error (class 0x1xxx)",
            0x2 => "current (class 0x2xxx)",
            0x3 => "voltage (class 0x3xxx)",
            0x4 => "temperature (class 0x4xxx)",
            0x5 => "device hardware (class 0x5xxx)",
            0x6 => "device software (class 0x6xxx)",
            0x7 => "additional modules (class 0x7xxx)",
            0x8 => "monitoring (class 0x8xxx)",
            0x9 => "external error (class 0x9xxx)",
            0xF if c >> 8 == 0xFF => "device specific (class 0xFFxx)",
            0xF => "additional functions (class 0xF0xx)",
            _ => "unassigned error code",
        },
    }
}
