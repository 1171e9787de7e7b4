//! moca-lcm on real liblcm: UDP multicast on loopback (`?ttl=0`; the host
//! needs `ip route add 224.0.0.0/4 dev lo`) and memq. Each test uses its
//! own port so parallel tests never see each other's packets.

use moca_lcm::{Channel, Error, Lcm};
use protocol::lcm::{PandaCommand, WholebodyStatus};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Counts Rust heap allocations made by the thread while COUNTING is set.
struct Counting;
static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCS: AtomicUsize = AtomicUsize::new(0);
thread_local!(static COUNT_THIS_THREAD: std::cell::Cell<bool> = const { std::cell::Cell::new(false) });

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) && COUNT_THIS_THREAD.with(|c| c.get()) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
}
#[global_allocator]
static A: Counting = Counting;

fn url(port: u16) -> String {
    format!("udpm://239.255.76.67:{port}?ttl=0")
}

/// Handles until `done()` or a 5 s deadline.
fn pump(lcm: &mut Lcm, done: impl Fn() -> bool) {
    let t0 = Instant::now();
    while !done() && t0.elapsed() < Duration::from_secs(5) {
        lcm.handle_timeout(Duration::from_millis(50)).unwrap();
    }
}

#[test]
fn publish_and_receive_over_udpm() {
    let mut rx = Lcm::new(&url(7711)).unwrap();
    let tx = Lcm::new(&url(7711)).unwrap();
    assert!(rx.fileno() >= 0);
    type Seen = Vec<(String, Vec<u8>)>;
    let got: Arc<Mutex<Seen>> = Arc::default();
    let g = got.clone();
    rx.subscribe("MOCA_TEST.*", move |m| {
        g.lock()
            .unwrap()
            .push((m.channel().to_string(), m.data.to_vec()));
        assert!(m.recv_utime > 0);
    })
    .unwrap();
    let ch = Channel::new("MOCA_TEST_A").unwrap();
    let other = Channel::new("OTHER").unwrap();
    let payload: Vec<u8> = (0..=255u8).collect();
    // Retry: the first datagram can race the subscriber's socket join.
    let t0 = Instant::now();
    while got.lock().unwrap().is_empty() && t0.elapsed() < Duration::from_secs(5) {
        tx.publish(&other, b"not for us").unwrap();
        tx.publish(&ch, &payload).unwrap();
        rx.handle_timeout(Duration::from_millis(100)).unwrap();
    }
    let got = got.lock().unwrap();
    assert!(!got.is_empty(), "nothing received on {}", url(7711));
    for (c, d) in got.iter() {
        assert_eq!(c, "MOCA_TEST_A");
        assert_eq!(d, &payload);
    }
}

#[test]
fn typed_messages_roundtrip_and_publish_does_not_allocate() {
    let mut rx = Lcm::new(&url(7712)).unwrap();
    let tx = Lcm::new(&url(7712)).unwrap();
    let got: Arc<Mutex<Vec<WholebodyStatus>>> = Arc::default();
    let g = got.clone();
    let sub = rx
        .subscribe_message::<WholebodyStatus, _>("MOCA_STATUS", move |m, _raw| {
            g.lock().unwrap().push(m.expect("decodes"));
        })
        .unwrap();
    rx.set_queue_capacity(&sub, 1000).unwrap();
    let ch = Channel::new("MOCA_STATUS").unwrap();
    let mut buf = [0u8; WholebodyStatus::MAX_ENCODED_LEN];
    let mut s = WholebodyStatus {
        mode: WholebodyStatus::MODE_MLM,
        blend: 0.25,
        manipulability: 0.6,
        ..Default::default()
    };
    s.q[3] = 1.5;

    // Warm up until the subscriber sees traffic.
    let t0 = Instant::now();
    while got.lock().unwrap().is_empty() && t0.elapsed() < Duration::from_secs(5) {
        tx.publish_message(&ch, &s, &mut buf).unwrap();
        rx.handle_timeout(Duration::from_millis(100)).unwrap();
    }
    assert_eq!(got.lock().unwrap()[0], s);
    got.lock().unwrap().clear();

    // 500 publishes, Rust allocation counting on around each publish only
    // (the receiving handler, run on this thread in between, may allocate).
    const N: i64 = 500;
    COUNTING.store(true, Ordering::SeqCst);
    for i in 0..N {
        s.utime = i;
        COUNT_THIS_THREAD.with(|c| c.set(true));
        tx.publish_message(&ch, &s, &mut buf).unwrap();
        COUNT_THIS_THREAD.with(|c| c.set(false));
        // Lock step: wait for this message before the next one (liblcm's
        // receive ring and the socket buffer hold only ~100 such messages).
        pump(&mut rx, || got.lock().unwrap().len() as i64 > i);
    }
    COUNTING.store(false, Ordering::SeqCst);
    let allocs = ALLOCS.load(Ordering::SeqCst);
    println!("{N} publishes: {allocs} Rust heap allocations");
    assert_eq!(allocs, 0);

    pump(&mut rx, || got.lock().unwrap().len() as i64 >= N);
    let got = got.lock().unwrap();
    // Every message arrives, intact and in order.
    assert_eq!(got.len() as i64, N, "received {}", got.len());
    for w in got.windows(2) {
        assert!(w[0].utime < w[1].utime);
    }
    assert!(got
        .iter()
        .all(|m| m.q[3] == 1.5 && m.mode == WholebodyStatus::MODE_MLM));
}

