//! A small MCAP reader of our own: every length the file states is checked
//! against what is there before anything is allocated or sliced, and every
//! chunk's claimed size against the [`ReadLimits`] before it is
//! decompressed, so a damaged or hostile file gives an error or its
//! readable prefix, never a panic or a huge allocation. (The mcap crate,
//! which writes our files, panicked and tried to allocate 4 GiB on inputs
//! the fuzzer made.) Records are handed on one at a time as they are
//! parsed, never collected.
//!
//! It reads what a recording needs: schemas, channels and messages, at the
//! top level or in chunks compressed with zstd, lz4 or nothing; every
//! other record is skipped.

use std::borrow::Cow;
use std::collections::HashMap;
use std::io::Read;

use super::ReadLimits;

const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// A channel: its topic, the schema name, the message encoding.
#[derive(Debug, Clone)]
pub(crate) struct Channel {
    pub(crate) topic: String,
    pub(crate) schema: String,
    pub(crate) encoding: String,
}

/// A message with its channel id.
pub(crate) struct Message<'a> {
    pub(crate) channel: u16,
    pub(crate) sequence: u32,
    pub(crate) log_time: u64,
    pub(crate) data: &'a [u8],
}

/// Why reading stopped: the end of the data, or damage at a byte offset.
pub(crate) enum Stop {
    End,
    Damaged(String),
}

/// Bounds-checked little-endian fields of one record body.
struct Fields<'a> {
    data: &'a [u8],
    at: usize,
}

impl<'a> Fields<'a> {
    fn new(data: &'a [u8]) -> Self {
        Fields { data, at: 0 }
    }
    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        let end = self.at.checked_add(n)?;
        let s = self.data.get(self.at..end)?;
        self.at = end;
        Some(s)
    }
    fn u16(&mut self) -> Option<u16> {
        self.take(2).map(|b| u16::from_le_bytes([b[0], b[1]]))
    }
    fn u32(&mut self) -> Option<u32> {
        self.take(4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn u64(&mut self) -> Option<u64> {
        self.take(8)
            .map(|b| u64::from_le_bytes(b.try_into().unwrap_or([0; 8])))
    }
    fn string(&mut self) -> Option<String> {
        let n = self.u32()? as usize;
        self.take(n)
            .map(|b| String::from_utf8_lossy(b).into_owned())
    }
    fn rest(&mut self) -> &'a [u8] {
        let s = &self.data[self.at.min(self.data.len())..];
        self.at = self.data.len();
        s
    }
}

/// Reads `bytes`: calls `on_message` for every message in file order and
/// says why reading stopped. Chunks may decompress to `budget` bytes in
/// all, each to `limits.max_chunk_bytes`; a chunk over either is an error
/// (not a damaged prefix: the file asks for more than it may have).
pub(crate) fn read(
    bytes: &[u8],
    limits: &ReadLimits,
    budget: u64,
    mut on_message: impl FnMut(&HashMap<u16, Channel>, Message<'_>) -> Result<(), String>,
) -> Result<Stop, String> {
    if bytes.get(..8) != Some(&MAGIC[..]) {
        return Err("not an MCAP file (no magic)".into());
    }
    let mut schemas: HashMap<u16, String> = HashMap::new();
    let mut channels: HashMap<u16, Channel> = HashMap::new();
    let mut at = 8usize;
    let mut decompressed = 0u64;
    loop {
        let mut head = Fields::new(&bytes[at.min(bytes.len())..]);
        let (Some(op), Some(len)) = (head.take(1).map(|b| b[0]), head.u64()) else {
            return Ok(if at >= bytes.len() {
                Stop::End
            } else {
                Stop::Damaged(format!("cut inside a record header at byte {at}"))
            });
        };
        let Some(body) = usize::try_from(len).ok().and_then(|n| head.take(n)) else {
            return Ok(Stop::Damaged(format!(
                "a record at byte {at} claims {len} bytes, the file ends first"
            )));
        };
        let next = at + 9 + body.len();
        match op {
            0x0F | 0x02 => return Ok(Stop::End), // data end, footer
            0x06 => {
                let chunk = match Chunk::parse(body) {
                    Ok(c) => c,
                    Err(e) => return Ok(Stop::Damaged(format!("chunk at byte {at}: {e}"))),
                };
                // The limits come before any allocation the chunk sizes.
                if chunk.uncompressed > limits.max_chunk_bytes {
                    return Err(format!(
                        "chunk at byte {at} claims {} bytes uncompressed, over the limit of {} \
                         (ReadLimits::max_chunk_bytes)",
                        chunk.uncompressed, limits.max_chunk_bytes
                    ));
                }
                if decompressed.saturating_add(chunk.uncompressed) > budget {
                    return Err(format!(
                        "chunk at byte {at} would bring the file's decompressed bytes to {}, over \
                         its budget of {budget} (ReadLimits::decoded_bytes_per_file_byte, \
                         min_decoded_bytes)",
                        decompressed.saturating_add(chunk.uncompressed)
                    ));
                }
                let records = match chunk.decompress() {
                    Ok(r) => r,
                    Err(e) => return Ok(Stop::Damaged(format!("chunk at byte {at}: {e}"))),
                };
                decompressed += chunk.uncompressed;
                if let Err(e) = records_in(&records, &mut schemas, &mut channels, &mut on_message) {
                    return Ok(Stop::Damaged(format!("chunk at byte {at}: {e}")));
                }
            }
            _ => {
                if let Err(e) = apply(op, body, &mut schemas, &mut channels, &mut on_message) {
                    return Ok(Stop::Damaged(format!("record at byte {at}: {e}")));
                }
            }
        }
        at = next;
    }
}

/// A chunk record's header, and its records still compressed.
struct Chunk<'a> {
    uncompressed: u64,
    crc: u32,
    compression: String,
    data: &'a [u8],
}

