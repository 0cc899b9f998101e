//! Marlin's line protocol, pure: framing of numbered, checksummed lines,
//! the commands the adapter sends, and the classification of the
//! firmware's answers. No I/O, no clock; the framing writes into buffers
//! the caller owns, so a warm tick allocates nothing.
//!
//! The wire itself (which answer means what) is described in the
//! [module docs](super#the-wire-marlin).

use std::fmt::Write as _;
use std::io::Write as _;

/// Longest line the reader keeps, bytes; longer lines are dropped.
pub const MAX_LINE: usize = 256;

/// The handshake: reset the line numbering to 0 (itself sent as line 0).
pub const HANDSHAKE: &str = "M110 N0";
/// Relative moves from now on.
pub const RELATIVE: &str = "G91";
/// Report the position.
pub const POSITION: &str = "M114";
/// Report the firmware and its capabilities (`Cap:NAME:0|1` lines).
pub const CAPABILITIES: &str = "M115";
/// Wait until every move is finished.
pub const FINISH_MOVES: &str = "M400";
/// Quick stop: drop the planned moves, stop the steppers at once (the
/// board stays up). Acted on as its bytes arrive with Marlin's emergency
/// parser; without it, when it reaches the front of the command queue.
pub const QUICK_STOP: &str = "M410";
/// Emergency stop, sent unnumbered; the board then needs a reset. Like
/// `M410`, immediate only with the emergency parser.
pub const EMERGENCY_STOP: &[u8] = b"M112\n";
/// The last resort when the link broke: both stops, unnumbered, in one write.
pub const LAST_RESORT: &[u8] = b"M410\nM112\n";

/// Marlin's checksum: the XOR of every byte of `N<n> <command>`.
pub fn checksum(bytes: &[u8]) -> u8 {
    bytes.iter().fold(0, |c, b| c ^ b)
}

/// `N<n> <command>*<checksum>` (without the line end).
pub fn numbered_line(n: u64, command: &str) -> String {
    let mut out = Vec::with_capacity(command.len() + 24);
    frame(&mut out, n, command);
    out.pop(); // the '\n'
    // Only ASCII digits and the command's bytes went in.
    String::from_utf8_lossy(&out).into_owned()
}

/// How many decimal digits `v` has.
pub fn decimal_digits(mut v: u64) -> usize {
    let mut d = 1;
    while v >= 10 {
        v /= 10;
        d += 1;
    }
    d
}

/// The length of `N<n> <command>*<checksum>\n`, bytes, without framing it.
pub fn framed_len(n: u64, command: &str) -> usize {
    let digits = decimal_digits;
    let mut cs = b'N' ^ b' ' ^ checksum(command.as_bytes());
    let mut m = n;
    loop {
        cs ^= b'0' + (m % 10) as u8;
        m /= 10;
        if m == 0 {
            break;
        }
    }
    1 + digits(n) + 1 + command.len() + 1 + digits(u64::from(cs)) + 1
}

/// Appends `N<n> <command>*<checksum>\n` to `out` (no allocation while
/// `out` has room).
pub fn frame(out: &mut Vec<u8>, n: u64, command: &str) {
    let start = out.len();
    // Writing to a Vec cannot fail.
    let _ = write!(out, "N{n} {command}");
    let cs = checksum(&out[start..]);
    let _ = writeln!(out, "*{cs}");
}

/// Appends micrometres as millimetres with three decimals (`-1.005`): the
/// exact value, no float formatting.
pub fn write_mm(out: &mut String, um: i64) {
    let sign = if um < 0 { "-" } else { "" };
    let a = um.unsigned_abs();
    let _ = write!(out, "{sign}{}.{:03}", a / 1000, a % 1000);
}

/// Appends a relative move `G1 X.. Y.. Z.. F..`: printer axes X, Y, Z in
/// micrometres (zero axes left out), the feed rate in mm/min (at least 1).
pub fn write_move(out: &mut String, um: [i64; 3], feed_mm_min: u64) {
    out.push_str("G1");
    for (d, letter) in um.iter().zip(['X', 'Y', 'Z']) {
        if *d != 0 {
            out.push(' ');
            out.push(letter);
            write_mm(out, *d);
        }
    }
    let _ = write!(out, " F{}", feed_mm_min.max(1));
}

