//! Telemetry from the control thread to a publisher thread through a
//! wait-free single-producer single-consumer ring buffer (`rtrb`), so the
//! control thread never waits on, and never allocates for, telemetry.
//!
//! Why `rtrb` and not `heapless::spsc` (which this was): heapless's `Queue` holds its
//! slots inline, so `Box::new(Queue::new())` builds the 827 KB queue of 1024
//! MOCA_STATUS samples on the caller's stack before moving it to the heap (always in a
//! debug build, and in release wherever the move is not elided): it overflowed 1.5 MB
//! test threads, and each channel was leaked to get its `'static` ends. `rtrb` allocates
//! its slots on the heap once, in `RingBuffer::new`, and frees them with the last end.
//!
//! When the publisher falls behind the queue fills up and the control thread
//! drops the sample (counted in [`TelemetryProducer::dropped`]); it never
//! blocks. The sample is the `moca.wholebody_status` message itself, so what
//! the control thread records is exactly what MOCA_STATUS carries.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use protocol::lcm::moca::WholebodyStatus;
use rtrb::{Consumer, Producer, RingBuffer};

/// Samples the queue holds (1.024 s of ticks at 1 kHz) before the control thread drops.
pub const QUEUE_CAPACITY: usize = 1024;

/// One tick's figures: the MOCA_STATUS message.
pub type TelemetrySample = WholebodyStatus;

/// The control thread's end.
pub struct TelemetryProducer<T = TelemetrySample> {
    inner: Producer<T>,
    dropped: Arc<AtomicU64>,
}

/// The publisher thread's end.
pub struct TelemetryConsumer<T = TelemetrySample> {
    inner: Consumer<T>,
    dropped: Arc<AtomicU64>,
}

/// Make a queue of [`QUEUE_CAPACITY`] samples (allocated once, on the heap, at
/// start-up; freed when both ends are dropped).
pub fn channel<T>() -> (TelemetryProducer<T>, TelemetryConsumer<T>) {
    let (p, c) = RingBuffer::new(QUEUE_CAPACITY);
    let dropped = Arc::new(AtomicU64::new(0));
    (
        TelemetryProducer {
            inner: p,
            dropped: dropped.clone(),
        },
        TelemetryConsumer { inner: c, dropped },
    )
}