impl<'a> Chunk<'a> {
    fn parse(body: &'a [u8]) -> Result<Self, String> {
        let mut f = Fields::new(body);
        let (_start, _end) = (f.u64(), f.u64());
        let uncompressed = f.u64().ok_or("short chunk header")?;
        let crc = f.u32().ok_or("short chunk header")?;
        let compression = f.string().ok_or("short chunk header")?;
        let len = f.u64().ok_or("short chunk header")?;
        let data = usize::try_from(len)
            .ok()
            .and_then(|n| f.take(n))
            .ok_or("chunk records longer than the chunk")?;
        Ok(Chunk {
            uncompressed,
            crc,
            compression,
            data,
        })
    }

    /// The records, decompressed into a buffer of the claimed size (which
    /// the caller has held to its limits): a stream that decompresses to
    /// more, or to less, is refused.
    fn decompress(&self) -> Result<Cow<'a, [u8]>, String> {
        let uncompressed = self.uncompressed;
        let size = usize::try_from(uncompressed).map_err(|_| "chunk too large".to_string())?;
        let out = match self.compression.as_str() {
            "" if self.data.len() as u64 == uncompressed => Cow::Borrowed(self.data),
            "" => Vec::new().into(), // the length check below refuses it
            "zstd" => zstd::bulk::decompress(self.data, size)
                .map_err(|e| {
                    format!("zstd: {e} (the header claims {uncompressed} bytes uncompressed)")
                })?
                .into(),
            "lz4" => {
                let mut out = Vec::with_capacity(size);
                let mut decoder = lz4::Decoder::new(self.data).map_err(|e| format!("lz4: {e}"))?;
                (&mut decoder)
                    .take(uncompressed)
                    .read_to_end(&mut out)
                    .map_err(|e| format!("lz4: {e}"))?;
                // A stream that holds more than its claim is refused too.
                if decoder.read(&mut [0u8]).map_err(|e| format!("lz4: {e}"))? > 0 {
                    return Err(format!(
                        "lz4: decompresses to more than the {uncompressed} bytes the header claims"
                    ));
                }
                out.into()
            }
            other => return Err(format!("unknown compression {other:?}")),
        };
        if out.len() as u64 != uncompressed {
            return Err(format!(
                "{} to {} bytes, the header says {uncompressed}",
                if self.compression.is_empty() {
                    "uncompressed records come"
                } else {
                    "decompressed"
                },
                if self.compression.is_empty() {
                    self.data.len()
                } else {
                    out.len()
                }
            ));
        }
        // The CRC-32 of the uncompressed records (0: not computed). Damage in
        // a stored (incompressible) block decompresses without complaint: only
        // this sees it.
        let actual = crc32fast::hash(&out);
        if self.crc != 0 && actual != self.crc {
            return Err(format!(
                "records fail their CRC (0x{actual:08x}, the header says 0x{:08x})",
                self.crc
            ));
        }
        Ok(out)
    }
}

/// Applies the records of a decompressed chunk one at a time, as they are
/// parsed.
fn records_in(
    data: &[u8],
    schemas: &mut HashMap<u16, String>,
    channels: &mut HashMap<u16, Channel>,
    on_message: &mut impl FnMut(&HashMap<u16, Channel>, Message<'_>) -> Result<(), String>,
) -> Result<(), String> {
    let mut f = Fields::new(data);
    while f.at < data.len() {
        let op = f.take(1).ok_or("cut record")?[0];
        let len = f.u64().ok_or("cut record header")?;
        let body = usize::try_from(len)
            .ok()
            .and_then(|n| f.take(n))
            .ok_or_else(|| format!("a record claims {len} bytes"))?;
        apply(op, body, schemas, channels, on_message)?;
    }
    Ok(())
}

/// Applies one record.
fn apply(
    op: u8,
    body: &[u8],
    schemas: &mut HashMap<u16, String>,
    channels: &mut HashMap<u16, Channel>,
    on_message: &mut impl FnMut(&HashMap<u16, Channel>, Message<'_>) -> Result<(), String>,
) -> Result<(), String> {
    let mut f = Fields::new(body);
    match op {
        0x03 => {
            let id = f.u16().ok_or("short schema")?;
            let name = f.string().ok_or("short schema")?;
            schemas.insert(id, name);
        }
        0x04 => {
            let id = f.u16().ok_or("short channel")?;
            let schema = f.u16().ok_or("short channel")?;
            let topic = f.string().ok_or("short channel")?;
            let encoding = f.string().ok_or("short channel")?;
            let schema = schemas.get(&schema).cloned().unwrap_or_default();
            channels.insert(
                id,
                Channel {
                    topic,
                    schema,
                    encoding,
                },
            );
        }
        0x05 => {
            let channel = f.u16().ok_or("short message")?;
            let sequence = f.u32().ok_or("short message")?;
            let log_time = f.u64().ok_or("short message")?;
            let _publish = f.u64().ok_or("short message")?;
            let data = f.rest();
            if !channels.contains_key(&channel) {
                return Err(format!("message on unknown channel {channel}"));
            }
            on_message(
                channels,
                Message {
                    channel,
                    sequence,
                    log_time,
                    data,
                },
            )?;
        }
        _ => {}
    }
    Ok(())
}
