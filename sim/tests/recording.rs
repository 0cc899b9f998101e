//! Recordings: what is written reads back exactly; damaged files give their
//! readable prefix or a clear error, never a panic.

use std::io::Cursor;
use std::sync::Arc;

use tactile::ErrorKind;
use tactile::frame::SensorId;
use tactile::record::{Pacing, Recorder, RecorderOptions, Recording, ReplaySensor};
use tactile::sensor::TactileSensor;
use tactile_sim::synthetic::{ContactLoad, SyntheticConfig, SyntheticGelSlim};

/// A recording of `n` synthetic pairs (small images), twists between them.
fn record(n: u64, chunk_bytes: u64) -> (Vec<u8>, Vec<[tactile::frame::Frame; 2]>) {
    let mut left =
        SyntheticGelSlim::new(SyntheticConfig::with_size(SensorId::Left, 1, 64, 80)).unwrap();
    let mut right =
        SyntheticGelSlim::new(SyntheticConfig::with_size(SensorId::Right, 2, 64, 80)).unwrap();
    let mut sink = Cursor::new(Vec::new());
    let mut frames = Vec::new();
    {
        let mut rec = Recorder::new(
            &mut sink,
            "memory",
            RecorderOptions {
                chunk_bytes,
                zstd_level: 1,
                ..RecorderOptions::default()
            },
        )
        .unwrap();
        for k in 0..n {
            left.set_load(ContactLoad {
                shear: [k as f64 * 0.5, 0.0],
                ..ContactLoad::default()
            });
            let pair = [left.read().unwrap(), right.read().unwrap()];
            if k == 0 {
                rec.base_image(&pair[0]).unwrap();
                rec.base_image(&pair[1]).unwrap();
            }
            rec.image(&pair[0]).unwrap();
            rec.image(&pair[1]).unwrap();
            rec.twist(pair[0].capture_ns, [k as f64, 0.5, -0.25])
                .unwrap();
            rec.pose(pair[0].capture_ns, [0.1, 0.2, 0.3], [0.0, 0.0, 0.0, 1.0])
                .unwrap();
            rec.wrench(pair[0].capture_ns, [1.0, 2.0, 3.0], [0.0; 3])
                .unwrap();
            frames.push(pair);
        }
        rec.finish().unwrap();
    }
    (sink.into_inner(), frames)
}

#[test]
fn frames_and_robot_state_read_back_exactly() {
    let (bytes, frames) = record(20, 64 << 10);
    let rec = Recording::from_bytes(&bytes, "memory").unwrap();
    assert!(rec.truncated.is_none());
    assert_eq!(rec.image_size(), Some((64, 80)));
    for side in SensorId::BOTH {
        let got = &rec.frames[side.index()];
        assert_eq!(got.len(), 20);
        for (g, want) in got.iter().zip(&frames) {
            let w = &want[side.index()];
            assert_eq!(g.image, w.image, "pixels round-trip");
            assert_eq!(g.capture_ns, w.capture_ns);
            assert_eq!(g.receive_ns, w.receive_ns);
        }
        assert_eq!(rec.bases[side.index()].len(), 1);
        assert_eq!(rec.base(side).unwrap().image, frames[0][side.index()].image);
    }
    assert_eq!(rec.twists.len(), 20);
    assert_eq!(rec.twists[7].value, [7.0, 0.5, -0.25]);
    assert_eq!(rec.poses[3].value, ([0.1, 0.2, 0.3], [0.0, 0.0, 0.0, 1.0]));
    assert_eq!(rec.wrenches[0].value, [1.0, 2.0, 3.0]);
    assert_eq!(
        rec.twist_at(frames[5][0].capture_ns + 1_000, 50_000_000),
        Some([5.0, 0.5, -0.25])
    );
}

/// The byte spans (record start, record end) of the top-level chunk
/// records of an MCAP file: an opcode byte, a u64 length, the body.
fn chunk_spans(bytes: &[u8]) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut at = 8;
    while at + 9 <= bytes.len() {
        let op = bytes[at];
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        let end = at + 9 + len;
        if op == 0x06 {
            spans.push((at, end));
        }
        if op == 0x0F || end > bytes.len() {
            break;
        }
        at = end;
    }
    spans
}

