//! The left/right pair: timestamp synchronisation and tare, with synthetic
//! sensors whose clocks are offset, run at other rates, or drop frames.

use std::num::NonZeroU64;

use tactile::ErrorKind;
use tactile::frame::SensorId;
use tactile::sensor::{SensorPair, SyncConfig, TactileSensor};
use tactile_sim::synthetic::{ContactLoad, SyntheticConfig, SyntheticGelSlim};

fn small(id: SensorId, seed: u64) -> SyntheticConfig {
    SyntheticConfig::with_size(id, seed, 40, 50)
}

#[test]
fn aligned_sensors_pair_frame_for_frame() {
    let mut pair = SensorPair::new(
        SyntheticGelSlim::new(small(SensorId::Left, 1)).unwrap(),
        SyntheticGelSlim::new(small(SensorId::Right, 2)).unwrap(),
        SyncConfig::default(),
    )
    .unwrap();
    for k in 0..5 {
        let p = pair.read().unwrap();
        assert_eq!((p.left.seq, p.right.seq), (k, k));
        assert_eq!(p.skew_ns(), 0);
        assert_eq!(p.left.receive_ns - p.left.capture_ns, 2_000_000);
    }
    assert_eq!(pair.dropped_frames(), 0);
}

#[test]
fn a_dropped_frame_is_skipped_on_the_other_side() {
    let mut right = small(SensorId::Right, 2);
    right.drop_every = NonZeroU64::new(3); // loses frames 2, 5, 8, ...
    let mut pair = SensorPair::new(
        SyntheticGelSlim::new(small(SensorId::Left, 1)).unwrap(),
        SyntheticGelSlim::new(right).unwrap(),
        SyncConfig::default(),
    )
    .unwrap();
    let seqs: Vec<(u64, u64)> = (0..5)
        .map(|_| {
            let p = pair.read().unwrap();
            assert!(p.skew_ns() <= 5_000_000);
            (p.left.seq, p.right.seq)
        })
        .collect();
    // Right skips 2 and 5; left drops its frames 2 and 5 to stay in step.
    assert_eq!(seqs, vec![(0, 0), (1, 1), (3, 3), (4, 4), (6, 6)]);
    assert_eq!(pair.dropped_frames(), 2);
}

#[test]
fn a_phase_offset_within_tolerance_pairs_and_beyond_it_catches_up() {
    // 3 ms apart: within the 5 ms tolerance.
    let mut left = small(SensorId::Left, 1);
    left.phase_ns = 3_000_000;
    let mut pair = SensorPair::new(
        SyntheticGelSlim::new(left).unwrap(),
        SyntheticGelSlim::new(small(SensorId::Right, 2)).unwrap(),
        SyncConfig::default(),
    )
    .unwrap();
    assert_eq!(pair.read().unwrap().skew_ns(), 3_000_000);

    // Left started two frames late: the right sensor's first frames are stale.
    let mut left = small(SensorId::Left, 1);
    left.phase_ns = 2 * 33_333_333 + 1_000_000;
    let mut pair = SensorPair::new(
        SyntheticGelSlim::new(left).unwrap(),
        SyntheticGelSlim::new(small(SensorId::Right, 2)).unwrap(),
        SyncConfig::default(),
    )
    .unwrap();
    let p = pair.read().unwrap();
    assert_eq!((p.left.seq, p.right.seq), (0, 2));
    assert!(p.skew_ns() <= 1_000_001, "skew {}", p.skew_ns());
    assert_eq!(pair.dropped_frames(), 2);
}

#[test]
fn sensors_that_never_align_give_a_typed_error() {
    // Half a frame apart at 30 Hz: never within 5 ms.
    let mut left = small(SensorId::Left, 1);
    left.phase_ns = 16_666_666;
    let mut pair = SensorPair::new(
        SyntheticGelSlim::new(left).unwrap(),
        SyntheticGelSlim::new(small(SensorId::Right, 2)).unwrap(),
        SyncConfig {
            tolerance_ns: 5_000_000,
            max_reads: 6,
        },
    )
    .unwrap();
    let err = pair.read().unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Unsynchronised);
    assert!(err.to_string().contains("tolerance 5000000 ns"), "{err}");
}

#[test]
fn tare_keeps_the_base_and_re_tare_replaces_it() {
    let mut pair = SensorPair::new(
        SyntheticGelSlim::new(small(SensorId::Left, 1)).unwrap(),
        SyntheticGelSlim::new(small(SensorId::Right, 2)).unwrap(),
        SyncConfig::default(),
    )
    .unwrap();
    assert!(pair.base().is_none());
    let first = pair.tare().unwrap().clone();
    assert_eq!(pair.tare_count(), 1);
    let (l, _) = pair.sensors_mut();
    l.set_load(ContactLoad {
        shear: [3.0, 0.0],
        normal: 5.0,
        torsion: 0.0,
    });
    let pressed = pair.read().unwrap().clone();
    assert_ne!(pressed.left.image, first.left.image);
    assert_eq!(
        pair.base().unwrap(),
        &first,
        "reading does not move the base"
    );
    let second = pair.tare().unwrap().clone();
    assert_eq!(pair.tare_count(), 2);
    assert!(second.left.seq > pressed.left.seq);
    assert_ne!(
        second.left.image, first.left.image,
        "re-tare takes the loaded gel as base"
    );
}

#[test]
fn mismatched_sensors_are_refused() {
    let err = SensorPair::new(
        SyntheticGelSlim::new(small(SensorId::Right, 1)).unwrap(),
        SyntheticGelSlim::new(small(SensorId::Left, 2)).unwrap(),
        SyncConfig::default(),
    )
    .err()
    .unwrap();
    assert_eq!(err.kind(), ErrorKind::InvalidArgument);
    let err = SensorPair::new(
        SyntheticGelSlim::new(small(SensorId::Left, 1)).unwrap(),
        SyntheticGelSlim::new(SyntheticConfig::with_size(SensorId::Right, 2, 40, 51)).unwrap(),
        SyncConfig::default(),
    )
    .err()
    .unwrap();
    assert_eq!(err.kind(), ErrorKind::Shape);
}

#[test]
fn boxed_sensors_work_as_trait_objects() {
    let left: Box<dyn TactileSensor> =
        Box::new(SyntheticGelSlim::new(small(SensorId::Left, 1)).unwrap());
    let right: Box<dyn TactileSensor> =
        Box::new(SyntheticGelSlim::new(small(SensorId::Right, 2)).unwrap());
    let mut pair: SensorPair = SensorPair::new(left, right, SyncConfig::default()).unwrap();
    assert_eq!(pair.image_size(), (40, 50));
    assert_eq!(pair.read().unwrap().left.image.size(), (40, 50));
}
