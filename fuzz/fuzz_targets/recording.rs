//! The MCAP recording reader on arbitrary bytes: it may refuse them, or
//! return what it could read, but never panic or hang, and never go past
//! its limits. Read twice: under the default ReadLimits, and under tight
//! ones (chunks of 64 KiB, images of 64 pixels a side, 1 MiB decoded), so
//! inputs reach the limit checks and what passes them is checked against
//! them.
#![no_main]

use libfuzzer_sys::fuzz_target;
use tactile::record::{ReadLimits, Recording};

const TIGHT: ReadLimits = ReadLimits {
    max_chunk_bytes: 64 << 10,
    max_image_side: 64,
    decoded_bytes_per_file_byte: 0,
    min_decoded_bytes: 1 << 20,
};

fn check(recording: &Recording, limits: &ReadLimits) {
    // Whatever was read is consistent, and within the limits.
    let size = recording.image_size();
    for f in recording.frames.iter().chain(&recording.bases).flatten() {
        assert_eq!(Some(f.image.size()), size);
        let (rows, cols) = f.image.size();
        let side = limits.max_image_side as usize;
        assert!((1..=side).contains(&rows) && (1..=side).contains(&cols));
    }
}

fuzz_target!(|data: &[u8]| {
    for limits in [ReadLimits::default(), TIGHT] {
        if let Ok(recording) = Recording::from_bytes_with(data, "fuzz", &limits) {
            check(&recording, &limits);
        }
    }
});
