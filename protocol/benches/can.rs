//! CAN codec speed: classify (parse) and emit of the base cycle's frames, and one master cycle's
//! worth of frames (SYNC + 4 RPDO1 + 4 TPDO1 + 4 TPDO2). `cargo bench -p protocol --bench can`

use criterion::{black_box, criterion_group, criterion_main, Criterion, Throughput};
use protocol::can::message::RawFrame;
use protocol::can::nmt::SyncRepr;
use protocol::can::pdo::{Rpdo1Repr, Tpdo1Repr, Tpdo2Repr};
use protocol::can::sdo::{Expedited, SdoRequest};
use protocol::can::{Message, NodeId};

fn cycle_frames() -> Vec<RawFrame> {
    let mut v = vec![RawFrame::from(Message::Sync(SyncRepr { counter: None }))];
    for n in 1..=4 {
        let node = NodeId::new(n).unwrap();
        v.push(RawFrame::from(Message::Rpdo1 {
            node,
            pdo: Rpdo1Repr {
                controlword: 0x0F,
                target_velocity: 12345,
            },
        }));
        v.push(RawFrame::from(Message::Tpdo1 {
            node,
            pdo: Tpdo1Repr {
                statusword: 0x0637,
                velocity_actual: -999,
            },
        }));
        v.push(RawFrame::from(Message::Tpdo2 {
            node,
            pdo: Tpdo2Repr {
                position_actual: 1 << 20,
            },
        }));
    }
    v
}

fn bench(c: &mut Criterion) {
    let frames = cycle_frames();
    let mut g = c.benchmark_group("can");
    g.throughput(Throughput::Elements(frames.len() as u64));
    g.bench_function("classify_base_cycle_13_frames", |b| {
        b.iter(|| {
            for f in &frames {
                black_box(Message::classify(black_box(f.id), black_box(f.data())).unwrap());
            }
        })
    });
    let msgs: Vec<Message> = frames.iter().map(|f| f.classify().unwrap()).collect();
    g.bench_function("emit_base_cycle_13_frames", |b| {
        b.iter(|| {
            let mut buf = [0u8; 8];
            for m in &msgs {
                black_box(black_box(m).emit(&mut buf));
            }
        })
    });
    g.finish();
    let sdo = RawFrame::from(Message::SdoRequest {
        node: NodeId::new(1).unwrap(),
        sdo: SdoRequest::Download {
            index: 0x1600,
            subindex: 1,
            data: Expedited::from_u32(0x6040_0010),
        },
    });
    c.bench_function("can/classify_sdo", |b| {
        b.iter(|| black_box(Message::classify(black_box(sdo.id), black_box(sdo.data()))))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
