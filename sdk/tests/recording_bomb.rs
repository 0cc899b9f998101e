//! Decompression bombs: small, valid MCAP files whose zstd chunks claim, or
//! decompress to, far more than a recording holds. The reader refuses each
//! with an error naming the limit, and its peak Rust heap while doing so
//! stays under 64 MiB, as a counting global allocator measures it.
//!
//! One `#[test]` (so nothing else allocates while it measures), in its own
//! binary (so the allocator counts only here). What is measured is Rust's
//! global allocator: the reader's buffers, vectors and maps. zstd's own
//! context is C `malloc` (a few hundred KB), outside the count.
#![cfg(feature = "record")]
#![allow(unsafe_code)] // a GlobalAlloc is unsafe to implement

use std::alloc::{GlobalAlloc, Layout, System};
use std::io::Write;
use std::sync::atomic::{AtomicUsize, Ordering};

use tactile::ErrorKind;
use tactile::record::{ReadLimits, Recording};

/// Counts live bytes and their high-water mark.
struct PeakCounting;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

fn grew(bytes: usize) {
    let live = LIVE.fetch_add(bytes, Ordering::Relaxed) + bytes;
    PEAK.fetch_max(live, Ordering::Relaxed);
}

// SAFETY: every call forwards to the system allocator with the caller's
// arguments unchanged; counting touches only atomics.
unsafe impl GlobalAlloc for PeakCounting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        grew(layout.size());
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        grew(layout.size());
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // Counted as the new block arriving before the old one leaves, as
        // a moving realloc holds both.
        grew(new_size);
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: PeakCounting = PeakCounting;

/// Runs `f`; returns its result and the most heap it held above what was
/// live when it started.
fn peak_during<R>(f: impl FnOnce() -> R) -> (R, usize) {
    let base = LIVE.load(Ordering::SeqCst);
    PEAK.store(base, Ordering::SeqCst);
    let r = f();
    (r, PEAK.load(Ordering::SeqCst) - base)
}

const MIB: usize = 1 << 20;
const GIB: u64 = 1 << 30;

fn string(out: &mut Vec<u8>, s: &str) {
    out.extend_from_slice(&(s.len() as u32).to_le_bytes());
    out.extend_from_slice(s.as_bytes());
}

fn record(out: &mut Vec<u8>, op: u8, body: &[u8]) {
    out.push(op);
    out.extend_from_slice(&(body.len() as u64).to_le_bytes());
    out.extend_from_slice(body);
}

/// A chunk's records, zstd-compressed as they are generated (never held
/// uncompressed): a schema, a channel on a topic readers ignore, and
/// messages of zeros (each `message_bytes` of CDR) that bring the records
/// to exactly `total` bytes. Returns (compressed, total, CRC-32, messages).
fn padding_records(total: u64, message_bytes: usize) -> (Vec<u8>, u64, u32, u64) {
    struct Both {
        zstd: zstd::stream::Encoder<'static, Vec<u8>>,
        crc: crc32fast::Hasher,
        written: u64,
    }
    impl Both {
        fn put(&mut self, bytes: &[u8]) {
            self.zstd.write_all(bytes).unwrap();
            self.crc.update(bytes);
            self.written += bytes.len() as u64;
        }
    }
    let mut out = Both {
        zstd: zstd::stream::Encoder::new(Vec::new(), 3).unwrap(),
        crc: crc32fast::Hasher::new(),
        written: 0,
    };
    let mut head = Vec::new();
    let mut body = 1u16.to_le_bytes().to_vec();
    string(&mut body, "std_msgs/msg/Empty");
    string(&mut body, "ros2msg");
    body.extend_from_slice(&0u32.to_le_bytes());
    record(&mut head, 0x03, &body);
    let mut body = [1u16.to_le_bytes(), 1u16.to_le_bytes()].concat();
    string(&mut body, "/bomb/padding");
    string(&mut body, "cdr");
    body.extend_from_slice(&0u32.to_le_bytes()); // no metadata
    record(&mut head, 0x04, &body);
    out.put(&head);
    let zeros = vec![0u8; 1 << 16];
    let overhead = 9 + 2 + 4 + 8 + 8;
    let mut sequence = 0u32;
    while out.written < total {
        let left = total - out.written;
        let payload = if left >= (2 * (overhead + message_bytes)) as u64 {
            message_bytes
        } else {
            (left - overhead as u64) as usize // the last message fills it
        };
        let mut header = vec![0x05];
        header.extend_from_slice(&((payload + overhead - 9) as u64).to_le_bytes());
        header.extend_from_slice(&1u16.to_le_bytes());
        header.extend_from_slice(&sequence.to_le_bytes());
        header.extend_from_slice(&u64::from(sequence).to_le_bytes());
        header.extend_from_slice(&u64::from(sequence).to_le_bytes());
        header.extend_from_slice(&[0, 1, 0, 0]); // CDR encapsulation
        out.put(&header);
        let mut rest = payload - 4;
        while rest > 0 {
            let n = rest.min(zeros.len());
            out.put(&zeros[..n]);
            rest -= n;
        }
        sequence += 1;
    }
    assert_eq!(out.written, total);
    let crc = out.crc.finalize();
    (out.zstd.finish().unwrap(), total, crc, u64::from(sequence))
}

