//! The base's CAN bus faults classified (issue 15): which error frames only count and which stop
//! the robot, and the interface itself going down or away.
//!
//! SocketCAN reports the controller's problems as error frames (`CAN_ERR_FLAG`, the class in the
//! identifier's bits, details in the data bytes: linux/can/error.h). A real bus sees some of them
//! in normal life: one EMI burst is a few protocol errors and the controller's error counters
//! passing the warning (96) or error-passive (128) level, after which CAN's own retransmission
//! delivers the frames. Those are counted and reported ([`BusMonitor::level`], `warnings`),
//! never a stop: the drives' heartbeats and the master's own watch (the consumer, the drives'
//! 0x1016) catch a bus that really stops carrying frames. A stop is what the controller cannot
//! recover from by itself or what loses frames: bus-off (it stopped sending: until the driver's
//! `restart-ms` restarts it), a receive or transmit overflow (frames lost), a transceiver fault,
//! a transmit timeout, and a controller problem the driver does not specify.
//!
//! Pure logic; no allocation, no panic.

use core::fmt;

/// Error class bits of an error frame's identifier (linux/can/error.h).
pub mod class {
    /// TX timeout (by the netdevice driver).
    pub const TX_TIMEOUT: u32 = 0x0000_0001;
    /// Lost arbitration (data\[0\]: the bit).
    pub const LOSTARB: u32 = 0x0000_0002;
    /// Controller problems (data\[1\]: [`super::crtl`]).
    pub const CRTL: u32 = 0x0000_0004;
    /// Protocol violations (data\[2\]: type, data\[3\]: location).
    pub const PROT: u32 = 0x0000_0008;
    /// Transceiver status (data\[4\]).
    pub const TRX: u32 = 0x0000_0010;
    /// No acknowledge on transmission.
    pub const ACK: u32 = 0x0000_0020;
    /// Bus off.
    pub const BUSOFF: u32 = 0x0000_0040;
    /// Bus error (may flood).
    pub const BUSERROR: u32 = 0x0000_0080;
    /// The controller restarted (after bus-off).
    pub const RESTARTED: u32 = 0x0000_0100;
    /// TX / RX error counters in data\[6\] / data\[7\].
    pub const CNT: u32 = 0x0000_0200;
}

/// Controller problem details, data\[1\] of a [`class::CRTL`] error frame (linux/can/error.h).
pub mod crtl {
    /// Unspecified.
    pub const UNSPEC: u8 = 0x00;
    /// RX buffer overflow.
    pub const RX_OVERFLOW: u8 = 0x01;
    /// TX buffer overflow.
    pub const TX_OVERFLOW: u8 = 0x02;
    /// Reached the warning level for RX errors.
    pub const RX_WARNING: u8 = 0x04;
    /// Reached the warning level for TX errors.
    pub const TX_WARNING: u8 = 0x08;
    /// Reached the error-passive status for RX.
    pub const RX_PASSIVE: u8 = 0x10;
    /// Reached the error-passive status for TX.
    pub const TX_PASSIVE: u8 = 0x20;
    /// Recovered to the error-active state.
    pub const ACTIVE: u8 = 0x40;
}

/// One error frame: the class bits (the identifier without the flags) and its data.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ErrorFrame {
    pub class: u32,
    pub data: [u8; 8],
}

/// The controller's error state as the error frames tell it (ISO 11898-1's fault confinement).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BusLevel {
    /// Error active: normal.
    #[default]
    Active,
    /// An error counter passed the warning level (96).
    Warning,
    /// An error counter passed 127: the controller sends passive error flags.
    Passive,
    /// Bus-off: the controller does not take part in the bus until restarted.
    BusOff,
}

/// A CAN interface name (at most IFNAMSIZ - 1 = 15 bytes), kept without allocation.
#[derive(Clone, Copy, PartialEq, Eq, Default)]
pub struct IfaceName {
    bytes: [u8; 15],
    len: u8,
}

impl IfaceName {
    /// `name`, cut to 15 bytes (at a character boundary).
    pub fn new(name: &str) -> Self {
        let mut len = name.len().min(15);
        while !name.is_char_boundary(len) {
            len -= 1;
        }
        let mut bytes = [0u8; 15];
        bytes[..len].copy_from_slice(&name.as_bytes()[..len]);
        IfaceName {
            bytes,
            len: len as u8,
        }
    }
    /// The name.
    pub fn as_str(&self) -> &str {
        core::str::from_utf8(&self.bytes[..self.len as usize]).unwrap_or("?")
    }
}