/// A position report's fields, printer axes X, Y, Z.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Report {
    /// Logical position, mm.
    pub mm: [f64; 3],
    /// Stepper counts, if the report has them (`Count X:.. Y:.. Z:..`).
    pub counts: Option<[f64; 3]>,
}

/// One line from the firmware, classified.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reply {
    /// `ok`, perhaps with a position report on the same line.
    Ok(Option<Report>),
    /// A position report.
    Report(Report),
    /// `Resend: N` / `rs N`.
    Resend(u64),
    /// `busy:` (the firmware works on a long command).
    Busy,
    /// A checksum or line-number error (a resend request follows).
    LineError,
    /// Any other `Error:` (the firmware halted or failed).
    Error,
    /// `start`: the firmware (re)started.
    Start,
    /// `Cap:NAME:1` / `Cap:NAME:0`: one of `M115`'s capability lines.
    Capability(Capability, bool),
    /// Anything else (`echo:`, `wait`, banners, temperatures).
    Other,
}

/// The capabilities the adapter looks for in `M115`'s report.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Capability {
    /// `EMERGENCY_PARSER`: `M112`, `M410` (and `M108`, `M876`) are acted on
    /// as their bytes arrive, ahead of the command queue.
    EmergencyParser,
    /// Any other.
    Other,
}