/// A chunk record whose header claims `claimed` uncompressed bytes.
fn chunk(compressed: &[u8], claimed: u64, crc: u32) -> Vec<u8> {
    let mut body = Vec::new();
    body.extend_from_slice(&0u64.to_le_bytes());
    body.extend_from_slice(&0u64.to_le_bytes());
    body.extend_from_slice(&claimed.to_le_bytes());
    body.extend_from_slice(&crc.to_le_bytes());
    string(&mut body, "zstd");
    body.extend_from_slice(&(compressed.len() as u64).to_le_bytes());
    body.extend_from_slice(compressed);
    let mut out = Vec::new();
    record(&mut out, 0x06, &body);
    out
}

/// A complete MCAP file around `chunks`: magic, header, the chunks, data
/// end, footer, magic (no summary, which readers may do without).
fn mcap(chunks: &[Vec<u8>]) -> Vec<u8> {
    let magic = b"\x89MCAP0\r\n";
    let mut out = magic.to_vec();
    let mut header = Vec::new();
    string(&mut header, "ros2");
    string(&mut header, "bomb");
    record(&mut out, 0x01, &header);
    for c in chunks {
        out.extend_from_slice(c);
    }
    record(&mut out, 0x0F, &0u32.to_le_bytes());
    record(&mut out, 0x02, &[0u8; 20]);
    out.extend_from_slice(magic);
    out
}

#[test]
fn decompression_bombs_are_refused_within_64_mib() {
    // 1. A 40 KB file whose one chunk claims, and holds, 1 GiB.
    let (gib, total, crc, _) = padding_records(GIB, MIB);
    let bomb = mcap(&[chunk(&gib, total, crc)]);
    assert!(
        (20_000..64_000).contains(&bomb.len()),
        "the bomb is {} bytes",
        bomb.len()
    );
    let (result, peak) = peak_during(|| Recording::from_bytes(&bomb, "bomb.mcap"));
    let err = result.unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Decode, "{err}");
    let text = err.to_string();
    assert!(
        text.contains("bomb.mcap")
            && text.contains("claims 1073741824 bytes uncompressed")
            && text.contains("over the limit of 33554432 (ReadLimits::max_chunk_bytes)"),
        "{text}"
    );
    println!(
        "1 GiB claimed by a {} byte file: peak heap {} bytes: {text}",
        bomb.len(),
        peak
    );
    assert!(peak < 64 * MIB, "peak heap {peak} bytes");

    // 2. The same records under a header that claims 1 MiB: the stream
    //    decompresses to more than its claim and is refused there, never
    //    past the claimed buffer.
    let liar = mcap(&[chunk(&gib, MIB as u64, crc)]);
    let (result, peak) = peak_during(|| Recording::from_bytes(&liar, "liar.mcap"));
    let err = result.unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Decode, "{err}");
    let text = err.to_string();
    assert!(
        text.contains("liar.mcap")
            && text.contains("zstd")
            && text.contains("claims 1048576 bytes uncompressed"),
        "{text}"
    );
    println!("1 GiB under a 1 MiB claim: peak heap {peak} bytes");
    assert!(peak < 64 * MIB, "peak heap {peak} bytes");

    // 3. Many chunks each within the chunk limit (16 MiB), 320 MiB in all
    //    from a few KB: the file's decoded budget (256 MiB for a small
    //    file) refuses the chunk that would pass it, before decompressing
    //    it.
    let (part, total, crc, per_chunk) = padding_records(16 * MIB as u64, MIB);
    let one = chunk(&part, total, crc);
    let many = mcap(&vec![one; 20]);
    assert!(many.len() < 64_000, "{} bytes", many.len());
    let (result, peak) = peak_during(|| Recording::from_bytes(&many, "many.mcap"));
    let err = result.unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains("bring the file's decompressed bytes to 285212672")
            && text.contains("budget of 268435456"),
        "{text}"
    );
    println!(
        "20 chunks of 16 MiB in {} bytes: peak heap {peak} bytes",
        many.len()
    );
    assert!(peak < 64 * MIB, "peak heap {peak} bytes");

    // And the limits are the caller's: raised, the 16 MiB chunks read
    // (their messages are on a topic recordings ignore).
    let generous = ReadLimits {
        min_decoded_bytes: 400 * MIB as u64,
        ..ReadLimits::default()
    };
    let rec = Recording::from_bytes_with(&many, "many.mcap", &generous).unwrap();
    assert_eq!(rec.ignored_messages, 20 * per_chunk);
    assert!(rec.truncated.is_none());
    // Lowered, a chunk of the size the recorder writes is refused.
    let strict = ReadLimits {
        max_chunk_bytes: 8 * MIB as u64,
        ..ReadLimits::default()
    };
    let err = Recording::from_bytes_with(&many, "many.mcap", &strict).unwrap_err();
    assert!(
        err.to_string()
            .contains("claims 16777216 bytes uncompressed, over the limit of 8388608"),
        "{err}"
    );
}
