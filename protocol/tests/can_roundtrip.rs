//! Round trips for every CAN Repr (Repr -> bytes -> Repr), through `Message` and through an
//! `embedded_can::Frame`, plus byte vectors written by hand from CiA 301 / 402.

mod can_common;

use can_common::*;
use embedded_can::{ExtendedId, Frame, Id, StandardId};
use proptest::prelude::*;
use protocol::can::emcy::{EmcyPacket, EmcyRepr};
use protocol::can::message::RawFrame;
use protocol::can::nmt::*;
use protocol::can::pdo::*;
use protocol::can::sdo::*;
use protocol::can::{from_frame, to_frame, CanId, Error, Message, NodeId};

/// A minimal `embedded_can::Frame`, as a microcontroller HAL would provide.
#[derive(Debug, Clone, PartialEq)]
struct TestFrame {
    id: Id,
    remote: bool,
    dlc: usize,
    data: [u8; 8],
}

impl Frame for TestFrame {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        if data.len() > 8 {
            return None;
        }
        let mut d = [0; 8];
        d[..data.len()].copy_from_slice(data);
        Some(TestFrame {
            id: id.into(),
            remote: false,
            dlc: data.len(),
            data: d,
        })
    }
    fn new_remote(id: impl Into<Id>, dlc: usize) -> Option<Self> {
        (dlc <= 8).then(|| TestFrame {
            id: id.into(),
            remote: true,
            dlc,
            data: [0; 8],
        })
    }
    fn is_extended(&self) -> bool {
        matches!(self.id, Id::Extended(_))
    }
    fn is_remote_frame(&self) -> bool {
        self.remote
    }
    fn id(&self) -> Id {
        self.id
    }
    fn dlc(&self) -> usize {
        self.dlc
    }
    fn data(&self) -> &[u8] {
        if self.remote {
            &[]
        } else {
            &self.data[..self.dlc]
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(4096))]

    #[test]
    fn message_round_trip(m in message()) {
        let mut buf = [0u8; 8];
        let n = m.emit(&mut buf);
        prop_assert_eq!(n, m.data_len());
        let back = Message::classify(m.id().raw(), &buf[..n]).unwrap();
        prop_assert_eq!(back, m);
    }

    #[test]
    fn frame_round_trip(m in message()) {
        let f: TestFrame = to_frame(&m).unwrap();
        prop_assert!(!f.is_extended());
        prop_assert_eq!(from_frame(&f).unwrap(), m);
        let raw = RawFrame::from(&m);
        prop_assert_eq!(raw.classify().unwrap(), m);
    }

    #[test]
    fn nmt_round_trip(r in nmt()) {
        let mut b = [0u8; 2];
        r.emit(&mut NmtPacket::new_unchecked(&mut b[..]));
        prop_assert_eq!(NmtRepr::parse(&NmtPacket::new_checked(&b[..]).unwrap()).unwrap(), r);
    }

    #[test]
    fn heartbeat_round_trip(s in nmt_state()) {
        let mut b = [0u8; 1];
        HeartbeatRepr { state: s }.emit(&mut HeartbeatPacket::new_unchecked(&mut b[..]));
        prop_assert_eq!(HeartbeatRepr::parse(&HeartbeatPacket::new_checked(&b[..]).unwrap()).unwrap().state, s);
    }

    #[test]
    fn sync_round_trip(r in sync()) {
        let mut b = [0u8; 1];
        r.emit(&mut b);
        prop_assert_eq!(SyncRepr::parse(&b[..r.buffer_len()]).unwrap(), r);
    }

    #[test]
    fn emcy_round_trip(r in emcy()) {
        let mut b = [0u8; 8];
        r.emit(&mut EmcyPacket::new_unchecked(&mut b[..]));
        let p = EmcyPacket::new_checked(&b[..]).unwrap();
        prop_assert_eq!(p.error_code(), r.error_code);
        prop_assert_eq!(EmcyRepr::parse(&p).unwrap(), r);
        prop_assert!(!r.text().is_empty());
    }

    #[test]
    fn sdo_request_round_trip(r in sdo_request()) {
        let mut b = [0u8; 8];
        r.emit(&mut SdoPacket::new_unchecked(&mut b[..]));
        prop_assert_eq!(SdoRequest::parse(&SdoPacket::new_checked(&b[..]).unwrap()).unwrap(), r);
    }

    #[test]
    fn sdo_response_round_trip(r in sdo_response()) {
        let mut b = [0u8; 8];
        r.emit(&mut SdoPacket::new_unchecked(&mut b[..]));
        prop_assert_eq!(SdoResponse::parse(&SdoPacket::new_checked(&b[..]).unwrap()).unwrap(), r);
    }

    #[test]
    fn pdo_round_trip(cw in any::<u16>(), v in any::<i32>(), p in any::<i32>()) {
        let mut b6 = [0u8; 6];
        let r = Rpdo1Repr { controlword: cw, target_velocity: v };
        r.emit(&mut Rpdo1Packet::new_unchecked(&mut b6[..]));
        prop_assert_eq!(Rpdo1Repr::parse(&Rpdo1Packet::new_checked(&b6[..]).unwrap()).unwrap(), r);
        let t = Tpdo1Repr { statusword: cw, velocity_actual: v };
        t.emit(&mut Tpdo1Packet::new_unchecked(&mut b6[..]));
        prop_assert_eq!(Tpdo1Repr::parse(&Tpdo1Packet::new_checked(&b6[..]).unwrap()).unwrap(), t);
        let mut b4 = [0u8; 4];
        let t2 = Tpdo2Repr { position_actual: p };
        t2.emit(&mut Tpdo2Packet::new_unchecked(&mut b4[..]));
        prop_assert_eq!(b4, p.to_le_bytes());
        prop_assert_eq!(Tpdo2Repr::parse(&Tpdo2Packet::new_checked(&b4[..]).unwrap()).unwrap(), t2);
    }

    #[test]
    fn expedited_sign_extension(v in any::<i16>(), w in any::<i8>()) {
        prop_assert_eq!(Expedited::from_i16(v).as_i32(), v as i32);
        prop_assert_eq!(Expedited::from_i8(w).as_i32(), w as i32);
        prop_assert_eq!(Expedited::from_u16(v as u16).as_u32(), v as u16 as u32);
    }
}

