//! A recording process killed with SIGKILL mid-run leaves every chunk it
//! had completed readable.
//!
//! The test re-executes its own binary as the recorder (the environment
//! variable below says so): the child records frames and twists with small
//! chunks and prints, at every chunk it completes, how many messages the
//! completed chunks hold. The parent reads those lines, kills the child
//! with SIGKILL while it keeps writing, and reads the file back: at least
//! the reported messages, exactly the first ones written.
#![cfg(all(feature = "record", unix))]

use std::io::{BufRead, BufReader};
use std::os::unix::process::ExitStatusExt;
use std::process::{Command, Stdio};

use tactile::frame::{Frame, RgbImage, SensorId};
use tactile::record::{Recorder, RecorderOptions, Recording};

const CHILD: &str = "TACTILE_TEST_RECORDER_CHILD";
const TEST_NAME: &str = "a_recorder_killed_mid_run_leaves_every_completed_chunk";
/// Chunks the parent waits for before it kills.
const KILL_AFTER: u64 = 8;
const ROWS: usize = 48;
const COLS: usize = 64;

/// Pixels that zstd cannot shrink much, so chunks are about as large in
/// the file as in memory (a xorshift stream).
fn noise(seed: u64) -> Vec<u8> {
    let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..ROWS * COLS * 3)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x as u8
        })
        .collect()
}

/// The child: records until it is killed (or, should the parent be gone,
/// for a bounded while), reporting each completed chunk on stdout.
fn record_until_killed(path: &str) {
    let options = RecorderOptions {
        chunk_bytes: 64 << 10,
        ..RecorderOptions::default()
    };
    let mut recorder = Recorder::create(path, options).unwrap();
    let mut reported = 0;
    for k in 0..200_000u64 {
        let t = 1_000_000_000 + k * 10_000_000;
        let frame = Frame {
            sensor: SensorId::Left,
            seq: k,
            capture_ns: t,
            receive_ns: t + 1000,
            image: RgbImage::from_vec(ROWS, COLS, noise(k)).unwrap(),
        };
        recorder.image(&frame).unwrap();
        recorder.twist(t, [k as f64, 0.0, 0.0]).unwrap();
        if recorder.completed_chunks() > reported {
            reported = recorder.completed_chunks();
            // One line per completed chunk; println! flushes at the newline.
            println!(
                "completed chunks {reported} messages {}",
                recorder.completed_messages()
            );
        }
    }
    // Never reached while the parent lives: it kills us first.
    std::process::exit(3);
}

#[test]
fn a_recorder_killed_mid_run_leaves_every_completed_chunk() {
    if let Ok(path) = std::env::var(CHILD) {
        record_until_killed(&path);
        return;
    }
    // Cargo's scratch directory for integration tests; one file per run.
    let path = std::path::Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("recording-killed-{}.mcap", std::process::id()));
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", TEST_NAME, "--nocapture", "--test-threads=1"])
        .env(CHILD, &path)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let mut completed = (0u64, 0u64); // chunks, messages in them
    for line in BufReader::new(stdout).lines() {
        let line = line.unwrap();
        let Some(rest) = line.strip_prefix("completed chunks ") else {
            continue; // the harness's own lines
        };
        let (chunks, messages) = rest.split_once(" messages ").unwrap();
        completed = (chunks.parse().unwrap(), messages.parse().unwrap());
        if completed.0 >= KILL_AFTER {
            break;
        }
    }
    // The child is writing its next chunk: kill it there (SIGKILL).
    child.kill().unwrap();
    let status = child.wait().unwrap();
    assert_eq!(
        status.signal(),
        Some(9),
        "the recorder was killed, not ended ({status})"
    );
    assert_eq!(completed.0, KILL_AFTER, "the child reported its chunks");

    let rec = Recording::open(&path).unwrap();
    let recovered = (rec.frames[0].len() + rec.twists.len()) as u64;
    println!(
        "killed after {} chunks holding {} messages: {recovered} messages read back ({})",
        completed.0,
        completed.1,
        rec.truncated.as_deref().unwrap_or("not truncated")
    );
    assert!(
        recovered >= completed.1,
        "{recovered} messages read back, {} were in completed chunks",
        completed.1
    );
    assert!(rec.truncated.is_some(), "a killed recording has no footer");
    // What is read back is the first messages written, intact.
    for (k, frame) in rec.frames[0].iter().enumerate() {
        assert_eq!(frame.image.as_bytes(), &noise(k as u64)[..], "frame {k}");
        assert_eq!(frame.capture_ns, 1_000_000_000 + k as u64 * 10_000_000);
    }
    for (k, twist) in rec.twists.iter().enumerate() {
        assert_eq!(twist.value, [k as f64, 0.0, 0.0], "twist {k}");
    }
    std::fs::remove_file(&path).unwrap();
}

/// The file as the kernel has it (what a SIGKILL leaves), read while the
/// recorder is still open.
#[test]
fn a_filled_chunk_and_an_attachment_are_in_the_file_before_the_next_message() {
    let path = std::path::Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("recording-open-{}.mcap", std::process::id()));
    let options = RecorderOptions {
        chunk_bytes: 64 << 10,
        ..RecorderOptions::default()
    };
    let mut recorder = Recorder::create(&path, options).unwrap();
    let mut written = 0u64;
    // Stop right after the message that fills the third chunk: a recorder
    // that then idles (the robot stopped) must not keep it in memory.
    while recorder.completed_chunks() < 3 {
        let t = 1_000_000_000 + written * 10_000_000;
        let frame = Frame {
            sensor: SensorId::Left,
            seq: written,
            capture_ns: t,
            receive_ns: t,
            image: RgbImage::from_vec(ROWS, COLS, noise(written)).unwrap(),
        };
        recorder.image(&frame).unwrap();
        written += 1;
    }
    assert_eq!(recorder.completed_messages(), written);
    let on_disk = Recording::open(&path).unwrap();
    assert_eq!(
        on_disk.frames[0].len() as u64,
        written,
        "every message written is in the file ({})",
        on_disk.truncated.as_deref().unwrap_or("")
    );
    // The flight log of a fault is in the file as soon as it is attached.
    let json = br#"{"embodiment":"sim:panda","hold":"fault","records":[]}"#;
    recorder.attach_json(5, "flight-log.json", json).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    assert!(
        bytes.windows(json.len()).any(|w| w == json),
        "the attachment is in the file"
    );
    recorder.finish().unwrap();
    let done = Recording::open(&path).unwrap();
    assert!(done.truncated.is_none());
    assert_eq!(done.frames[0].len() as u64, written);
    std::fs::remove_file(&path).unwrap();
}
