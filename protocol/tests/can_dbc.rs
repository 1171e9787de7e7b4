//! The DBC file against the Rust encoder: frames encoded here are decoded by cantools (PyPI)
//! signal by signal, and cantools' encoding of the same signals must give the same bytes.
//!
//! Python: `$MOCA_PYTHON`, else the workspace's `.venv/bin/python`, else `python3`; it needs
//! `cantools` (pip install cantools). The test fails, naming the interpreter, if it is missing.

use protocol::can::emcy::{EmcyRepr, ErrorRegister};
use protocol::can::nmt::*;
use protocol::can::pdo::*;
use protocol::can::sdo::*;
use protocol::can::{Message, NodeId};
use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};

fn python() -> PathBuf {
    if let Ok(p) = std::env::var("MOCA_PYTHON") {
        return p.into();
    }
    let venv = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python");
    if venv.exists() {
        return venv;
    }
    "python3".into()
}

/// xorshift: deterministic values without a dependency.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
}

/// The DBC's message name and signals for a message: the contract, written independently of the
/// encoder (field values, not bytes).
fn expected(m: &Message) -> (String, Vec<(&'static str, i64)>) {
    let n = |node: &NodeId| node.get();
    match m {
        Message::Nmt(r) => (
            "NMT".into(),
            vec![
                ("NMT_Command", r.command.to_byte() as i64),
                ("NMT_Node", r.target.to_byte() as i64),
            ],
        ),
        Message::Sync(_) => ("SYNC".into(), vec![]),
        Message::Emcy { node, emcy } => {
            let mut v: i64 = 0;
            for (i, b) in emcy.vendor.iter().enumerate() {
                v |= (*b as i64) << (8 * i);
            }
            (
                format!("EMCY_{}", n(node)),
                vec![
                    ("ErrorCode", emcy.error_code as i64),
                    ("ErrorRegister", emcy.error_register.0 as i64),
                    ("VendorData", v),
                ],
            )
        }
        Message::Heartbeat { node, state } => (
            format!("Heartbeat_{}", n(node)),
            vec![("NMT_State", state.to_byte() as i64)],
        ),
        Message::Rpdo1 { node, pdo } => (
            format!("RPDO1_{}", n(node)),
            vec![
                ("Controlword", pdo.controlword as i64),
                ("TargetVelocity", pdo.target_velocity as i64),
            ],
        ),
        Message::Tpdo1 { node, pdo } => (
            format!("TPDO1_{}", n(node)),
            vec![
                ("Statusword", pdo.statusword as i64),
                ("VelocityActualValue", pdo.velocity_actual as i64),
            ],
        ),
        Message::Tpdo2 { node, pdo } => (
            format!("TPDO2_{}", n(node)),
            vec![("PositionActualValue", pdo.position_actual as i64)],
        ),
        Message::SdoRequest { node, sdo } => {
            let (cmd, index, sub, data) = match *sdo {
                SdoRequest::Download {
                    index,
                    subindex,
                    data,
                } => (
                    0x23 | ((4 - data.len()) << 2),
                    index,
                    subindex,
                    data.as_u32(),
                ),
                SdoRequest::Upload { index, subindex } => (0x40, index, subindex, 0),
                SdoRequest::Abort {
                    index,
                    subindex,
                    code,
                } => (0x80, index, subindex, code.code()),
            };
            (
                format!("SDO_RX_{}", n(node)),
                sdo_signals(cmd, index, sub, data),
            )
        }
        Message::SdoResponse { node, sdo } => {
            let (cmd, index, sub, data) = match *sdo {
                SdoResponse::Download { index, subindex } => (0x60, index, subindex, 0),
                SdoResponse::Upload {
                    index,
                    subindex,
                    data,
                } => (
                    0x43 | ((4 - data.len()) << 2),
                    index,
                    subindex,
                    data.as_u32(),
                ),
                SdoResponse::Abort {
                    index,
                    subindex,
                    code,
                } => (0x80, index, subindex, code.code()),
            };
            (
                format!("SDO_TX_{}", n(node)),
                sdo_signals(cmd, index, sub, data),
            )
        }
        Message::Unknown { .. } => unreachable!("not on the product bus"),
    }
}

fn sdo_signals(cmd: u8, index: u16, sub: u8, data: u32) -> Vec<(&'static str, i64)> {
    vec![
        ("SDO_Command", cmd as i64),
        ("SDO_Index", index as i64),
        ("SDO_SubIndex", sub as i64),
        ("SDO_Data", data as i64),
    ]
}

fn messages() -> Vec<Message> {
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let mut out = vec![Message::Sync(SyncRepr { counter: None })];
    let cmds = [
        NmtCommand::Start,
        NmtCommand::Stop,
        NmtCommand::EnterPreOperational,
        NmtCommand::ResetNode,
        NmtCommand::ResetCommunication,
    ];
    for c in cmds {
        out.push(Message::Nmt(NmtRepr {
            command: c,
            target: NmtTarget::All,
        }));
    }
    let states = [
        NmtState::BootUp,
        NmtState::Stopped,
        NmtState::Operational,
        NmtState::PreOperational,
    ];
    let edge32 = [0i32, 1, -1, i32::MIN, i32::MAX];
    for id in 1..=4u8 {
        let node = NodeId::new(id).unwrap();
        for c in cmds {
            out.push(Message::Nmt(NmtRepr {
                command: c,
                target: NmtTarget::Node(node),
            }));
        }
        for s in states {
            out.push(Message::Heartbeat { node, state: s });
        }
        for &e in &edge32 {
            out.push(Message::Rpdo1 {
                node,
                pdo: Rpdo1Repr {
                    controlword: e as u16,
                    target_velocity: e,
                },
            });
            out.push(Message::Tpdo1 {
                node,
                pdo: Tpdo1Repr {
                    statusword: e as u16,
                    velocity_actual: e,
                },
            });
            out.push(Message::Tpdo2 {
                node,
                pdo: Tpdo2Repr { position_actual: e },
            });
        }
        for _ in 0..50 {
            let r = rng.next();
            let s = rng.next();
            out.push(Message::Rpdo1 {
                node,
                pdo: Rpdo1Repr {
                    controlword: r as u16,
                    target_velocity: (r >> 16) as i32,
                },
            });
            out.push(Message::Tpdo1 {
                node,
                pdo: Tpdo1Repr {
                    statusword: s as u16,
                    velocity_actual: (s >> 20) as i32,
                },
            });
            out.push(Message::Tpdo2 {
                node,
                pdo: Tpdo2Repr {
                    position_actual: (r >> 32) as i32,
                },
            });
            let v = s.to_le_bytes();
            out.push(Message::Emcy {
                node,
                emcy: EmcyRepr {
                    error_code: r as u16,
                    error_register: ErrorRegister((r >> 16) as u8),
                    vendor: [v[0], v[1], v[2], v[3], v[4]],
                },
            });
            let len = 1 + (r % 4) as u8;
            let data = Expedited::new(((s >> 8) as u32).to_le_bytes(), len).unwrap();
            let (index, subindex) = ((r >> 24) as u16, (r >> 40) as u8);
            out.push(Message::SdoRequest {
                node,
                sdo: SdoRequest::Download {
                    index,
                    subindex,
                    data,
                },
            });
            out.push(Message::SdoRequest {
                node,
                sdo: SdoRequest::Upload { index, subindex },
            });
            out.push(Message::SdoRequest {
                node,
                sdo: SdoRequest::Abort {
                    index,
                    subindex,
                    code: AbortCode::from_code(s as u32),
                },
            });
            out.push(Message::SdoResponse {
                node,
                sdo: SdoResponse::Upload {
                    index,
                    subindex,
                    data,
                },
            });
            out.push(Message::SdoResponse {
                node,
                sdo: SdoResponse::Download { index, subindex },
            });
            out.push(Message::SdoResponse {
                node,
                sdo: SdoResponse::Abort {
                    index,
                    subindex,
                    code: AbortCode::Timeout,
                },
            });
        }
    }
    out
}

#[test]
fn dbc_matches_rust_encoder() {
    let dbc = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("dbc/moca_base.dbc");
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/can_dbc_check.py");
    let py = python();
    let mut child = Command::new(&py)
        .arg(&script)
        .arg(&dbc)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| {
            panic!(
                "cannot run {}: {e} (set MOCA_PYTHON to a python with cantools)",
                py.display()
            )
        });
    let msgs = messages();
    let mut input = String::new();
    for m in &msgs {
        let mut buf = [0u8; 8];
        let n = m.emit(&mut buf);
        let hex: String = buf[..n].iter().map(|b| format!("{b:02x}")).collect();
        let (name, sigs) = expected(m);
        let sigs: Vec<String> = sigs.iter().map(|(k, v)| format!("\"{k}\": {v}")).collect();
        input += &format!(
            "{{\"id\": {}, \"data\": \"{hex}\", \"name\": \"{name}\", \"signals\": {{{}}}}}\n",
            m.id().raw(),
            sigs.join(", ")
        );
    }
    // a write error (the interpreter died early) shows up below with its stderr
    let _ = child.stdin.take().unwrap().write_all(input.as_bytes());
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    println!("{stdout}");
    assert!(
        out.status.success(),
        "cantools check failed ({}):\n{stdout}\n{stderr}",
        py.display()
    );
    assert!(
        stdout.contains(&format!("dbc: {} passed, 0 failed", msgs.len())),
        "{stdout}"
    );
}

#[test]
fn dbc_lists_every_product_frame() {
    // Every identifier the product uses for nodes 1-4 appears as a BO_ line.
    let dbc = std::fs::read_to_string(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("dbc/moca_base.dbc"),
    )
    .unwrap();
    let mut ids = vec![0u32, 0x80];
    for n in 1..=4 {
        for base in [0x080, 0x180, 0x200, 0x280, 0x580, 0x600, 0x700] {
            ids.push(base + n);
        }
    }
    for id in ids {
        assert!(
            dbc.lines().any(|l| l.starts_with(&format!("BO_ {id} "))),
            "no BO_ for {id:#x}"
        );
    }
}
