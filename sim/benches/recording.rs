//! Recording throughput: writing two 320x427 streams, and reading and
//! decoding them back, per frame pair (60 Hz is 16.7 ms per pair).

use std::hint::black_box;
use std::io::Cursor;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use tactile::frame::SensorId;
use tactile::record::{Recorder, RecorderOptions, Recording};
use tactile::sensor::TactileSensor;
use tactile_sim::synthetic::{SyntheticConfig, SyntheticGelSlim};

const PAIRS: u64 = 60;

fn recording(c: &mut Criterion) {
    let mut left = SyntheticGelSlim::new(SyntheticConfig::new(SensorId::Left, 1)).unwrap();
    let mut right = SyntheticGelSlim::new(SyntheticConfig::new(SensorId::Right, 2)).unwrap();
    let frames: Vec<_> = (0..PAIRS)
        .map(|_| (left.read().unwrap(), right.read().unwrap()))
        .collect();
    let write = || {
        let mut sink = Cursor::new(Vec::with_capacity(64 << 20));
        let mut rec = Recorder::new(&mut sink, "bench", RecorderOptions::default()).unwrap();
        for (l, r) in &frames {
            rec.image(l).unwrap();
            rec.image(r).unwrap();
            rec.twist(l.capture_ns, [0.01, 0.0, 0.0]).unwrap();
        }
        rec.finish().unwrap();
        sink.into_inner()
    };
    let bytes = write();
    let mut group = c.benchmark_group("recording");
    group.sample_size(10);
    group.throughput(Throughput::Elements(PAIRS));
    group.bench_function("write 60 pairs (zstd 1, 4 MiB chunks)", |b| {
        b.iter(|| black_box(write()))
    });
    group.bench_function("read and decode 60 pairs", |b| {
        b.iter(|| black_box(Recording::from_bytes(black_box(&bytes), "bench").unwrap()))
    });
    group.finish();
}

criterion_group!(benches, recording);
criterion_main!(benches);
