//! What a line from outside the adapter may say: the allow-list that
//! [`super::GcodeGantry::send_gcode`] and the start-up lines
//! ([`super::GcodeConfig::init_commands`]) pass.
//!
//! The adapter can keep its promises (the soft limits, relative moves in
//! millimetres, its own line numbers, a stop that reaches the firmware)
//! only while nothing else changes the firmware's modes or settings. So a
//! line is taken apart into its words the way Marlin's parser does (a
//! letter and a number each, upper or lower case, spaces optional), and
//! only what the adapter can bound is let through:
//!
//! - motion: `G0`/`G1` with `X`, `Y`, `Z` (relative, millimetres) and `F`
//!   (mm/min, needed): clamped by the soft limits and booked like the
//!   adapter's own moves, the feed capped at the speed limit; `G4` (dwell,
//!   `P` ms or `S` s) and `M400` (finish moves);
//! - queries: `M105`, `M114`, `M115`, `M119`, `M503`, `M220` without `S`;
//! - `M280 P.. S..` (a gripper servo) and `M220 S1..100` (a feed override
//!   that only slows down);
//! - at start-up only, before the starting position is read (and checked
//!   against the workspace): `G92 X.. Y.. Z..` (set the position) and `G28`
//!   (home, optionally `X`/`Y`/`Z`); but no motion of its own (`G0`/`G1`,
//!   `G4`, `M400`) and no `M114` (the adapter reads the position itself).
//!
//! Everything else is refused, and the error names the word and why:
//! modes (`G90`, `G91`, `G20`/`G21`, `M82`/`M83`), coordinate changes
//! (`G92`, `M206`, `M428`, `G53`–`G59`), homing and probing (`G28`, `G29`,
//! `G30`, `G38`), settings and their storage (`M92`, `M201`–`M205`,
//! `M211`, `M500`–`M504`), endstops (`M120`/`M121`), steppers (`M17`,
//! `M18`, `M84`), tool changes (`T`), the adapter's own lines (`M110`,
//! `M112`, `M410`, `M999`), unbounded motion (arcs, `E`), and any code not
//! listed. A line is sent as the adapter re-writes it from its words
//! (upper case, one space apart), so the firmware reads exactly what was
//! checked.

use super::config::MAX_USER_LINE;
use crate::error::{Error, Result};

/// Longest coordinate a move or `G92` may give, mm (a bound for the
/// integer arithmetic; the soft limits are far tighter).
const MAX_COORDINATE_MM: f64 = 100_000.0;

/// Where a line comes from, which decides its allow-list.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// [`super::GcodeGantry::send_gcode`], while the gantry runs.
    User,
    /// [`super::GcodeConfig::init_commands`], sent once after `G91` and
    /// before the starting position is read: may also set the position
    /// (`G92`) or home (`G28`).
    Startup,
}

/// A line that passed, as the adapter will send it.
#[derive(Debug, Clone, PartialEq)]
pub enum Allowed {
    /// A relative move of printer axes X, Y, Z by these micrometres at
    /// this feed, mm/min (the soft limits and the speed limit still
    /// apply).
    Move {
        /// Printer axes X, Y, Z, µm.
        um: [i64; 3],
        /// mm/min.
        feed_mm_min: f64,
    },
    /// `M114`: answered by a position report.
    PositionQuery,
    /// Any other allowed line.
    Line {
        /// The line re-written from its words.
        text: String,
        /// Whether the firmware finishes every planned move before it
        /// answers (`G4`, `M400`): a stop queued behind it waits as long,
        /// unless the firmware has the emergency parser.
        waits_for_moves: bool,
    },
}

/// One word: a letter and its number, as written.
#[derive(Debug, Clone, Copy)]
struct Word<'a> {
    letter: u8,
    number: &'a str,
}

impl Word<'_> {
    fn value(&self) -> Option<f64> {
        self.number.parse::<f64>().ok().filter(|v| v.is_finite())
    }
}

fn refuse(line: &str, word: &str, why: &str) -> Error {
    Error::invalid("G-code line", format!("{line:?}: {word} is refused: {why}"))
}

/// Checks the characters: 1 to [`MAX_USER_LINE`] printable ASCII, no `*`
/// (it would end the line before its checksum) or `;` (a comment would
/// swallow the checksum).
pub fn check_characters(line: &str) -> Result<()> {
    let ok = !line.is_empty()
        && line.len() <= MAX_USER_LINE
        && line
            .bytes()
            .all(|b| (0x20..0x7f).contains(&b) && b != b'*' && b != b';');
    if ok {
        Ok(())
    } else {
        Err(Error::invalid(
            "G-code line",
            format!(
                "{line:?}: 1 to {MAX_USER_LINE} printable ASCII characters, without '*' or ';'"
            ),
        ))
    }
}

