//! The MCAP recording reader on arbitrary bytes: it may refuse them, or
//! return what it could read, but never panic or hang.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(recording) = tactile::record::Recording::from_bytes(data, "fuzz") {
        // Whatever was read is consistent.
        let size = recording.image_size();
        for f in recording.frames.iter().chain(&recording.bases).flatten() {
            assert_eq!(Some(f.image.size()), size);
        }
    }
});
