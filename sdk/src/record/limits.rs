//! The bounds a reader holds a recording to before it allocates or loops,
//! and the bounds the recorder keeps so that what it writes always reads
//! back under the default ones (docs/src/recording-format.md, "Limits").

/// Largest `chunk_bytes` a [`super::RecorderOptions`] may ask for: 8 MiB.
pub const MAX_RECORDER_CHUNK_BYTES: u64 = 8 << 20;

/// Largest message the recorder writes: 16 MiB of CDR (an RGB image of
/// about 5.5 million pixels; a GelSlim frame is 410 KB). A chunk is closed
/// after the message that fills it, so the recorder's chunks hold less than
/// `MAX_RECORDER_CHUNK_BYTES + MAX_RECORDER_MESSAGE_BYTES` (24 MiB).
pub const MAX_RECORDER_MESSAGE_BYTES: u64 = 16 << 20;

/// What a reader accepts. Every field that sizes an allocation or a loop is
/// checked against these before it is used; a file that asks for more is
/// refused with a [`crate::ErrorKind::Decode`] error that names the field,
/// the figure and the limit.
///
/// The defaults read everything libtactile's recorder writes (a small
/// multiple of it) and hold a hostile file to a bounded amount of memory
/// and work; raise them to read files of other writers that chunk larger.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReadLimits {
    /// Largest uncompressed chunk, in bytes, checked against the size the
    /// chunk header claims before anything is decompressed (and a chunk
    /// that decompresses to more than it claims is refused). Default
    /// 32 MiB: eight times the recorder's default 4 MiB chunks, and more
    /// than the 24 MiB it ever writes.
    pub max_chunk_bytes: u64,
    /// Largest side (rows, or columns) of a recorded image. Default 8192.
    pub max_image_side: u32,
    /// All that a file decodes to (its chunks decompressed, plus its
    /// compressed images decoded) may reach this many bytes per byte of the
    /// file, or `min_decoded_bytes`, whichever is more; each chunk is
    /// checked before it is decompressed. Default 64.
    pub decoded_bytes_per_file_byte: u64,
    /// The decoded budget of a small file. Default 256 MiB (a few seconds
    /// of raw GelSlim pairs).
    pub min_decoded_bytes: u64,
}

impl Default for ReadLimits {
    fn default() -> Self {
        ReadLimits {
            max_chunk_bytes: 32 << 20,
            max_image_side: 8192,
            decoded_bytes_per_file_byte: 64,
            min_decoded_bytes: 256 << 20,
        }
    }
}

impl ReadLimits {
    /// What a file of `file_bytes` may decode to in all.
    pub fn decoded_budget(&self, file_bytes: usize) -> u64 {
        (file_bytes as u64)
            .saturating_mul(self.decoded_bytes_per_file_byte)
            .max(self.min_decoded_bytes)
    }
}
