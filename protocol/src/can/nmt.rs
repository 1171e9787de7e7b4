//! Network management (CiA 301): the NMT command (COB-ID 0x000), SYNC (0x080) and the heartbeat
//! (0x700 + node-id) carrying the producer's NMT state.

use super::{check_max, packet_view, Error, NodeId, Result};

/// An NMT command specifier (byte 0 of an NMT frame).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NmtCommand {
    /// 0x01: enter operational.
    Start,
    /// 0x02: enter stopped.
    Stop,
    /// 0x80: enter pre-operational.
    EnterPreOperational,
    /// 0x81: reset the application (and communication).
    ResetNode,
    /// 0x82: reset communication.
    ResetCommunication,
}

impl NmtCommand {
    pub const fn to_byte(self) -> u8 {
        match self {
            NmtCommand::Start => 0x01,
            NmtCommand::Stop => 0x02,
            NmtCommand::EnterPreOperational => 0x80,
            NmtCommand::ResetNode => 0x81,
            NmtCommand::ResetCommunication => 0x82,
        }
    }
    pub const fn from_byte(b: u8) -> Result<NmtCommand> {
        match b {
            0x01 => Ok(NmtCommand::Start),
            0x02 => Ok(NmtCommand::Stop),
            0x80 => Ok(NmtCommand::EnterPreOperational),
            0x81 => Ok(NmtCommand::ResetNode),
            0x82 => Ok(NmtCommand::ResetCommunication),
            _ => Err(Error::UnknownNmtCommand(b)),
        }
    }
}

/// The target of an NMT command: one node, or all (node-id byte 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NmtTarget {
    All,
    Node(NodeId),
}

impl NmtTarget {
    pub const fn to_byte(self) -> u8 {
        match self {
            NmtTarget::All => 0,
            NmtTarget::Node(n) => n.get(),
        }
    }
    pub fn from_byte(b: u8) -> Result<NmtTarget> {
        if b == 0 {
            Ok(NmtTarget::All)
        } else {
            NodeId::new(b).map(NmtTarget::Node)
        }
    }
    /// Whether a node with this id is addressed.
    pub fn addresses(self, node: NodeId) -> bool {
        match self {
            NmtTarget::All => true,
            NmtTarget::Node(n) => n == node,
        }
    }
}

packet_view!(
    /// Zero-copy view of an NMT command frame's two data bytes.
    NmtPacket,
    2
);

impl<T: AsRef<[u8]>> NmtPacket<T> {
    pub fn command(&self) -> u8 {
        self.u8_at(0)
    }
    pub fn node(&self) -> u8 {
        self.u8_at(1)
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> NmtPacket<T> {
    pub fn set_command(&mut self, c: u8) {
        self.set_u8_at(0, c);
    }
    pub fn set_node(&mut self, n: u8) {
        self.set_u8_at(1, n);
    }
}

/// An NMT command, parsed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct NmtRepr {
    pub command: NmtCommand,
    pub target: NmtTarget,
}

impl NmtRepr {
    pub fn parse<T: AsRef<[u8]>>(p: &NmtPacket<T>) -> Result<NmtRepr> {
        p.check_len()?;
        Ok(NmtRepr {
            command: NmtCommand::from_byte(p.command())?,
            target: NmtTarget::from_byte(p.node())?,
        })
    }
    pub const fn buffer_len(&self) -> usize {
        2
    }
    /// Write into a packet of at least 2 bytes (panics on a shorter buffer, like smoltcp's emit).
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, p: &mut NmtPacket<T>) {
        p.set_command(self.command.to_byte());
        p.set_node(self.target.to_byte());
    }
}

/// SYNC: no data, or one byte of counter (CiA 301 synchronous counter overflow value > 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SyncRepr {
    pub counter: Option<u8>,
}

impl SyncRepr {
    pub fn parse(data: &[u8]) -> Result<SyncRepr> {
        check_max(data, 1)?;
        Ok(SyncRepr {
            counter: data.first().copied(),
        })
    }
    pub const fn buffer_len(&self) -> usize {
        match self.counter {
            None => 0,
            Some(_) => 1,
        }
    }
    pub fn emit(&self, buf: &mut [u8]) {
        if let Some(c) = self.counter {
            buf[0] = c;
        }
    }
}

/// The NMT state a node reports in its heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NmtState {
    /// 0x00: the boot-up message (sent once on entering pre-operational after initialisation).
    BootUp,
    /// 0x04
    Stopped,
    /// 0x05
    Operational,
    /// 0x7F
    PreOperational,
}

impl NmtState {
    pub const fn to_byte(self) -> u8 {
        match self {
            NmtState::BootUp => 0x00,
            NmtState::Stopped => 0x04,
            NmtState::Operational => 0x05,
            NmtState::PreOperational => 0x7F,
        }
    }
    /// Bit 7 is the node-guarding toggle bit; heartbeats have it 0, so it is not masked here.
    pub const fn from_byte(b: u8) -> Result<NmtState> {
        match b {
            0x00 => Ok(NmtState::BootUp),
            0x04 => Ok(NmtState::Stopped),
            0x05 => Ok(NmtState::Operational),
            0x7F => Ok(NmtState::PreOperational),
            _ => Err(Error::UnknownNmtState(b)),
        }
    }
}

packet_view!(
    /// Zero-copy view of a heartbeat frame's one data byte.
    HeartbeatPacket,
    1
);

impl<T: AsRef<[u8]>> HeartbeatPacket<T> {
    pub fn state(&self) -> u8 {
        self.u8_at(0)
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> HeartbeatPacket<T> {
    pub fn set_state(&mut self, s: u8) {
        self.set_u8_at(0, s);
    }
}

/// A heartbeat, parsed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct HeartbeatRepr {
    pub state: NmtState,
}

impl HeartbeatRepr {
    pub fn parse<T: AsRef<[u8]>>(p: &HeartbeatPacket<T>) -> Result<HeartbeatRepr> {
        p.check_len()?;
        Ok(HeartbeatRepr {
            state: NmtState::from_byte(p.state())?,
        })
    }
    pub const fn buffer_len(&self) -> usize {
        1
    }
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, p: &mut HeartbeatPacket<T>) {
        p.set_state(self.state.to_byte());
    }
}
