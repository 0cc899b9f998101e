//! A small MCAP reader of our own: every length the file states is checked
//! against what is there before anything is allocated or sliced, so a
//! damaged or hostile file gives an error or its readable prefix, never a
//! panic or a huge allocation. (The mcap crate, which writes our files,
//! panicked and tried to allocate 4 GiB on inputs the fuzzer made.)
//!
//! It reads what a recording needs: schemas, channels and messages, at the
//! top level or in chunks compressed with zstd, lz4 or nothing; every
//! other record is skipped.

use std::collections::HashMap;
use std::io::Read;

const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
/// Largest uncompressed chunk accepted (the recorder writes 4 MiB ones).
const MAX_CHUNK_BYTES: u64 = 1 << 30;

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
/// returns the channels seen and why reading stopped.
pub(crate) fn read(
    bytes: &[u8],
    mut on_message: impl FnMut(&HashMap<u16, Channel>, Message<'_>) -> Result<(), String>,
) -> Result<(HashMap<u16, Channel>, Stop), String> {
    if bytes.get(..8) != Some(&MAGIC[..]) {
        return Err("not an MCAP file (no magic)".into());
    }
    let mut schemas: HashMap<u16, String> = HashMap::new();
    let mut channels: HashMap<u16, Channel> = HashMap::new();
    let mut at = 8usize;
    loop {
        let mut head = Fields::new(&bytes[at.min(bytes.len())..]);
        let (Some(op), Some(len)) = (head.take(1).map(|b| b[0]), head.u64()) else {
            return Ok((
                channels,
                if at >= bytes.len() {
                    Stop::End
                } else {
                    Stop::Damaged(format!("cut inside a record header at byte {at}"))
                },
            ));
        };
        let Some(body) = usize::try_from(len).ok().and_then(|n| head.take(n)) else {
            return Ok((
                channels,
                Stop::Damaged(format!(
                    "a record at byte {at} claims {len} bytes, the file ends first"
                )),
            ));
        };
        let next = at + 9 + body.len();
        match op {
            0x0F | 0x02 => return Ok((channels, Stop::End)), // data end, footer
            0x06 => {
                let records = match chunk_records(body) {
                    Ok(r) => r,
                    Err(e) => {
                        return Ok((channels, Stop::Damaged(format!("chunk at byte {at}: {e}"))));
                    }
                };
                if let Err(e) = records_in(&records, &mut schemas, &mut channels, &mut on_message) {
                    return Ok((channels, Stop::Damaged(format!("chunk at byte {at}: {e}"))));
                }
            }
            _ => {
                let one = [(op, body)];
                if let Err(e) = apply(&one, &mut schemas, &mut channels, &mut on_message) {
                    return Ok((channels, Stop::Damaged(format!("record at byte {at}: {e}"))));
                }
            }
        }
        at = next;
    }
}

/// The decompressed records of a chunk body.
fn chunk_records(body: &[u8]) -> Result<Vec<u8>, String> {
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
    if uncompressed > MAX_CHUNK_BYTES {
        return Err(format!("claims {uncompressed} bytes uncompressed"));
    }
    let out = match compression.as_str() {
        "" => data.to_vec(),
        "zstd" => {
            zstd::bulk::decompress(data, uncompressed as usize).map_err(|e| format!("zstd: {e}"))?
        }
        "lz4" => {
            let mut out = Vec::with_capacity(uncompressed as usize);
            lz4::Decoder::new(data)
                .map_err(|e| format!("lz4: {e}"))?
                .take(uncompressed)
                .read_to_end(&mut out)
                .map_err(|e| format!("lz4: {e}"))?;
            out
        }
        other => return Err(format!("unknown compression {other:?}")),
    };
    if out.len() as u64 != uncompressed {
        return Err(format!(
            "decompressed to {} bytes, the header says {uncompressed}",
            out.len()
        ));
    }
    // The CRC-32 of the uncompressed records (0: not computed). Damage in
    // a stored (incompressible) block decompresses without complaint: only
    // this sees it.
    let actual = crc32fast::hash(&out);
    if crc != 0 && actual != crc {
        return Err(format!(
            "records fail their CRC (0x{actual:08x}, the header says 0x{crc:08x})"
        ));
    }
    Ok(out)
}

fn records_in(
    data: &[u8],
    schemas: &mut HashMap<u16, String>,
    channels: &mut HashMap<u16, Channel>,
    on_message: &mut impl FnMut(&HashMap<u16, Channel>, Message<'_>) -> Result<(), String>,
) -> Result<(), String> {
    let mut f = Fields::new(data);
    let mut list = Vec::new();
    while f.at < data.len() {
        let op = f.take(1).ok_or("cut record")?[0];
        let len = f.u64().ok_or("cut record header")?;
        let body = usize::try_from(len)
            .ok()
            .and_then(|n| f.take(n))
            .ok_or_else(|| format!("a record claims {len} bytes"))?;
        list.push((op, body));
    }
    apply(&list, schemas, channels, on_message)
}

fn apply(
    records: &[(u8, &[u8])],
    schemas: &mut HashMap<u16, String>,
    channels: &mut HashMap<u16, Channel>,
    on_message: &mut impl FnMut(&HashMap<u16, Channel>, Message<'_>) -> Result<(), String>,
) -> Result<(), String> {
    for &(op, body) in records {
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
    }
    Ok(())
}