fn field(text: &str, key: &str) -> Option<f64> {
    let at = text.find(key)? + key.len();
    let rest = text[at..].trim_start();
    let end = rest
        .find(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-' || c == '+' || c == 'e'))
        .unwrap_or(rest.len());
    rest[..end].parse().ok().filter(|v: &f64| v.is_finite())
}

fn parse_report(text: &str) -> Option<Report> {
    let (logical, counts) = match text.find("Count") {
        Some(i) => (&text[..i], Some(&text[i + "Count".len()..])),
        None => (text, None),
    };
    let mm = [
        field(logical, "X:")?,
        field(logical, "Y:")?,
        field(logical, "Z:")?,
    ];
    let counts = counts.and_then(|c| Some([field(c, "X:")?, field(c, "Y:")?, field(c, "Z:")?]));
    Some(Report { mm, counts })
}

/// Whether `prefix` starts `text`, ignoring ASCII case.
fn starts_with_ignore_case(text: &str, prefix: &str) -> bool {
    text.len() >= prefix.len()
        && text.as_bytes()[..prefix.len()].eq_ignore_ascii_case(prefix.as_bytes())
}

/// Whether `needle` occurs in `text`, ignoring ASCII case.
fn contains_ignore_case(text: &str, needle: &str) -> bool {
    text.as_bytes()
        .windows(needle.len())
        .any(|w| w.eq_ignore_ascii_case(needle.as_bytes()))
}

/// Classifies one line (already trimmed of its line end). Allocates
/// nothing.
pub fn parse_reply(line: &str) -> Reply {
    let t = line.trim();
    if t == "ok" || t.starts_with("ok ") {
        return Reply::Ok(parse_report(&t[2..]));
    }
    for prefix in ["resend:", "rs "] {
        if starts_with_ignore_case(t, prefix) {
            let rest = t[prefix.len()..].trim().trim_start_matches(['n', 'N']);
            if let Ok(n) = rest.trim().parse::<u64>() {
                return Reply::Resend(n);
            }
            return Reply::Other;
        }
    }
    if starts_with_ignore_case(t, "busy:") || starts_with_ignore_case(t, "echo:busy") {
        return Reply::Busy;
    }
    if starts_with_ignore_case(t, "error:") {
        let comm = ["checksum", "line number", "expected line", "last line"];
        return if comm.iter().any(|k| contains_ignore_case(t, k)) {
            Reply::LineError
        } else {
            Reply::Error
        };
    }
    if t == "start" {
        return Reply::Start;
    }
    if let Some(cap) = t.strip_prefix("Cap:") {
        if let Some((name, value)) = cap.rsplit_once(':') {
            let on = match value.trim() {
                "1" => true,
                "0" => false,
                _ => return Reply::Other,
            };
            let which = if name.trim().eq_ignore_ascii_case("EMERGENCY_PARSER") {
                Capability::EmergencyParser
            } else {
                Capability::Other
            };
            return Reply::Capability(which, on);
        }
    }
    if t.starts_with("X:") {
        if let Some(r) = parse_report(t) {
            return Reply::Report(r);
        }
    }
    Reply::Other
}

/// Splits a byte stream into lines with a fixed buffer: partial lines wait
/// for their end, overlong and non-ASCII lines are dropped whole.
#[derive(Debug, Clone)]
pub struct LineReader {
    buf: [u8; MAX_LINE],
    len: usize,
    overlong: bool,
    noisy: bool,
}

/// What [`LineReader::push`] gives back when a line ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Piece<'a> {
    /// A line of printable ASCII (tabs allowed), without its line end.
    Line(&'a str),
    /// A line holding other bytes, dropped.
    Noise,
    /// A line longer than [`MAX_LINE`], dropped.
    Overlong,
}

impl Default for LineReader {
    fn default() -> Self {
        Self::new()
    }
}

impl LineReader {
    /// An empty reader.
    pub fn new() -> Self {
        LineReader {
            buf: [0; MAX_LINE],
            len: 0,
            overlong: false,
            noisy: false,
        }
    }

    /// Feeds one byte; a finished line comes back (empty lines do not).
    pub fn push(&mut self, b: u8) -> Option<Piece<'_>> {
        if b == b'\n' || b == b'\r' {
            let (len, overlong, noisy) = (self.len, self.overlong, self.noisy);
            self.len = 0;
            self.overlong = false;
            self.noisy = false;
            return if overlong {
                Some(Piece::Overlong)
            } else if noisy {
                Some(Piece::Noise)
            } else if len == 0 {
                None
            } else {
                // Printable ASCII only (checked below), so valid UTF-8.
                std::str::from_utf8(&self.buf[..len]).ok().map(Piece::Line)
            };
        }
        if !(0x20..0x7f).contains(&b) && b != b'\t' {
            self.noisy = true;
        }
        if self.len == MAX_LINE {
            self.overlong = true;
        } else if !self.overlong {
            self.buf[self.len] = b;
            self.len += 1;
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checksums_are_marlins() {
        // Independently: XOR of "N0 M110 N0" is 125 (Marlin's documentation example
        // for "N0 M110 N0*125").
        assert_eq!(numbered_line(0, "M110 N0"), "N0 M110 N0*125");
        assert_eq!(checksum(b""), 0);
        assert_eq!(checksum(b"ab"), b'a' ^ b'b');
        let mut out = b"x".to_vec();
        frame(&mut out, 0, HANDSHAKE);
        assert_eq!(out, b"xN0 M110 N0*125\n");
        for (n, cmd) in [
            (0, "M110 N0"),
            (7, "G1 X0.500 F600"),
            (12345, "M410"),
            (9, ""),
        ] {
            let mut out = Vec::new();
            frame(&mut out, n, cmd);
            assert_eq!(framed_len(n, cmd), out.len(), "{n} {cmd}");
        }
    }

    #[test]
    fn millimetres_are_exact() {
        let mut s = String::new();
        for (um, text) in [
            (0, "0.000"),
            (1, "0.001"),
            (-1005, "-1.005"),
            (12345, "12.345"),
        ] {
            s.clear();
            write_mm(&mut s, um);
            assert_eq!(s, text);
        }
        s.clear();
        write_move(&mut s, [500, -200, 0], 646);
        assert_eq!(s, "G1 X0.500 Y-0.200 F646");
        s.clear();
        write_move(&mut s, [0, 0, -100], 0);
        assert_eq!(s, "G1 Z-0.100 F1");
    }

    #[test]
    fn replies_are_classified() {
        assert_eq!(parse_reply("ok"), Reply::Ok(None));
        assert_eq!(parse_reply("ok N12 P15 B3"), Reply::Ok(None));
        assert_eq!(parse_reply("Resend: 12"), Reply::Resend(12));
        assert_eq!(parse_reply("Resend:7"), Reply::Resend(7));
        assert_eq!(parse_reply("RESEND: N7"), Reply::Resend(7));
        assert_eq!(parse_reply("rs N9"), Reply::Resend(9));
        assert_eq!(parse_reply("rs 9"), Reply::Resend(9));
        assert_eq!(parse_reply("Resend: soon"), Reply::Other);
        assert_eq!(parse_reply("busy:processing"), Reply::Busy);
        assert_eq!(parse_reply("echo:busy: processing"), Reply::Busy);
        assert_eq!(parse_reply("echo:Unknown command"), Reply::Other);
        assert_eq!(parse_reply("wait"), Reply::Other);
        assert_eq!(parse_reply("SD card ok"), Reply::Other);
        assert_eq!(parse_reply("start"), Reply::Start);
        assert_eq!(
            parse_reply("Error:checksum mismatch, Last Line: 3"),
            Reply::LineError
        );
        assert_eq!(
            parse_reply("Error:Line Number is not Last Line Number+1, Last Line: 5"),
            Reply::LineError
        );
        assert_eq!(
            parse_reply("Error:Printer halted. kill() called!"),
            Reply::Error
        );
        assert_eq!(
            parse_reply("ok T:21.30 /0.00 B:21.30 /0.00"),
            Reply::Ok(None)
        );
        let marlin = parse_reply("X:10.00 Y:-2.50 Z:0.30 E:0.00 Count X:800 Y:-200 Z:120");
        assert_eq!(
            marlin,
            Reply::Report(Report {
                mm: [10.0, -2.5, 0.3],
                counts: Some([800.0, -200.0, 120.0])
            })
        );
        let virt =
            parse_reply("ok X:110.0 Y:0.30000000000000004 Z:5 E:0.0 Count: A:11000 B:30 C:500");
        match virt {
            Reply::Ok(Some(r)) => {
                assert_eq!(r.mm, [110.0, 0.30000000000000004, 5.0]);
                assert_eq!(r.counts, None);
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(parse_reply("X:nan Y:0 Z:0"), Reply::Other);
        assert_eq!(
            parse_reply("Cap:EMERGENCY_PARSER:1"),
            Reply::Capability(Capability::EmergencyParser, true)
        );
        assert_eq!(
            parse_reply("Cap:EMERGENCY_PARSER:0"),
            Reply::Capability(Capability::EmergencyParser, false)
        );
        assert_eq!(
            parse_reply("Cap:AUTOREPORT_TEMP:1"),
            Reply::Capability(Capability::Other, true)
        );
        assert_eq!(parse_reply("Cap:EMERGENCY_PARSER:yes"), Reply::Other);
        assert_eq!(
            parse_reply("FIRMWARE_NAME:Marlin 2.1.2 PROTOCOL_VERSION:1.0"),
            Reply::Other
        );
    }

    #[test]
    fn the_reader_drops_noise_and_overlong_lines_whole() {
        let mut r = LineReader::new();
        let mut out = Vec::new();
        let mut feed = |r: &mut LineReader, bytes: &[u8]| {
            for &b in bytes {
                match r.push(b) {
                    Some(Piece::Line(l)) => out.push(l.to_string()),
                    Some(Piece::Noise) => out.push("<noise>".into()),
                    Some(Piece::Overlong) => out.push("<long>".into()),
                    None => {}
                }
            }
        };
        feed(&mut r, b"o");
        feed(&mut r, b"k\r\n\x80\xff\n");
        feed(&mut r, &[b'a'; MAX_LINE + 10]);
        feed(&mut r, b"\nok X:1 Y:2 Z:3\n\n");
        // Exactly MAX_LINE bytes still fit.
        feed(&mut r, &[b'b'; MAX_LINE]);
        feed(&mut r, b"\n");
        assert_eq!(out.len(), 5);
        assert_eq!(out[..4], ["ok", "<noise>", "<long>", "ok X:1 Y:2 Z:3"]);
        assert_eq!(out[4].len(), MAX_LINE);
    }
}