#[test]
fn a_file_cut_anywhere_gives_its_complete_chunks_or_a_clear_error() {
    // Small chunks: many cut points fall between and inside chunks.
    let (bytes, frames) = record(30, 16 << 10);
    let full = Recording::from_bytes(&bytes, "memory").unwrap().frames[0].len();
    let mut prefixes = 0;
    for cut in (0..bytes.len()).step_by(bytes.len() / 97 + 1) {
        match Recording::from_bytes(&bytes[..cut], "cut") {
            Ok(rec) => {
                let n = rec.frames[0].len();
                assert!(n <= full);
                if cut < bytes.len() * 9 / 10 {
                    assert!(
                        rec.truncated.is_some() || n == 0,
                        "cut at {cut}: {n} frames, not marked truncated"
                    );
                }
                prefixes += usize::from(n > 0);
            }
            Err(e) => assert!(matches!(e.kind(), ErrorKind::Decode), "cut at {cut}: {e}"),
        }
    }
    assert!(
        prefixes > 50,
        "most cuts keep a readable prefix ({prefixes})"
    );
    // Garbage in the middle of a chunk's compressed records: exactly the
    // complete chunks before it (what a cut at that chunk's start reads),
    // marked truncated, naming the damaged chunk.
    let chunks = chunk_spans(&bytes);
    assert!(chunks.len() > 4, "{} chunks", chunks.len());
    let &(start, end) = chunks
        .iter()
        .find(|&&(s, e)| s <= bytes.len() / 2 && bytes.len() / 2 < e)
        .or(chunks.get(chunks.len() / 2))
        .unwrap();
    assert!(start > chunks[0].0, "the damaged chunk is not the first");
    let mid = (start + end) / 2;
    assert!(
        mid + 64 < end && mid > start + 200,
        "inside the chunk's data"
    );
    let mut damaged = bytes.clone();
    damaged[mid..mid + 64].fill(0xAB);
    let before = Recording::from_bytes(&bytes[..start], "prefix").unwrap();
    let rec = Recording::from_bytes(&damaged, "damaged").unwrap();
    let why = rec.truncated.as_deref().expect("marked truncated");
    assert!(why.contains(&format!("chunk at byte {start}")), "{why}");
    for side in SensorId::BOTH {
        let n = before.frames[side.index()].len();
        assert!(n > 0 && n < full, "{n} of {full} frames before the damage");
        assert_eq!(rec.frames[side.index()], before.frames[side.index()]);
        for (g, want) in rec.frames[side.index()].iter().zip(&frames) {
            assert_eq!(g.image, want[side.index()].image);
        }
    }
    assert_eq!(rec.twists, before.twists);
    // Garbage over the first chunk: nothing readable, a decode error
    // naming the damage.
    let (s0, e0) = chunks[0];
    let mut damaged = bytes.clone();
    damaged[(s0 + e0) / 2..(s0 + e0) / 2 + 64].fill(0xAB);
    let err = Recording::from_bytes(&damaged, "damaged").unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Decode, "{err}");
    let text = err.to_string();
    assert!(
        text.contains("no readable message") && text.contains(&format!("chunk at byte {s0}")),
        "{text}"
    );
    assert!(Recording::from_bytes(b"not an mcap file at all", "junk").is_err());
    assert_eq!(
        Recording::open("/nonexistent.mcap").unwrap_err().kind(),
        ErrorKind::Io
    );
}

#[test]
fn replay_paces_frames_by_their_recorded_times() {
    let (bytes, frames) = record(6, 64 << 10);
    let rec = Arc::new(Recording::from_bytes(&bytes, "memory").unwrap());
    // As fast as possible: the recorded stamps.
    let (mut left, _) = ReplaySensor::pair(rec.clone(), Pacing::Fast).unwrap();
    let f = left.read().unwrap();
    assert_eq!(f.capture_ns, frames[0][0].capture_ns);
    assert_eq!(f.image, frames[0][0].image);
    // At 4x: 6 frames at 30 Hz take about 5/30/4 = 42 ms.
    let (mut left, _) = ReplaySensor::pair(rec.clone(), Pacing::Speed(4.0)).unwrap();
    let start = std::time::Instant::now();
    let stamps: Vec<u64> = (0..6).map(|_| left.read().unwrap().capture_ns).collect();
    let took = start.elapsed().as_secs_f64();
    assert!((0.035..0.2).contains(&took), "took {took} s");
    for w in stamps.windows(2) {
        let dt = (w[1] - w[0]) as f64 * 1e-9;
        assert!((dt - 1.0 / 120.0).abs() < 1e-3, "spacing {dt}");
    }
    let end = left.read().unwrap_err();
    assert_eq!(end.kind(), ErrorKind::Sensor);
    assert!(end.to_string().contains("end of recording"));
    assert!(ReplaySensor::pair(rec, Pacing::Speed(0.0)).is_err());
}

#[test]
fn inputs_found_by_fuzzing_are_refused_or_read_without_panicking() {
    // A capacity-overflow panic and a 4 GiB allocation inside the mcap
    // crate, both on files the fuzzer made (fuzz/ has the target).
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/fuzz");
    let mut seen = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let bytes = std::fs::read(&path).unwrap();
        match Recording::from_bytes(&bytes, "fuzz") {
            Ok(rec) => assert!(
                rec.truncated.is_some() || rec.frames[0].is_empty(),
                "{}",
                path.display()
            ),
            Err(e) => assert_eq!(e.kind(), ErrorKind::Decode, "{}: {e}", path.display()),
        }
        seen += 1;
    }
    assert!(seen >= 2);
}
