//! `tactile record` killed mid-run leaves a file whose complete chunks are
//! still readable, and the reader recovers them.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use tactile::record::Recording;

#[test]
fn a_killed_recorder_leaves_its_complete_chunks_readable() {
    let dir = std::env::temp_dir().join(format!("tactile-record-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("killed.mcap");
    let mut child = Command::new(env!("CARGO_BIN_EXE_tactile"))
        .args([
            "record",
            "--out",
            path.to_str().unwrap(),
            "--seconds",
            "120",
            "--rate",
            "30",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Wait for a few 4 MiB chunks to reach the disk, then SIGKILL it.
    let start = Instant::now();
    while std::fs::metadata(&path).map_or(0, |m| m.len()) < 12 << 20 {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "the recorder wrote too little"
        );
        assert!(
            child.try_wait().unwrap().is_none(),
            "the recorder exited early"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let recording = Recording::open(&path).unwrap();
    let why = recording
        .truncated
        .clone()
        .expect("a killed recording is marked truncated");
    let (left, right) = (recording.frames[0].len(), recording.frames[1].len());
    assert!(
        left >= 10 && right + 1 >= left,
        "recovered {left} left and {right} right frames ({why})"
    );
    assert_eq!(recording.bases[0].len(), 1);
    assert!(!recording.twists.is_empty());
    // Every recovered frame is whole and in order.
    for w in recording.frames[0].windows(2) {
        assert!(w[1].capture_ns > w[0].capture_ns);
        assert_eq!(w[1].image.size(), (320, 427));
    }
    let _ = std::fs::remove_dir_all(&dir);
}
