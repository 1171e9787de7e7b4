//! HIL: the bridge's CAN socket counts the frames the kernel drops when its receive queue is
//! full (`SO_RXQ_OVFL`, [`BaseBus::rx_dropped`]). A flood on the runner's vcan interface while
//! the bus is not read stands for a tick that stalls under bus load: every frame sent is then
//! either read or counted as dropped, none lost silently.
//!
//! Runs only under `tests/hil/hil-run` (`MOCA_HIL=1`, `HIL_IFACE`); without it, it says that
//! it skips. `scripts/test-all hil` builds it on the host and runs it inside the guest.

use moca_runtime::run::can_bus::SocketCanBus;
use moca_runtime::run::{BaseBus, BusRx};
use moca_tests::hil_iface;
use socketcan::{CanFrame, CanSocket, EmbeddedFrame, Socket, StandardId};

#[test]
fn frames_dropped_on_a_full_receive_queue_are_counted() {
    let Some(iface) = hil_iface("frames_dropped_on_a_full_receive_queue_are_counted") else {
        return;
    };
    let mut bus = SocketCanBus::open(&iface).expect("open the bridge's bus");
    assert_eq!(bus.rx_dropped(), Some(0), "SO_RXQ_OVFL not enabled");
    let tx = CanSocket::open(&iface).expect("open a sender");
    // 5000 frames: far more than the default receive queue (about 200 frames) holds.
    let id = StandardId::new(0x6F1).unwrap();
    let mut sent = 0u64;
    for k in 0..5000u32 {
        let f = CanFrame::new(id, &k.to_le_bytes()).unwrap();
        if tx.write_frame_insist(&f).is_ok() {
            sent += 1;
        }
    }
    let mut got = 0u64;
    let mut last = None;
    while let Some(rx) = bus.recv().expect("read") {
        if let BusRx::Frame(f) = rx {
            if f.id == 0x6F1 {
                got += 1;
                last = Some(u32::from_le_bytes(f.data()[..4].try_into().unwrap()));
            }
        }
    }
    // The kernel stamps each frame with the drop count when it queues it, so the frames
    // queued before the overflow carry 0: the count arrives with the next frame after the
    // drops (on the robot the drives' next TPDO, within 10 ms).
    assert_eq!(
        bus.rx_dropped(),
        Some(0),
        "the count came before a frame queued after the drops"
    );
    let f = CanFrame::new(id, &5000u32.to_le_bytes()).unwrap();
    tx.write_frame_insist(&f)
        .expect("send the frame after the drops");
    sent += 1;
    while let Some(rx) = bus.recv().expect("read") {
        if let BusRx::Frame(f) = rx {
            if f.id == 0x6F1 {
                got += 1;
                last = Some(u32::from_le_bytes(f.data()[..4].try_into().unwrap()));
            }
        }
    }
    let dropped = bus.rx_dropped().expect("a drop count");
    eprintln!("sent {sent}, read {got}, dropped {dropped} (last read #{last:?})");
    assert_eq!(sent, 5001);
    assert!(dropped > 0, "the queue overflowed, yet no drop was counted");
    assert_eq!(got + dropped, sent, "frames lost uncounted");
}