impl fmt::Debug for IfaceName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:?}", self.as_str())
    }
}

impl fmt::Display for IfaceName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A bus fault: a stop cause.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CanFault {
    /// The controller went bus-off.
    BusOff,
    /// The controller lost frames (receive or transmit buffer overflow; data\[1\] of the frame).
    Overflow { detail: u8 },
    /// A controller problem the driver does not specify.
    Controller { detail: u8 },
    /// The transceiver reports a fault (data\[4\]: which wire, open or short).
    Transceiver { detail: u8 },
    /// The driver timed out a transmission.
    TxTimeout,
    /// The interface is down (`ip link set ... down`, the adapter reset): nothing is sent.
    InterfaceDown { iface: IfaceName },
    /// The interface is gone (a USB adapter unplugged, the device removed).
    InterfaceGone { iface: IfaceName },
}

impl fmt::Display for CanFault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CanFault::BusOff => write!(
                f,
                "CAN bus-off: the controller stopped sending; check termination, bit rate and wiring (with `restart-ms 100` the driver restarts it)"
            ),
            CanFault::Overflow { detail } => write!(
                f,
                "CAN controller lost frames (overflow, detail 0x{detail:02X}): the loop or the driver fell behind"
            ),
            CanFault::Controller { detail } => write!(
                f,
                "CAN controller problem (detail 0x{detail:02X}): check the adapter and its driver (dmesg)"
            ),
            CanFault::Transceiver { detail } => write!(
                f,
                "CAN transceiver fault (detail 0x{detail:02X}): CAN_H / CAN_L open or shorted; check the cable"
            ),
            CanFault::TxTimeout => write!(
                f,
                "CAN transmit timeout: the controller cannot send; check the adapter and the bus"
            ),
            CanFault::InterfaceDown { iface } => write!(
                f,
                "CAN interface {iface} is down: the drives hear nothing; `ip link set {iface} up`, then resume"
            ),
            CanFault::InterfaceGone { iface } => write!(
                f,
                "CAN interface {iface} is gone (adapter unplugged or removed): restart moca once it is back"
            ),
        }
    }
}

/// What one error frame means.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Classified {
    /// Counted and reported, not a stop.
    Counted,
    /// A stop cause.
    Fault(CanFault),
}

/// Classify one error frame (see the module documentation for why).
pub fn classify(f: &ErrorFrame) -> Classified {
    let c = f.class;
    if c & class::BUSOFF != 0 {
        return Classified::Fault(CanFault::BusOff);
    }
    if c & class::TRX != 0 && f.data[4] != 0 {
        return Classified::Fault(CanFault::Transceiver { detail: f.data[4] });
    }
    if c & class::TX_TIMEOUT != 0 {
        return Classified::Fault(CanFault::TxTimeout);
    }
    if c & class::CRTL != 0 {
        let d = f.data[1];
        if d & (crtl::RX_OVERFLOW | crtl::TX_OVERFLOW) != 0 {
            return Classified::Fault(CanFault::Overflow { detail: d });
        }
        if d == crtl::UNSPEC {
            return Classified::Fault(CanFault::Controller { detail: d });
        }
    }
    Classified::Counted
}

/// The bus's error state and counters from the error frames (for MOCA_STATUS and the log).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BusMonitor {
    /// Every error frame.
    pub error_frames: u64,
    /// Error frames counted without a stop (warning / passive level, protocol errors, lost
    /// arbitration, no acknowledge, restarts).
    pub warnings: u64,
    /// Error frames that were a stop cause.
    pub faults: u64,
    /// The controller's error state.
    pub level: BusLevel,
    /// The controller's TX / RX error counters, when a frame carried them.
    pub tx_errors: u8,
    pub rx_errors: u8,
}

