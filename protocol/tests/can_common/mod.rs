//! proptest strategies for every CAN Repr (shared by the CAN test files).
#![allow(dead_code)]

use proptest::prelude::*;
use protocol::can::emcy::{EmcyRepr, ErrorRegister};
use protocol::can::nmt::{NmtCommand, NmtRepr, NmtState, NmtTarget, SyncRepr};
use protocol::can::pdo::{Rpdo1Repr, Tpdo1Repr, Tpdo2Repr};
use protocol::can::sdo::{AbortCode, Expedited, SdoRequest, SdoResponse};
use protocol::can::{CanId, Message, NodeId};

pub fn node() -> impl Strategy<Value = NodeId> {
    (1u8..=127).prop_map(|n| NodeId::new(n).unwrap())
}

pub fn nmt() -> impl Strategy<Value = NmtRepr> {
    let cmd = prop_oneof![
        Just(NmtCommand::Start),
        Just(NmtCommand::Stop),
        Just(NmtCommand::EnterPreOperational),
        Just(NmtCommand::ResetNode),
        Just(NmtCommand::ResetCommunication)
    ];
    let target = prop_oneof![Just(NmtTarget::All), node().prop_map(NmtTarget::Node)];
    (cmd, target).prop_map(|(command, target)| NmtRepr { command, target })
}

pub fn nmt_state() -> impl Strategy<Value = NmtState> {
    prop_oneof![
        Just(NmtState::BootUp),
        Just(NmtState::Stopped),
        Just(NmtState::Operational),
        Just(NmtState::PreOperational)
    ]
}

pub fn sync() -> impl Strategy<Value = SyncRepr> {
    proptest::option::of(any::<u8>()).prop_map(|counter| SyncRepr { counter })
}

pub fn emcy() -> impl Strategy<Value = EmcyRepr> {
    (any::<u16>(), any::<u8>(), any::<[u8; 5]>()).prop_map(|(error_code, r, vendor)| EmcyRepr {
        error_code,
        error_register: ErrorRegister(r),
        vendor,
    })
}

pub fn expedited() -> impl Strategy<Value = Expedited> {
    (any::<[u8; 4]>(), 1u8..=4).prop_map(|(b, n)| Expedited::new(b, n).unwrap())
}

pub fn abort_code() -> impl Strategy<Value = AbortCode> {
    prop_oneof![
        proptest::sample::select(AbortCode::ALL.to_vec()),
        any::<u32>().prop_map(AbortCode::from_code)
    ]
}

pub fn sdo_request() -> impl Strategy<Value = SdoRequest> {
    prop_oneof![
        (any::<u16>(), any::<u8>(), expedited()).prop_map(|(index, subindex, data)| {
            SdoRequest::Download {
                index,
                subindex,
                data,
            }
        }),
        (any::<u16>(), any::<u8>())
            .prop_map(|(index, subindex)| SdoRequest::Upload { index, subindex }),
        (any::<u16>(), any::<u8>(), abort_code()).prop_map(|(index, subindex, code)| {
            SdoRequest::Abort {
                index,
                subindex,
                code,
            }
        }),
    ]
}

pub fn sdo_response() -> impl Strategy<Value = SdoResponse> {
    prop_oneof![
        (any::<u16>(), any::<u8>())
            .prop_map(|(index, subindex)| SdoResponse::Download { index, subindex }),
        (any::<u16>(), any::<u8>(), expedited()).prop_map(|(index, subindex, data)| {
            SdoResponse::Upload {
                index,
                subindex,
                data,
            }
        }),
        (any::<u16>(), any::<u8>(), abort_code()).prop_map(|(index, subindex, code)| {
            SdoResponse::Abort {
                index,
                subindex,
                code,
            }
        }),
    ]
}

/// Identifiers the product does not use: TIME, TPDO3/4, RPDO2-4, LSS, NMT/SYNC neighbours...
pub fn unknown_id() -> impl Strategy<Value = CanId> {
    (0u16..=0x7FF)
        .prop_filter("not a product id", |&id| {
            let base = id & 0x780;
            let node = id & 0x7F;
            let used = matches!(base, 0x080 | 0x180 | 0x200 | 0x280 | 0x580 | 0x600 | 0x700);
            !(id == 0 || id == 0x080 || (used && node != 0))
        })
        .prop_map(|id| CanId::new(id).unwrap())
}

pub fn message() -> impl Strategy<Value = Message> {
    prop_oneof![
        nmt().prop_map(Message::Nmt),
        sync().prop_map(Message::Sync),
        (node(), emcy()).prop_map(|(node, emcy)| Message::Emcy { node, emcy }),
        (node(), nmt_state()).prop_map(|(node, state)| Message::Heartbeat { node, state }),
        (node(), sdo_request()).prop_map(|(node, sdo)| Message::SdoRequest { node, sdo }),
        (node(), sdo_response()).prop_map(|(node, sdo)| Message::SdoResponse { node, sdo }),
        (node(), any::<u16>(), any::<i32>()).prop_map(|(node, controlword, target_velocity)| {
            Message::Rpdo1 {
                node,
                pdo: Rpdo1Repr {
                    controlword,
                    target_velocity,
                },
            }
        }),
        (node(), any::<u16>(), any::<i32>()).prop_map(|(node, statusword, velocity_actual)| {
            Message::Tpdo1 {
                node,
                pdo: Tpdo1Repr {
                    statusword,
                    velocity_actual,
                },
            }
        }),
        (node(), any::<i32>()).prop_map(|(node, position_actual)| Message::Tpdo2 {
            node,
            pdo: Tpdo2Repr { position_actual }
        }),
        (unknown_id(), proptest::collection::vec(any::<u8>(), 0..=8)).prop_map(|(id, d)| {
            let mut data = [0u8; 8];
            data[..d.len()].copy_from_slice(&d);
            Message::Unknown {
                id,
                len: d.len() as u8,
                data,
            }
        }),
    ]
}
