//! OMG CDR (XCDR1, little endian) as ROS 2 serialises messages: a 4-byte
//! encapsulation header, then fields aligned to their size relative to the
//! end of that header; strings as a u32 length counting a final NUL.

use crate::error::{Error, Result};

/// The encapsulation header of little-endian plain CDR.
const HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Writes one message into a reusable buffer.
#[derive(Debug, Default)]
pub(crate) struct CdrWriter {
    buf: Vec<u8>,
}

impl CdrWriter {
    /// Starts a message (keeps the buffer's capacity).
    pub(crate) fn start(&mut self) -> &mut Self {
        self.buf.clear();
        self.buf.extend_from_slice(&HEADER);
        self
    }

    fn align(&mut self, n: usize) {
        let offset = self.buf.len() - HEADER.len();
        let pad = (n - offset % n) % n;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    pub(crate) fn u8(&mut self, v: u8) -> &mut Self {
        self.buf.push(v);
        self
    }

    pub(crate) fn u32(&mut self, v: u32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    pub(crate) fn i32(&mut self, v: i32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    pub(crate) fn f64(&mut self, v: f64) -> &mut Self {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    pub(crate) fn string(&mut self, s: &str) -> &mut Self {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
        self
    }

    pub(crate) fn bytes(&mut self, data: &[u8]) -> &mut Self {
        self.u32(data.len() as u32);
        self.buf.extend_from_slice(data);
        self
    }

    pub(crate) fn finish(&self) -> &[u8] {
        &self.buf
    }
}

/// Reads one message, every access bounds-checked.
pub(crate) struct CdrReader<'a> {
    data: &'a [u8],
    pos: usize,
    what: &'static str,
}

impl<'a> CdrReader<'a> {
    pub(crate) fn new(data: &'a [u8], what: &'static str) -> Result<Self> {
        match data.get(..4) {
            Some([0x00, 0x01, _, _]) => Ok(CdrReader { data, pos: 4, what }),
            Some([0x00, 0x00, _, _]) => Err(Error::invalid(
                what,
                "big-endian CDR is not supported".to_string(),
            )),
            _ => Err(Error::invalid(
                what,
                "not a CDR message (no encapsulation header)".to_string(),
            )),
        }
    }

    fn short(&self, need: usize) -> Error {
        Error::invalid(
            self.what,
            format!(
                "message ends at byte {} but a field needs {need} more",
                self.data.len()
            ),
        )
    }

    fn take(&mut self, n: usize, align: usize) -> Result<&'a [u8]> {
        let offset = self.pos - 4;
        let start = self.pos + (align - offset % align) % align;
        let end = start.checked_add(n).ok_or_else(|| self.short(n))?;
        let slice = self.data.get(start..end).ok_or_else(|| self.short(n))?;
        self.pos = end;
        Ok(slice)
    }

    pub(crate) fn u8(&mut self) -> Result<u8> {
        Ok(self.take(1, 1)?[0])
    }

    pub(crate) fn u32(&mut self) -> Result<u32> {
        let b = self.take(4, 4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    pub(crate) fn i32(&mut self) -> Result<i32> {
        Ok(self.u32()? as i32)
    }

    pub(crate) fn f64(&mut self) -> Result<f64> {
        let b = self.take(8, 8)?;
        Ok(f64::from_le_bytes(b.try_into().unwrap_or([0; 8])))
    }

    pub(crate) fn string(&mut self) -> Result<&'a str> {
        let len = self.u32()? as usize;
        let raw = self.take(len, 1)?;
        let text = raw.strip_suffix(&[0]).unwrap_or(raw);
        std::str::from_utf8(text)
            .map_err(|_| Error::invalid(self.what, "a string is not UTF-8".to_string()))
    }

    pub(crate) fn bytes(&mut self) -> Result<&'a [u8]> {
        let len = self.u32()? as usize;
        self.take(len, 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_round_trip_with_alignment() {
        let mut w = CdrWriter::default();
        w.start()
            .u8(7)
            .f64(1.5)
            .string("rgb8")
            .u8(1)
            .u32(9)
            .bytes(&[1, 2, 3])
            .i32(-4);
        // u8 at 0, f64 aligned to 8, string length at 16.
        assert_eq!(&w.finish()[..4], &HEADER);
        assert_eq!(w.finish()[4], 7);
        assert_eq!(&w.finish()[12..20], &1.5f64.to_le_bytes());
        let mut r = CdrReader::new(w.finish(), "test").unwrap();
        assert_eq!(r.u8().unwrap(), 7);
        assert_eq!(r.f64().unwrap(), 1.5);
        assert_eq!(r.string().unwrap(), "rgb8");
        assert_eq!(r.u8().unwrap(), 1);
        assert_eq!(r.u32().unwrap(), 9);
        assert_eq!(r.bytes().unwrap(), &[1, 2, 3]);
        assert_eq!(r.i32().unwrap(), -4);
        assert!(r.u8().is_err(), "reading past the end is an error");
    }

    #[test]
    fn garbage_is_an_error_not_a_panic() {
        assert!(CdrReader::new(&[1, 2], "x").is_err());
        let mut r = CdrReader::new(&[0, 1, 0, 0, 0xff, 0xff, 0xff, 0xff], "x").unwrap();
        assert!(r.bytes().is_err(), "a huge length is refused");
    }
}
