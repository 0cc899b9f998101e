//! Criterion benches of each perception stage on synthetic 320×427 frames.
//! `tactile bench` reports the same stages from inside the pipeline.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use tactile::frame::SensorId;
use tactile::perception::farneback::{Farneback, FarnebackParams};
use tactile::perception::gray::rgb_to_gray;
use tactile::perception::grid::GridReducer;
use tactile::perception::hhd::{HhdParts, HhdScratch, NaturalHhd};
use tactile::perception::{BLOCK, Mode, Pipeline, PipelineConfig};
use tactile_sim::bench::synthetic_pairs;

fn stages(c: &mut Criterion) {
    let pairs = synthetic_pairs().expect("synthetic pairs");
    let pair = &pairs[0];
    let (rows, cols) = pair.left.0.size();
    let mut base = vec![0u8; rows * cols];
    let mut current = vec![0u8; rows * cols];
    rgb_to_gray(pair.left.0.as_bytes(), &mut base);
    rgb_to_gray(pair.left.1.as_bytes(), &mut current);

    c.bench_function("gray 320x427", |b| {
        let mut out = vec![0u8; rows * cols];
        b.iter(|| rgb_to_gray(black_box(pair.left.1.as_bytes()), &mut out))
    });

    let mut flow = Farneback::new(FarnebackParams::REFERENCE, rows, cols).unwrap();
    c.bench_function("farneback base expansion (tare) 320x427", |b| {
        b.iter(|| flow.set_base(black_box(&base)).unwrap())
    });
    c.bench_function("farneback compat 320x427", |b| {
        b.iter(|| flow.compute(black_box(&current)).unwrap())
    });

    let mut reducer = GridReducer::block_mean(rows, cols, BLOCK).unwrap();
    let mut grid = vec![0.0f32; reducer.grid_rows() * reducer.grid_cols() * 2];
    c.bench_function("block mean 320x427 -> 13x18", |b| {
        b.iter(|| reducer.reduce(black_box(flow.flow()), &mut grid).unwrap())
    });

    let hhd = NaturalHhd::<f32>::new(13, 18, [1.0, 1.0]).unwrap();
    let mut parts = HhdParts::zeros(13 * 18);
    let mut scratch = HhdScratch::new(13 * 18);
    c.bench_function("natural hhd f32 13x18", |b| {
        b.iter(|| {
            hhd.decompose(black_box(&grid), &mut parts, &mut scratch)
                .unwrap()
        })
    });

    for mode in Mode::ALL {
        let config = PipelineConfig {
            mode,
            ..PipelineConfig::default()
        };
        let mut pipeline = Pipeline::new(config).unwrap();
        pipeline.set_base(SensorId::Left, &pair.left.0).unwrap();
        pipeline.set_base(SensorId::Right, &pair.right.0).unwrap();
        c.bench_function(&format!("tick {mode} two sensors"), |b| {
            b.iter(|| {
                pipeline
                    .process(black_box(&pair.left.1), black_box(&pair.right.1))
                    .unwrap();
            })
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = stages
}
criterion_main!(benches);