/// Splits a line into words as Marlin reads them: a letter (either case),
/// optional spaces, and a number (`-1.5`, `+2`, `.5`, or none).
fn words(line: &str) -> Result<Vec<Word<'_>>> {
    let b = line.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if b[i] == b' ' {
            i += 1;
            continue;
        }
        if !b[i].is_ascii_alphabetic() {
            return Err(Error::invalid(
                "G-code line",
                format!(
                    "{line:?}: {:?} at column {}: a word is a letter and a number",
                    b[i] as char,
                    i + 1
                ),
            ));
        }
        let letter = b[i].to_ascii_uppercase();
        i += 1;
        while i < b.len() && b[i] == b' ' {
            i += 1;
        }
        let start = i;
        while i < b.len() && (b[i].is_ascii_digit() || b"+-.".contains(&b[i])) {
            i += 1;
        }
        let number = &line[start..i];
        if !number.is_empty() && number.parse::<f64>().is_err() {
            return Err(Error::invalid(
                "G-code line",
                format!("{line:?}: {}{number} is not a number", letter as char),
            ));
        }
        out.push(Word { letter, number });
    }
    Ok(out)
}

/// Why a command is refused, for the ones a user is likely to try.
fn known_refusal(letter: u8, code: u32) -> Option<&'static str> {
    Some(match (letter, code) {
        (b'G', 90) => {
            "it switches to absolute positioning: every later relative move of the adapter \
             would become an absolute target and the soft limits would no longer hold"
        }
        (b'G', 91) => "the positioning mode is the adapter's (it sends G91 itself at connect)",
        (b'G', 20 | 21) => {
            "it changes the units; the adapter's moves and limits are in millimetres"
        }
        (b'G', 2 | 3 | 5) => "arcs and curves are not bounded by the soft limits",
        (b'G', 10 | 11) => "firmware retraction moves outside the adapter's bookkeeping",
        (b'G', 28) => {
            "homing moves outside the soft limits; home before connecting (or in init_commands)"
        }
        (b'G', 29..=34) => "probing and levelling move the gantry outside the soft limits",
        (b'G', 38) => "probing moves outside the soft limits",
        (b'G', 53..=59) => "it changes the coordinate system the soft limits are measured in",
        (b'G', 60 | 61) => "G61 moves to a saved position, outside the soft limits",
        (b'G', 92) => {
            "it redefines the position the soft limits are measured from (allowed in \
             init_commands only, before the starting position is read)"
        }
        (b'M', 17 | 18 | 84) => "it enables or disables the steppers",
        (b'M', 82 | 83) => "it changes the extruder's positioning mode",
        (b'M', 92) => "it changes the steps per millimetre, the scale of every move",
        (b'M', 110) => "the adapter numbers the lines itself",
        (b'M', 112 | 410) => "stops are the adapter's: call stop()",
        (b'M', 120 | 121) => "it enables or disables the endstops",
        (b'M', 201..=205) => "it changes the firmware's motion limits",
        (b'M', 206 | 428) => "it moves the home offsets, the coordinates the soft limits use",
        (b'M', 211) => "it switches the firmware's own soft endstops",
        (b'M', 221) => "it changes the flow rate",
        (b'M', 500..=502 | 504) => "it stores, loads or resets the firmware's settings",
        (b'M', 999) => "it restarts a halted firmware; reconnect instead",
        _ => return None,
    })
}

/// What is allowed, in the error of a line that is not.
const ALLOWED: &str = "allowed are G0/G1 X Y Z F, G4 P|S, M400, M105, M114, M115, M119, M503, \
                       M220 [S1..100], M280 P S (and G92 X Y Z, G28 at start-up)";