#[test]
fn memq_subscribe_unsubscribe_and_typed_errors() {
    let mut lcm = Lcm::new("memq://").unwrap();
    let n = Arc::new(AtomicUsize::new(0));
    let errors = Arc::new(Mutex::new(Vec::new()));
    let n2 = n.clone();
    let e2 = errors.clone();
    let sub = lcm
        .subscribe_message::<PandaCommand, _>("PANDA_COMMAND", move |m, _| match m {
            Ok(c) => {
                assert_eq!(c.joint_torque.len(), 7);
                n2.fetch_add(1, Ordering::SeqCst);
            }
            Err(e) => e2.lock().unwrap().push(e),
        })
        .unwrap();
    let ch = Channel::new("PANDA_COMMAND").unwrap();
    let mut buf = [0u8; PandaCommand::MAX_ENCODED_LEN];
    lcm.publish_message(&ch, &PandaCommand::torque(1, &[0.5; 7]), &mut buf)
        .unwrap();
    lcm.publish(&ch, b"garbage").unwrap();
    assert!(lcm.handle_timeout(Duration::from_millis(100)).unwrap());
    assert!(lcm.handle_timeout(Duration::from_millis(100)).unwrap());
    assert_eq!(n.load(Ordering::SeqCst), 1);
    assert!(matches!(
        errors.lock().unwrap()[0],
        protocol::lcm::DecodeError::Truncated { .. }
    ));
    // Nothing queued: timeout.
    assert!(!lcm.handle_timeout(Duration::from_millis(10)).unwrap());
    // After unsubscribe the handler is not called.
    lcm.unsubscribe(sub).unwrap();
    lcm.publish_message(&ch, &PandaCommand::torque(2, &[0.5; 7]), &mut buf)
        .unwrap();
    let _ = lcm.handle_timeout(Duration::from_millis(20)).unwrap();
    assert_eq!(n.load(Ordering::SeqCst), 1);
    // Encode errors are typed.
    let mut bad = PandaCommand::torque(3, &[0.0; 7]);
    bad.joint_torque[0] = f64::NAN;
    assert!(matches!(
        lcm.publish_message(&ch, &bad, &mut buf),
        Err(Error::Encode(protocol::lcm::EncodeError::NonFinite { .. }))
    ));
}

#[test]
fn creation_errors_name_the_url_and_the_route() {
    let e = Lcm::new("nosuchprovider://x").unwrap_err();
    let text = e.to_string();
    assert!(matches!(e, Error::Create { .. }));
    assert!(text.contains("nosuchprovider://x"), "{text}");
    assert!(text.contains("ip route add 224.0.0.0/4 dev lo"), "{text}");
    assert!(matches!(
        Lcm::new("udpm://\0"),
        Err(Error::Nul { what: "URL" })
    ));
    assert!(matches!(
        Channel::new("A\0B"),
        Err(Error::Nul { what: "channel" })
    ));
}

#[test]
fn handler_panic_reaches_the_caller() {
    let mut lcm = Lcm::new("memq://").unwrap();
    lcm.subscribe("X", |_| panic!("handler failed")).unwrap();
    lcm.publish(&Channel::new("X").unwrap(), b"1").unwrap();
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let _ = lcm.handle_timeout(Duration::from_millis(100));
    }));
    assert!(r.is_err());
}
