//! HIL smoke test: raw SocketCAN on the runner's vcan interface.
//!
//! Runs only under `tests/hil/hil-run`, which sets `MOCA_HIL=1` and `HIL_IFACE`
//! (default `vcan0`). Without `MOCA_HIL=1` every test here returns early and
//! says so on stderr (written to the file descriptor directly, so libtest's
//! output capture does not hide it). With `MOCA_HIL=1` a missing interface
//! is a failure: the runner promised one.
//!
//! Inside user-mode-linux, run the prebuilt binary (see tests/hil/README.md):
//! `scripts/test-all hil` does that for every `tests/tests/hil_*.rs`.

use std::time::Duration;

use socketcan::{
    CanFilter, CanFrame, CanSocket, EmbeddedFrame, ExtendedId, Frame, Id, Socket, SocketOptions,
    StandardId,
};

/// How long a receive may take before the test calls the frame lost. Generous:
/// inside UML the guest can stall for ~0.1 s on a busy host.
const RX_TIMEOUT: Duration = Duration::from_secs(2);

use moca_tests::hil_iface;

fn open(iface: &str) -> CanSocket {
    let s = CanSocket::open(iface).unwrap_or_else(|e| panic!("open CAN socket on {iface}: {e}"));
    s.set_read_timeout(RX_TIMEOUT).expect("set read timeout");
    s
}

fn data_frame(id: impl Into<Id>, data: &[u8]) -> CanFrame {
    CanFrame::new(id, data).expect("valid test frame")
}

/// Mask for an exact match on id, frame format (EFF) and RTR.
const EXACT: u32 = socketcan::frame::CAN_EFF_MASK
    | socketcan::frame::CAN_EFF_FLAG
    | socketcan::frame::CAN_RTR_FLAG;

/// Kernel filter that passes exactly these frames' ids. The tests of this
/// file may run in parallel on the same bus: each uses its own ids and only
/// listens to them.
fn only(ids: &[u32]) -> Vec<CanFilter> {
    ids.iter().map(|&id| CanFilter::new(id, EXACT)).collect()
}

#[test]
fn frames_cross_the_bus_unchanged() {
    let Some(iface) = hil_iface("frames_cross_the_bus_unchanged") else {
        return;
    };
    let tx = open(&iface);
    let rx = open(&iface);
    let sent = [
        data_frame(StandardId::new(0x123).unwrap(), &[0xDE, 0xAD, 0xBE, 0xEF]),
        data_frame(
            ExtendedId::new(0x1ABC_DEF0).unwrap(),
            &[0, 1, 2, 3, 4, 5, 6, 7],
        ),
        data_frame(StandardId::new(0x124).unwrap(), &[]), // no data, like a SYNC
    ];
    let ids: Vec<u32> = sent.iter().map(|f| f.id_word()).collect();
    rx.set_filters(&only(&ids)).expect("set filter");
    for f in &sent {
        tx.write_frame(f).expect("write frame");
    }
    for want in &sent {
        let got = rx.read_frame().expect("frame lost (read timed out)");
        assert_eq!(got.id_word(), want.id_word(), "id (with EFF flag)");
        assert_eq!(got.data(), want.data(), "payload of {:#x}", want.raw_id());
    }
}

#[test]
fn kernel_filter_passes_only_the_chosen_id() {
    let Some(iface) = hil_iface("kernel_filter_passes_only_the_chosen_id") else {
        return;
    };
    let tx = open(&iface);
    let rx = open(&iface);
    // Standard id 0x181 exactly: not 0x182, not the extended id 0x181.
    rx.set_filters(&only(&[0x181])).expect("set filter");
    tx.write_frame(&data_frame(StandardId::new(0x182).unwrap(), &[1]))
        .unwrap();
    tx.write_frame(&data_frame(ExtendedId::new(0x181).unwrap(), &[2]))
        .unwrap();
    tx.write_frame(&data_frame(StandardId::new(0x181).unwrap(), &[3]))
        .unwrap();
    let got = rx.read_frame().expect("the 0x181 frame was filtered out");
    assert_eq!(
        got.data(),
        &[3],
        "first frame through the filter must be 0x181 std"
    );
    // Nothing else may follow.
    rx.set_read_timeout(Duration::from_millis(200)).unwrap();
    if let Ok(extra) = rx.read_frame() {
        panic!(
            "filter let through {:#x} {:?}",
            extra.raw_id(),
            extra.data()
        );
    }
}

#[test]
fn sender_does_not_receive_its_own_frames_by_default() {
    let Some(iface) = hil_iface("sender_does_not_receive_its_own_frames_by_default") else {
        return;
    };
    let tx = open(&iface);
    let rx = open(&iface);
    tx.set_filters(&only(&[0x701])).unwrap();
    rx.set_filters(&only(&[0x701])).unwrap();
    tx.set_read_timeout(Duration::from_millis(200)).unwrap();
    tx.write_frame(&data_frame(StandardId::new(0x701).unwrap(), &[0x05]))
        .unwrap();
    // The other socket gets it (local loopback is on by default) ...
    let got = rx.read_frame().expect("frame lost");
    assert_eq!(got.data(), &[0x05]);
    // ... the sending socket does not (CAN_RAW_RECV_OWN_MSGS is off).
    assert!(
        tx.read_frame().is_err(),
        "sender received its own frame: the bridge would see its own commands"
    );
}
