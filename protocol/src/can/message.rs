//! Any frame on the product's bus, classified by its COB-ID into a typed [`Message`].

use super::emcy::{EmcyPacket, EmcyRepr};
use super::nmt::{HeartbeatPacket, HeartbeatRepr, NmtPacket, NmtRepr, NmtState, SyncRepr};
use super::pdo::{Rpdo1Packet, Rpdo1Repr, Tpdo1Packet, Tpdo1Repr, Tpdo2Packet, Tpdo2Repr};
use super::sdo::{SdoPacket, SdoRequest, SdoResponse};
use super::{check_max, cob, CanId, NodeId, Result};

/// Every frame the product's bus carries, parsed; anything else is [`Message::Unknown`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Message {
    Nmt(NmtRepr),
    Sync(SyncRepr),
    Emcy {
        node: NodeId,
        emcy: EmcyRepr,
    },
    Heartbeat {
        node: NodeId,
        state: NmtState,
    },
    /// Client to server (0x600 + n).
    SdoRequest {
        node: NodeId,
        sdo: SdoRequest,
    },
    /// Server to client (0x580 + n).
    SdoResponse {
        node: NodeId,
        sdo: SdoResponse,
    },
    Rpdo1 {
        node: NodeId,
        pdo: Rpdo1Repr,
    },
    Tpdo1 {
        node: NodeId,
        pdo: Tpdo1Repr,
    },
    Tpdo2 {
        node: NodeId,
        pdo: Tpdo2Repr,
    },
    /// A valid 11-bit identifier that the product does not use (TIME, other PDOs, LSS, ...);
    /// the data is kept so that the frame can be forwarded or logged. Callers count these.
    Unknown {
        id: CanId,
        len: u8,
        data: [u8; 8],
    },
}

impl Message {
    /// Classify a received data frame. `id` is the 11-bit identifier; `data` at most 8 bytes.
    /// An identifier not used by the product gives `Ok(Message::Unknown)`; a used identifier
    /// with a malformed payload gives the payload's typed error.
    pub fn classify(id: u16, data: &[u8]) -> Result<Message> {
        let id = CanId::new(id)?;
        check_max(data, 8)?;
        let base = id.function_base();
        let node = NodeId::new(id.node_bits());
        let msg = match (base, node) {
            (cob::NMT, _) if id == CanId::NMT => {
                Message::Nmt(NmtRepr::parse(&NmtPacket::new_checked(data)?)?)
            }
            (cob::SYNC, _) if id == CanId::SYNC => Message::Sync(SyncRepr::parse(data)?),
            (cob::EMCY, Ok(node)) => Message::Emcy {
                node,
                emcy: EmcyRepr::parse(&EmcyPacket::new_checked(data)?)?,
            },
            (cob::HEARTBEAT, Ok(node)) => Message::Heartbeat {
                node,
                state: HeartbeatRepr::parse(&HeartbeatPacket::new_checked(data)?)?.state,
            },
            (cob::SDO_RX, Ok(node)) => Message::SdoRequest {
                node,
                sdo: SdoRequest::parse(&SdoPacket::new_checked(data)?)?,
            },
            (cob::SDO_TX, Ok(node)) => Message::SdoResponse {
                node,
                sdo: SdoResponse::parse(&SdoPacket::new_checked(data)?)?,
            },
            (cob::RPDO1, Ok(node)) => Message::Rpdo1 {
                node,
                pdo: Rpdo1Repr::parse(&Rpdo1Packet::new_checked(data)?)?,
            },
            (cob::TPDO1, Ok(node)) => Message::Tpdo1 {
                node,
                pdo: Tpdo1Repr::parse(&Tpdo1Packet::new_checked(data)?)?,
            },
            (cob::TPDO2, Ok(node)) => Message::Tpdo2 {
                node,
                pdo: Tpdo2Repr::parse(&Tpdo2Packet::new_checked(data)?)?,
            },
            _ => {
                let mut d = [0u8; 8];
                d[..data.len()].copy_from_slice(data);
                Message::Unknown {
                    id,
                    len: data.len() as u8,
                    data: d,
                }
            }
        };
        Ok(msg)
    }

