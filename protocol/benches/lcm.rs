//! LCM codec speed: the 1 kHz messages (arm status in, arm command out,
//! whole-body status out). `cargo bench -p protocol --bench lcm`.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use protocol::lcm::{PandaCommand, PandaStatus, PandaStatusView, WholebodyStatus};

fn status() -> PandaStatus {
    let mut s = PandaStatus::default();
    for i in 0..7 {
        let x = 0.1 * i as f64;
        for a in [
            &mut s.joint_position,
            &mut s.joint_position_desired,
            &mut s.joint_velocity,
            &mut s.joint_velocity_desired,
            &mut s.joint_acceleration_desired,
            &mut s.joint_torque,
            &mut s.joint_torque_desired,
            &mut s.joint_torque_external,
        ] {
            a.push(x).unwrap();
        }
    }
    s
}

fn bench(c: &mut Criterion) {
    let s = status();
    let mut buf = [0u8; PandaStatus::MAX_ENCODED_LEN];
    let n = s.encode(&mut buf).unwrap();
    let bytes = buf[..n].to_vec();
    c.bench_function("lcm panda_status decode", |b| {
        b.iter(|| PandaStatus::decode(black_box(&bytes)).unwrap())
    });
    c.bench_function("lcm panda_status view new_checked + read q", |b| {
        b.iter(|| {
            let v = PandaStatusView::new_checked(black_box(&bytes)).unwrap();
            let mut q = [0.0; 7];
            v.joint_position().copy_to(&mut q);
            q
        })
    });
    let cmd = PandaCommand::torque(1, &[0.5; 7]);
    let mut cbuf = [0u8; PandaCommand::MAX_ENCODED_LEN];
    c.bench_function("lcm panda_command encode (torque)", |b| {
        b.iter(|| black_box(&cmd).encode(&mut cbuf).unwrap())
    });
    let w = WholebodyStatus::default();
    let mut wbuf = [0u8; WholebodyStatus::MAX_ENCODED_LEN];
    c.bench_function("lcm wholebody_status encode", |b| {
        b.iter(|| black_box(&w).encode(&mut wbuf).unwrap())
    });
    let wn = w.encode(&mut wbuf).unwrap();
    let wbytes = wbuf[..wn].to_vec();
    c.bench_function("lcm wholebody_status decode", |b| {
        b.iter(|| WholebodyStatus::decode(black_box(&wbytes)).unwrap())
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