impl BusMonitor {
    /// One error frame: counted, the level updated; `Some` when it is a stop cause.
    pub fn on_error_frame(&mut self, f: &ErrorFrame) -> Option<CanFault> {
        self.error_frames = self.error_frames.saturating_add(1);
        if f.class & class::CNT != 0 {
            self.tx_errors = f.data[6];
            self.rx_errors = f.data[7];
        }
        if f.class & class::CRTL != 0 {
            let d = f.data[1];
            if d & (crtl::RX_PASSIVE | crtl::TX_PASSIVE) != 0 {
                self.level = BusLevel::Passive;
            } else if d & (crtl::RX_WARNING | crtl::TX_WARNING) != 0 {
                self.level = BusLevel::Warning;
            } else if d & crtl::ACTIVE != 0 {
                self.level = BusLevel::Active;
            }
        }
        if f.class & class::RESTARTED != 0 {
            self.level = BusLevel::Active;
        }
        match classify(f) {
            Classified::Counted => {
                self.warnings = self.warnings.saturating_add(1);
                None
            }
            Classified::Fault(k) => {
                if k == CanFault::BusOff {
                    self.level = BusLevel::BusOff;
                }
                self.faults = self.faults.saturating_add(1);
                Some(k)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(class: u32, d1: u8) -> ErrorFrame {
        let mut data = [0u8; 8];
        data[1] = d1;
        ErrorFrame { class, data }
    }

    #[test]
    fn warning_and_passive_levels_count_without_a_stop() {
        let mut m = BusMonitor::default();
        assert_eq!(
            m.on_error_frame(&frame(class::CRTL, crtl::RX_WARNING)),
            None
        );
        assert_eq!(m.level, BusLevel::Warning);
        assert_eq!(
            m.on_error_frame(&frame(class::CRTL, crtl::TX_PASSIVE)),
            None
        );
        assert_eq!(m.level, BusLevel::Passive);
        assert_eq!(
            m.on_error_frame(&frame(class::PROT | class::BUSERROR, 0)),
            None
        );
        assert_eq!(m.on_error_frame(&frame(class::LOSTARB, 0)), None);
        assert_eq!(m.on_error_frame(&frame(class::ACK, 0)), None);
        assert_eq!(m.on_error_frame(&frame(class::CRTL, crtl::ACTIVE)), None);
        assert_eq!(m.level, BusLevel::Active);
        assert_eq!((m.error_frames, m.warnings, m.faults), (6, 6, 0));
    }

    #[test]
    fn bus_off_overflow_transceiver_and_unspecified_controller_problems_are_faults() {
        let mut m = BusMonitor::default();
        assert_eq!(
            m.on_error_frame(&frame(class::BUSOFF, 0)),
            Some(CanFault::BusOff)
        );
        assert_eq!(m.level, BusLevel::BusOff);
        // The driver's restart (restart-ms) brings it back to error active.
        assert_eq!(m.on_error_frame(&frame(class::RESTARTED, 0)), None);
        assert_eq!(m.level, BusLevel::Active);
        assert_eq!(
            m.on_error_frame(&frame(class::CRTL, crtl::RX_OVERFLOW)),
            Some(CanFault::Overflow { detail: 1 })
        );
        assert_eq!(
            m.on_error_frame(&frame(class::CRTL, crtl::UNSPEC)),
            Some(CanFault::Controller { detail: 0 })
        );
        let mut trx = frame(class::TRX, 0);
        trx.data[4] = 0x04; // CAN_ERR_TRX_CANH_SHORT_TO_BAT
        assert_eq!(
            m.on_error_frame(&trx),
            Some(CanFault::Transceiver { detail: 4 })
        );
        assert_eq!(
            m.on_error_frame(&frame(class::TX_TIMEOUT, 0)),
            Some(CanFault::TxTimeout)
        );
        assert_eq!((m.error_frames, m.warnings, m.faults), (6, 1, 5));
    }

    #[test]
    fn error_counters_are_kept() {
        let mut m = BusMonitor::default();
        let mut f = frame(class::CRTL | class::CNT, crtl::TX_WARNING);
        f.data[6] = 97;
        f.data[7] = 3;
        assert_eq!(m.on_error_frame(&f), None);
        assert_eq!(
            (m.tx_errors, m.rx_errors, m.level),
            (97, 3, BusLevel::Warning)
        );
    }

    #[test]
    fn interface_names_are_kept_and_cut() {
        assert_eq!(IfaceName::new("can0").as_str(), "can0");
        assert_eq!(
            IfaceName::new("a-very-long-interface").as_str(),
            "a-very-long-int"
        );
        let down = CanFault::InterfaceDown {
            iface: IfaceName::new("vcan0"),
        };
        let mut s = heapless::String::<200>::new();
        core::fmt::write(&mut s, format_args!("{down}")).unwrap();
        assert!(s.contains("CAN interface vcan0 is down"), "{s}");
    }
}