/// Checks `line` against the allow-list for `source`.
///
/// Errors ([`crate::ErrorKind::InvalidArgument`]): bad characters, a word
/// that is not a letter and a number, or a command or parameter that is
/// not allowed: the message names the word and why.
pub fn check(line: &str, source: Source) -> Result<Allowed> {
    check_characters(line)?;
    let words = words(line)?;
    let Some((command, params)) = words.split_first() else {
        return Err(Error::invalid(
            "G-code line",
            format!("{line:?}: no command"),
        ));
    };
    let name = format!("{}{}", command.letter as char, command.number);
    match command.letter {
        b'G' | b'M' => {}
        b'T' => {
            return Err(refuse(
                line,
                &name,
                "a tool change moves by the tool's offsets",
            ));
        }
        b'N' => return Err(refuse(line, &name, "the adapter numbers the lines itself")),
        _ => {
            return Err(refuse(line, &name, "a line starts with a G or M command"));
        }
    }
    if command.number.is_empty() || !command.number.bytes().all(|b| b.is_ascii_digit()) {
        return Err(refuse(
            line,
            &name,
            "a command is G or M and a whole number (no sub-codes)",
        ));
    }
    let code: u32 = command
        .number
        .parse()
        .map_err(|_| refuse(line, &name, "the command number is too large"))?;
    // As Marlin names it: `G01` is G1.
    let name = format!("{}{code}", command.letter as char);
    let startup = source == Source::Startup;
    let startup_only = matches!((command.letter, code), (b'G', 28 | 92));
    if let Some(why) = known_refusal(command.letter, code).filter(|_| !(startup && startup_only)) {
        return Err(refuse(line, &name, why));
    }
    for (k, p) in params.iter().enumerate() {
        let word = format!("{}{}", p.letter as char, p.number);
        match p.letter {
            b'G' | b'M' | b'T' => return Err(refuse(line, &word, "one command a line")),
            b'N' => return Err(refuse(line, &word, "the adapter numbers the lines itself")),
            _ => {}
        }
        if params[..k].iter().any(|q| q.letter == p.letter) {
            return Err(refuse(line, &word, "a parameter given twice"));
        }
    }
    let only = |allowed: &[u8], needs_value: bool| -> Result<()> {
        for p in params {
            let word = format!("{}{}", p.letter as char, p.number);
            if p.letter == b'E' && matches!((command.letter, code), (b'G', 0 | 1 | 92)) {
                return Err(refuse(
                    line,
                    &word,
                    "the extruder is not an axis of the workspace",
                ));
            }
            if !allowed.contains(&p.letter) {
                return Err(refuse(
                    line,
                    &word,
                    &format!("{name} takes only {}", String::from_utf8_lossy(allowed)),
                ));
            }
            if needs_value && p.value().is_none() {
                return Err(refuse(line, &word, "it needs a number"));
            }
        }
        Ok(())
    };
    let text = || {
        let mut t = name.clone();
        for p in params {
            t.push(' ');
            t.push(p.letter as char);
            t.push_str(p.number);
        }
        t
    };
    let value = |letter: u8| {
        params
            .iter()
            .find(|p| p.letter == letter)
            .and_then(Word::value)
    };
    let plain = |waits_for_moves: bool| Allowed::Line {
        text: text(),
        waits_for_moves,
    };
    match (command.letter, code) {
        (b'G', 0 | 1 | 4) | (b'M', 114 | 400) if startup => Err(refuse(
            line,
            &name,
            "at start-up, before the starting position is read, the adapter cannot bound \
             motion, and it reads the position itself",
        )),
        (b'G', 0 | 1) => {
            only(b"XYZF", true)?;
            let mut um = [0i64; 3];
            let mut any = false;
            for (a, letter) in [b'X', b'Y', b'Z'].into_iter().enumerate() {
                if let Some(v) = value(letter) {
                    if v.abs() > MAX_COORDINATE_MM {
                        return Err(refuse(
                            line,
                            &format!("{}{v}", letter as char),
                            &format!("more than {MAX_COORDINATE_MM} mm"),
                        ));
                    }
                    um[a] = (v * 1e3).round() as i64;
                    any = true;
                }
            }
            if !any {
                return Err(refuse(line, &name, "a move needs X, Y or Z"));
            }
            let feed_mm_min = match value(b'F') {
                Some(f) if f > 0.0 => f,
                _ => {
                    return Err(refuse(
                        line,
                        &name,
                        "a move needs its feed F > 0 (mm/min); the modal one is the adapter's",
                    ));
                }
            };
            Ok(Allowed::Move { um, feed_mm_min })
        }
        (b'G', 4) => {
            only(b"PS", true)?;
            if params.len() != 1 || value(params[0].letter).is_none_or(|v| v < 0.0) {
                return Err(refuse(
                    line,
                    &name,
                    "a dwell takes one of P (ms) or S (s), >= 0",
                ));
            }
            Ok(plain(true))
        }
        (b'M', 400) => {
            only(b"", false)?;
            Ok(plain(true))
        }
        (b'M', 114) => {
            only(b"", false)?;
            Ok(Allowed::PositionQuery)
        }
        (b'M', 105 | 115 | 119 | 503) => {
            only(b"", false)?;
            Ok(plain(false))
        }
        (b'M', 220) => {
            only(b"S", true)?;
            match value(b'S') {
                None => Ok(plain(false)),
                Some(s) if (1.0..=100.0).contains(&s) => Ok(plain(false)),
                Some(_) => Err(refuse(
                    line,
                    &text(),
                    "a feed override other than 1..=100 % would move faster than the adapter's \
                     feed and its speed limit (or stop the gantry)",
                )),
            }
        }
        (b'M', 280) => {
            only(b"PS", true)?;
            if value(b'P').is_none() {
                return Err(refuse(line, &name, "a servo move needs its servo P"));
            }
            Ok(plain(false))
        }
        (b'G', 92) if startup => {
            only(b"XYZ", true)?;
            if params.is_empty() {
                return Err(refuse(line, &name, "G92 needs X, Y or Z"));
            }
            if params
                .iter()
                .any(|p| p.value().is_none_or(|v| v.abs() > MAX_COORDINATE_MM))
            {
                return Err(refuse(
                    line,
                    &name,
                    &format!("coordinates up to {MAX_COORDINATE_MM} mm"),
                ));
            }
            Ok(plain(true))
        }
        (b'G', 28) if startup => {
            only(b"XYZ", false)?;
            if params.iter().any(|p| !p.number.is_empty()) {
                return Err(refuse(line, &text(), "G28 takes the axes as bare letters"));
            }
            Ok(plain(true))
        }
        (letter, code) => {
            let why = known_refusal(letter, code).unwrap_or("it is not on the allow-list");
            Err(refuse(line, &name, &format!("{why} ({ALLOWED})")))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn refused(line: &str, source: Source) -> String {
        match check(line, source) {
            Err(e) => e.to_string(),
            Ok(a) => panic!("{line:?} passed as {a:?}"),
        }
    }

    #[test]
    fn moves_are_taken_apart_into_micrometres() {
        assert_eq!(
            check("G1 X1.5 Y-0.0004 F600", Source::User).unwrap(),
            Allowed::Move {
                um: [1500, 0, 0],
                feed_mm_min: 600.0
            }
        );
        // Marlin's spellings: lower case, leading zeros, no spaces.
        assert_eq!(
            check("g01x.5z-2f1200", Source::User).unwrap(),
            Allowed::Move {
                um: [500, 0, -2000],
                feed_mm_min: 1200.0
            }
        );
    }

    #[test]
    fn every_spelling_of_g90_is_refused() {
        for line in ["G90", "g90", "G090", "G 90", "  G90  ", "G90 X0"] {
            let e = refused(line, Source::User);
            assert!(
                e.contains("G90 is refused") && e.contains("absolute"),
                "{e}"
            );
        }
        // A sub-code is not G90 in disguise either.
        assert!(refused("G90.1", Source::User).contains("sub-codes"));
        // Nor a second command on the line.
        assert!(refused("G1 X1 F100 G90", Source::User).contains("one command a line"));
    }

    #[test]
    fn lines_are_rewritten_from_their_words() {
        assert_eq!(
            check("m280 p0 s90", Source::User).unwrap(),
            Allowed::Line {
                text: "M280 P0 S90".into(),
                waits_for_moves: false
            }
        );
        assert_eq!(
            check("G4 P1500", Source::User).unwrap(),
            Allowed::Line {
                text: "G4 P1500".into(),
                waits_for_moves: true
            }
        );
        assert_eq!(check("M114", Source::User).unwrap(), Allowed::PositionQuery);
    }

    #[test]
    fn bad_words_are_refused_with_their_column() {
        let e = refused("G1 X(1)", Source::User);
        assert!(e.contains("column 5"), "{e}");
        assert!(refused("G1 X1-2 F5", Source::User).contains("X1-2 is not a number"));
        assert!(refused("G1 X1 X2 F5", Source::User).contains("twice"));
        assert!(refused("G1 X1", Source::User).contains("feed"));
        assert!(refused("G1 X1 E5 F5", Source::User).contains("extruder"));
        assert!(refused("N5 G1 X1 F5", Source::User).contains("numbers the lines"));
        assert!(refused("M220 S150", Source::User).contains("1..=100"));
        // `e` is a letter: the extruder's word, not an exponent.
        assert!(refused("G1 X1e3 F5", Source::User).contains("extruder"));
        assert!(refused("G1 X1 F5", Source::Startup).contains("start-up"));
        assert!(check("G92 X110 Y110 Z100", Source::Startup).is_ok());
        assert!(refused("G92 X110", Source::User).contains("G92 is refused"));
    }
}