impl<T> TelemetryProducer<T> {
    /// Enqueue without waiting; a full queue drops the sample and returns false.
    pub fn push(&mut self, sample: T) -> bool {
        match self.inner.push(sample) {
            Ok(()) => true,
            Err(_) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    /// Samples dropped so far because the queue was full.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

impl<T> TelemetryConsumer<T> {
    /// The oldest sample, if any.
    pub fn pop(&mut self) -> Option<T> {
        self.inner.pop().ok()
    }

    /// Samples waiting.
    pub fn len(&self) -> usize {
        self.inner.slots()
    }

    /// No sample waiting.
    pub fn is_empty(&self) -> bool {
        self.inner.is_empty()
    }

    /// Samples the producer dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

/// What the publisher did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PublisherStats {
    /// Samples taken from the queue.
    pub received: u64,
    /// Samples published.
    pub published: u64,
    /// Publishes that failed (liblcm refused the send).
    pub failed: u64,
    /// Samples the control thread dropped (queue full).
    pub dropped: u64,
}

/// Spawn the (non-real-time) publisher: it drains the queue and publishes
/// every `divider`-th sample on `channel` over a LCM instance of its own,
/// until `stop` is set; then it drains what is left and returns its figures.
/// `divider` 0 takes samples off the queue without publishing.
pub fn spawn_publisher(
    url: &str,
    channel: &str,
    mut rx: TelemetryConsumer<TelemetrySample>,
    divider: u32,
    stop: Arc<AtomicBool>,
) -> Result<std::thread::JoinHandle<PublisherStats>, moca_lcm::Error> {
    let lcm = moca_lcm::Lcm::new(url)?;
    let chan = moca_lcm::Channel::new(channel)?;
    let handle = std::thread::Builder::new()
        .name("moca-telemetry".into())
        .spawn(move || {
            let mut buf = vec![0u8; WholebodyStatus::MAX_ENCODED_LEN];
            let mut s = PublisherStats::default();
            loop {
                let stopping = stop.load(Ordering::Acquire);
                let mut any = false;
                while let Some(sample) = rx.pop() {
                    any = true;
                    s.received += 1;
                    if divider > 0 && (s.received - 1) % divider as u64 == 0 {
                        match lcm.publish_message(&chan, &sample, &mut buf) {
                            Ok(_) => s.published += 1,
                            Err(_) => s.failed += 1,
                        }
                    }
                }
                if stopping {
                    s.dropped = rx.dropped();
                    return s;
                }
                if !any {
                    std::thread::sleep(Duration::from_millis(1));
                }
            }
        })
        .map_err(|_| moca_lcm::Error::Create {
            url: format!("{url} (cannot spawn the telemetry thread)"),
        })?;
    Ok(handle)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Mutex;

    #[test]
    fn samples_cross_threads_in_order_without_loss_when_drained() {
        let (mut p, mut c) = channel::<(u64, [f64; 10])>();
        let n = 100_000u64;
        let consumer = std::thread::spawn(move || {
            let mut next = 0;
            while next < n {
                if let Some((tick, q)) = c.pop() {
                    assert_eq!(tick, next);
                    assert_eq!(q[3], next as f64);
                    next += 1;
                } else {
                    std::thread::yield_now();
                }
            }
            c.dropped()
        });
        for i in 0..n {
            let mut q = [0.0; 10];
            q[3] = i as f64;
            while !p.push((i, q)) {
                // The test retries; the control thread would drop instead.
                std::thread::yield_now();
            }
        }
        let dropped_while_full = consumer.join().unwrap();
        assert_eq!(dropped_while_full, p.dropped());
    }

    #[test]
    fn a_full_queue_drops_and_counts_instead_of_blocking() {
        let (mut p, mut c) = channel::<u64>();
        let cap = QUEUE_CAPACITY;
        for i in 0..cap as u64 {
            assert!(p.push(i));
        }
        assert!(!p.push(9999));
        assert!(!p.push(9999));
        assert_eq!(p.dropped(), 2);
        assert_eq!(c.len(), cap);
        assert_eq!(c.pop(), Some(0));
        assert!(p.push(1));
    }

    #[test]
    fn the_publisher_sends_every_nth_sample_over_lcm() {
        // A port of its own, so parallel LCM tests do not cross.
        let port = 17_000 + (std::process::id() % 1000) as u16;
        let url = format!("udpm://239.255.76.67:{port}?ttl=0");
        let got = Arc::new(Mutex::new(Vec::new()));
        let mut sub = moca_lcm::Lcm::new(&url).unwrap();
        let g = got.clone();
        sub.subscribe_message::<WholebodyStatus, _>("TEST_MOCA_STATUS", move |m, _| {
            g.lock().unwrap().push(m.expect("decodes").utime);
        })
        .unwrap();
        let (mut tx, rx) = channel();
        let stop = Arc::new(AtomicBool::new(false));
        let h = spawn_publisher(&url, "TEST_MOCA_STATUS", rx, 10, stop.clone()).unwrap();
        for i in 0..100 {
            let s = WholebodyStatus {
                utime: i,
                ..Default::default()
            };
            assert!(tx.push(s));
        }
        let t0 = std::time::Instant::now();
        while got.lock().unwrap().len() < 10 && t0.elapsed() < Duration::from_secs(5) {
            sub.handle_timeout(Duration::from_millis(50)).unwrap();
        }
        stop.store(true, Ordering::Release);
        let stats = h.join().unwrap();
        assert_eq!(stats.received, 100);
        assert_eq!(stats.published, 10);
        assert_eq!(stats.failed, 0);
        assert_eq!(stats.dropped, 0);
        let got = got.lock().unwrap().clone();
        assert_eq!(got, (0..10).map(|i| i * 10).collect::<Vec<_>>());
    }
}