fn node(n: u8) -> NodeId {
    NodeId::new(n).unwrap()
}

fn bytes(m: &Message) -> (u16, Vec<u8>) {
    let mut b = [0u8; 8];
    let n = m.emit(&mut b);
    (m.id().raw(), b[..n].to_vec())
}

#[test]
fn hand_written_vectors() {
    // NMT start node 3: 000#0103
    let m = Message::Nmt(NmtRepr {
        command: NmtCommand::Start,
        target: NmtTarget::Node(node(3)),
    });
    assert_eq!(bytes(&m), (0x000, vec![0x01, 0x03]));
    // reset communication, all nodes: 000#8200
    let m = Message::Nmt(NmtRepr {
        command: NmtCommand::ResetCommunication,
        target: NmtTarget::All,
    });
    assert_eq!(bytes(&m), (0x000, vec![0x82, 0x00]));
    // SYNC: 080#
    assert_eq!(
        bytes(&Message::Sync(SyncRepr { counter: None })),
        (0x080, vec![])
    );
    // boot-up of node 2: 702#00; operational heartbeat of node 4: 704#05
    assert_eq!(
        bytes(&Message::Heartbeat {
            node: node(2),
            state: NmtState::BootUp
        }),
        (0x702, vec![0])
    );
    assert_eq!(
        bytes(&Message::Heartbeat {
            node: node(4),
            state: NmtState::Operational
        }),
        (0x704, vec![5])
    );
    // write 0x6060:00 = 3 (i8) to node 1: 601#2F60600003000000
    let m = Message::SdoRequest {
        node: node(1),
        sdo: SdoRequest::Download {
            index: 0x6060,
            subindex: 0,
            data: Expedited::from_i8(3),
        },
    };
    assert_eq!(
        bytes(&m),
        (0x601, vec![0x2F, 0x60, 0x60, 0x00, 0x03, 0, 0, 0])
    );
    // write 0x1017:00 = 100 ms (u16): 601#2B17100064000000
    let m = Message::SdoRequest {
        node: node(1),
        sdo: SdoRequest::Download {
            index: 0x1017,
            subindex: 0,
            data: Expedited::from_u16(100),
        },
    };
    assert_eq!(
        bytes(&m),
        (0x601, vec![0x2B, 0x17, 0x10, 0x00, 0x64, 0, 0, 0])
    );
    // write 0x1600:01 = 0x60400010 (u32): 601#2300160110004060
    let m = Message::SdoRequest {
        node: node(1),
        sdo: SdoRequest::Download {
            index: 0x1600,
            subindex: 1,
            data: Expedited::from_u32(0x6040_0010),
        },
    };
    assert_eq!(
        bytes(&m),
        (0x601, vec![0x23, 0x00, 0x16, 0x01, 0x10, 0x00, 0x40, 0x60])
    );
    // read 0x6041:00: 601#4041600000000000 ; answer 0x0237: 581#4B41600037020000
    let m = Message::SdoRequest {
        node: node(1),
        sdo: SdoRequest::Upload {
            index: 0x6041,
            subindex: 0,
        },
    };
    assert_eq!(bytes(&m), (0x601, vec![0x40, 0x41, 0x60, 0, 0, 0, 0, 0]));
    let m = Message::SdoResponse {
        node: node(1),
        sdo: SdoResponse::Upload {
            index: 0x6041,
            subindex: 0,
            data: Expedited::from_u16(0x0237),
        },
    };
    assert_eq!(
        bytes(&m),
        (0x581, vec![0x4B, 0x41, 0x60, 0x00, 0x37, 0x02, 0, 0])
    );
    // download response: 581#6017100000000000
    let m = Message::SdoResponse {
        node: node(1),
        sdo: SdoResponse::Download {
            index: 0x1017,
            subindex: 0,
        },
    };
    assert_eq!(bytes(&m), (0x581, vec![0x60, 0x17, 0x10, 0, 0, 0, 0, 0]));
    // abort "object does not exist": 581#8000200000000206
    let m = Message::SdoResponse {
        node: node(1),
        sdo: SdoResponse::Abort {
            index: 0x2000,
            subindex: 0,
            code: AbortCode::NoObject,
        },
    };
    assert_eq!(
        bytes(&m),
        (0x581, vec![0x80, 0x00, 0x20, 0x00, 0x00, 0x00, 0x02, 0x06])
    );
    // RPDO1 node 1: controlword 0x000F, target velocity -1000: 201#0F0018FCFFFF
    let m = Message::Rpdo1 {
        node: node(1),
        pdo: Rpdo1Repr {
            controlword: 0x000F,
            target_velocity: -1000,
        },
    };
    assert_eq!(bytes(&m), (0x201, vec![0x0F, 0x00, 0x18, 0xFC, 0xFF, 0xFF]));
    // TPDO2 node 2, position 0x12345678: 282#78563412
    let m = Message::Tpdo2 {
        node: node(2),
        pdo: Tpdo2Repr {
            position_actual: 0x1234_5678,
        },
    };
    assert_eq!(bytes(&m), (0x282, vec![0x78, 0x56, 0x34, 0x12]));
    // EMCY node 3, 0x2310 over-current, register 0x03: 083#1023030000000000
    let m = Message::Emcy {
        node: node(3),
        emcy: EmcyRepr {
            error_code: 0x2310,
            error_register: protocol::can::emcy::ErrorRegister(0x03),
            vendor: [0; 5],
        },
    };
    assert_eq!(bytes(&m), (0x083, vec![0x10, 0x23, 0x03, 0, 0, 0, 0, 0]));
    match m {
        Message::Emcy { emcy, .. } => {
            assert_eq!(emcy.text(), "continuous over-current (motor side)")
        }
        _ => unreachable!(),
    }
}

