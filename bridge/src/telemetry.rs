//! Telemetry from the control thread to a publisher thread through a
//! lock-free single-producer single-consumer queue (`heapless::spsc`), so the
//! control thread never waits on, and never allocates for, telemetry.
//!
//! When the publisher falls behind the queue fills up and the control thread
//! drops the sample (counted in [`TelemetryProducer::dropped`]); it never blocks.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use heapless::spsc::{Consumer, Producer, Queue};

/// Queue slots (a power of two; heapless keeps one slot free: 1023 usable).
pub const QUEUE_LEN: usize = 1024;

/// One tick's figures, fixed size, `Copy`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TelemetrySample {
    /// Monotonic time of the tick, µs.
    pub t_us: u64,
    /// Tick counter.
    pub tick: u64,
    /// q = (x, y, yaw, q1..q7).
    pub q: [f64; 10],
    /// dq.
    pub dq: [f64; 10],
    /// Arm torque command after limits, Nm.
    pub tau_arm: [f64; 7],
    /// Base velocity reference (world) vx, vy, wz.
    pub base_velocity_ref: [f64; 3],
    /// Wheel speed commands, rad/s (fl, fr, rl, rr).
    pub wheel_speed_cmd: [f64; 4],
    /// End-effector position (world), m.
    pub ee_position: [f64; 3],
    /// End-effector orientation (world), w x y z.
    pub ee_quaternion_wxyz: [f64; 4],
    /// Target position (world), m.
    pub target_position: [f64; 3],
    /// Target orientation (world), w x y z.
    pub target_quaternion_wxyz: [f64; 4],
    /// Mode index (clm 0, locomotion 1, manipulation 2, mlm 3) being blended to.
    pub mode: u8,
    /// Blend progress 0..1 of the current transition.
    pub blend: f64,
    /// sigma_min / sigma_max of the arm's translational Jacobian.
    pub manipulability: f64,
    /// Joint-limit index omega (eq. 34).
    pub joint_limit_index: f64,
    /// Mission phase index.
    pub phase: u16,
    /// Number of outputs clipped by a limit this tick.
    pub limit_hits: u16,
    /// A fault is latched.
    pub faulted: bool,
    /// Status received to command sent, µs.
    pub latency_us: u32,
}

/// The control thread's end.
pub struct TelemetryProducer {
    inner: Producer<'static, TelemetrySample, QUEUE_LEN>,
    dropped: Arc<AtomicU64>,
}

/// The publisher thread's end.
pub struct TelemetryConsumer {
    inner: Consumer<'static, TelemetrySample, QUEUE_LEN>,
    dropped: Arc<AtomicU64>,
}

/// Make a queue (allocated once, at start-up, and never freed: the two ends
/// live as long as the process's threads).
pub fn channel() -> (TelemetryProducer, TelemetryConsumer) {
    let queue: &'static mut Queue<TelemetrySample, QUEUE_LEN> = Box::leak(Box::new(Queue::new()));
    let (p, c) = queue.split();
    let dropped = Arc::new(AtomicU64::new(0));
    (
        TelemetryProducer {
            inner: p,
            dropped: dropped.clone(),
        },
        TelemetryConsumer { inner: c, dropped },
    )
}

impl TelemetryProducer {
    /// Enqueue without waiting; a full queue drops the sample and returns false.
    pub fn push(&mut self, sample: TelemetrySample) -> bool {
        match self.inner.enqueue(sample) {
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

impl TelemetryConsumer {
    /// The oldest sample, if any.
    pub fn pop(&mut self) -> Option<TelemetrySample> {
        self.inner.dequeue()
    }

    /// Samples waiting.
    pub fn len(&self) -> usize {
        self.inner.len()
    }

    /// No sample waiting.
    pub fn is_empty(&self) -> bool {
        self.inner.len() == 0
    }

    /// Samples the producer dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_cross_threads_in_order_without_loss_when_drained() {
        let (mut p, mut c) = channel();
        let n = 100_000u64;
        let consumer = std::thread::spawn(move || {
            let mut next = 0;
            while next < n {
                if let Some(s) = c.pop() {
                    assert_eq!(s.tick, next);
                    assert_eq!(s.q[3], next as f64);
                    next += 1;
                } else {
                    std::thread::yield_now();
                }
            }
            c.dropped()
        });
        for i in 0..n {
            let mut s = TelemetrySample {
                tick: i,
                ..Default::default()
            };
            s.q[3] = i as f64;
            while !p.push(s) {
                // The test retries; the control thread would drop instead.
                std::thread::yield_now();
            }
        }
        let dropped_while_full = consumer.join().unwrap();
        assert_eq!(dropped_while_full, p.dropped());
    }

    #[test]
    fn a_full_queue_drops_and_counts_instead_of_blocking() {
        let (mut p, mut c) = channel();
        let cap = QUEUE_LEN - 1;
        for i in 0..cap as u64 {
            assert!(p.push(TelemetrySample {
                tick: i,
                ..Default::default()
            }));
        }
        assert!(!p.push(TelemetrySample::default()));
        assert!(!p.push(TelemetrySample::default()));
        assert_eq!(p.dropped(), 2);
        assert_eq!(c.len(), cap);
        assert_eq!(c.pop().unwrap().tick, 0);
        assert!(p.push(TelemetrySample::default()));
    }
}