    /// The COB-ID this message travels on.
    pub fn id(&self) -> CanId {
        match *self {
            Message::Nmt(_) => CanId::NMT,
            Message::Sync(_) => CanId::SYNC,
            Message::Emcy { node, .. } => CanId::for_node(cob::EMCY, node),
            Message::Heartbeat { node, .. } => CanId::for_node(cob::HEARTBEAT, node),
            Message::SdoRequest { node, .. } => CanId::for_node(cob::SDO_RX, node),
            Message::SdoResponse { node, .. } => CanId::for_node(cob::SDO_TX, node),
            Message::Rpdo1 { node, .. } => CanId::for_node(cob::RPDO1, node),
            Message::Tpdo1 { node, .. } => CanId::for_node(cob::TPDO1, node),
            Message::Tpdo2 { node, .. } => CanId::for_node(cob::TPDO2, node),
            Message::Unknown { id, .. } => id,
        }
    }

    /// The number of data bytes [`Message::emit`] writes.
    pub fn data_len(&self) -> usize {
        match self {
            Message::Nmt(r) => r.buffer_len(),
            Message::Sync(r) => r.buffer_len(),
            Message::Emcy { emcy, .. } => emcy.buffer_len(),
            Message::Heartbeat { .. } => 1,
            Message::SdoRequest { .. } | Message::SdoResponse { .. } => 8,
            Message::Rpdo1 { pdo, .. } => pdo.buffer_len(),
            Message::Tpdo1 { pdo, .. } => pdo.buffer_len(),
            Message::Tpdo2 { pdo, .. } => pdo.buffer_len(),
            Message::Unknown { len, .. } => (*len).min(8) as usize,
        }
    }

    /// Write the data bytes into `buf`, returning how many were written (at most 8).
    pub fn emit(&self, buf: &mut [u8; 8]) -> usize {
        let n = self.data_len();
        let out = &mut buf[..n];
        match self {
            Message::Nmt(r) => r.emit(&mut NmtPacket::new_unchecked(out)),
            Message::Sync(r) => r.emit(out),
            Message::Emcy { emcy, .. } => emcy.emit(&mut EmcyPacket::new_unchecked(out)),
            Message::Heartbeat { state, .. } => {
                HeartbeatRepr { state: *state }.emit(&mut HeartbeatPacket::new_unchecked(out))
            }
            Message::SdoRequest { sdo, .. } => sdo.emit(&mut SdoPacket::new_unchecked(out)),
            Message::SdoResponse { sdo, .. } => sdo.emit(&mut SdoPacket::new_unchecked(out)),
            Message::Rpdo1 { pdo, .. } => pdo.emit(&mut Rpdo1Packet::new_unchecked(out)),
            Message::Tpdo1 { pdo, .. } => pdo.emit(&mut Tpdo1Packet::new_unchecked(out)),
            Message::Tpdo2 { pdo, .. } => pdo.emit(&mut Tpdo2Packet::new_unchecked(out)),
            Message::Unknown { data, .. } => out.copy_from_slice(&data[..n]),
        }
        n
    }

    /// The node this message concerns (its producer or addressee), if it is per-node.
    pub fn node(&self) -> Option<NodeId> {
        match *self {
            Message::Emcy { node, .. }
            | Message::Heartbeat { node, .. }
            | Message::SdoRequest { node, .. }
            | Message::SdoResponse { node, .. }
            | Message::Rpdo1 { node, .. }
            | Message::Tpdo1 { node, .. }
            | Message::Tpdo2 { node, .. } => Some(node),
            Message::Nmt(r) => match r.target {
                super::nmt::NmtTarget::Node(n) => Some(n),
                super::nmt::NmtTarget::All => None,
            },
            _ => None,
        }
    }
}

/// A frame as raw identifier + data, for I/O layers that are not `embedded_can` (and for tests).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct RawFrame {
    pub id: u16,
    pub len: u8,
    pub data: [u8; 8],
}

impl RawFrame {
    /// A raw frame from an identifier and up to 8 bytes.
    pub fn new(id: u16, data: &[u8]) -> Result<RawFrame> {
        CanId::new(id)?;
        check_max(data, 8)?;
        let mut d = [0u8; 8];
        d[..data.len()].copy_from_slice(data);
        Ok(RawFrame {
            id,
            len: data.len() as u8,
            data: d,
        })
    }
    pub fn data(&self) -> &[u8] {
        &self.data[..(self.len as usize).min(8)]
    }
    pub fn classify(&self) -> Result<Message> {
        Message::classify(self.id, self.data())
    }
}

impl From<&Message> for RawFrame {
    fn from(m: &Message) -> RawFrame {
        let mut data = [0u8; 8];
        let len = m.emit(&mut data) as u8;
        RawFrame {
            id: m.id().raw(),
            len,
            data,
        }
    }
}

impl From<Message> for RawFrame {
    fn from(m: Message) -> RawFrame {
        RawFrame::from(&m)
    }
}