#[test]
fn classify_edges() {
    // An expedited upload response without size indication carries 4 bytes.
    let r = Message::classify(0x581, &[0x42, 0x64, 0x60, 0x00, 1, 2, 3, 4]).unwrap();
    match r {
        Message::SdoResponse {
            sdo:
                SdoResponse::Upload {
                    index: 0x6064,
                    subindex: 0,
                    data,
                },
            ..
        } => {
            assert_eq!(data.as_bytes(), &[1, 2, 3, 4])
        }
        other => panic!("{other:?}"),
    }
    // Segmented download initiate (e = 0) is refused with its own error.
    assert_eq!(
        Message::classify(0x601, &[0x21, 0, 0x10, 0, 8, 0, 0, 0]),
        Err(Error::SdoSegmented(0x21))
    );
    // Block upload (ccs = 5) is unsupported.
    assert_eq!(
        Message::classify(0x601, &[0xA0, 0, 0x10, 0, 0, 0, 0, 0]),
        Err(Error::UnsupportedSdoCommand(0xA0))
    );
    // Unknown ids are data, not errors.
    assert!(matches!(
        Message::classify(0x100, &[1, 2]),
        Ok(Message::Unknown { .. })
    ));
    assert!(matches!(
        Message::classify(0x381, &[1, 2]),
        Ok(Message::Unknown { .. })
    ));
    assert!(matches!(
        Message::classify(0x7E5, &[]),
        Ok(Message::Unknown { .. })
    ));
    // Wrong lengths are typed.
    assert_eq!(
        Message::classify(0x201, &[0; 5]),
        Err(Error::Truncated { need: 6, got: 5 })
    );
    assert_eq!(
        Message::classify(0x701, &[0x05, 0]),
        Err(Error::TooLong { max: 1, got: 2 })
    );
    assert_eq!(
        Message::classify(0x701, &[0x06]),
        Err(Error::UnknownNmtState(0x06))
    );
    assert_eq!(
        Message::classify(0x000, &[0x03, 0]),
        Err(Error::UnknownNmtCommand(0x03))
    );
    assert_eq!(
        Message::classify(0x000, &[0x01, 128]),
        Err(Error::InvalidNodeId(128))
    );
    assert_eq!(
        Message::classify(0x800, &[]),
        Err(Error::IdOutOfRange(0x800))
    );
    assert_eq!(
        Message::classify(0x080, &[1, 2]),
        Err(Error::TooLong { max: 1, got: 2 })
    );
    // Remote and extended frames.
    let f = TestFrame::new_remote(StandardId::new(0x701).unwrap(), 1).unwrap();
    assert_eq!(from_frame(&f), Err(Error::RemoteFrame(0x701)));
    let f = TestFrame::new(ExtendedId::new(0x1234).unwrap(), &[]).unwrap();
    assert_eq!(from_frame(&f), Err(Error::ExtendedId(0x1234)));
    assert_eq!(CanId::new(0x7FF).unwrap().raw(), 0x7FF);
    assert!(NodeId::new(0).is_err() && NodeId::new(128).is_err() && NodeId::new(127).is_ok());
}

#[test]
fn abort_code_table_is_consistent() {
    for &c in AbortCode::ALL {
        assert_eq!(AbortCode::from_code(c.code()), c);
        assert!(!c.text().is_empty());
    }
    assert_eq!(
        AbortCode::from_code(0x0602_0000).text(),
        "object does not exist in the object dictionary"
    );
    assert_eq!(
        AbortCode::from_code(0x1234_5678),
        AbortCode::Other(0x1234_5678)
    );
}
