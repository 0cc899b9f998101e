//! Dimensional values of description files: strings with a unit
//! (`"1.7 m/s"`, `"10 ms"`, `"90 deg"`), converted to SI on reading.
//!
//! A wrong unit or a bare number where a unit is needed is a
//! deserialisation error that lists the units accepted, so the TOML
//! deserialiser attaches the value's position to it.

use std::fmt;
use std::marker::PhantomData;

use serde::de::{self, Deserializer, Visitor};

/// How a unit converts to SI: multiply or divide by a factor. Milli-units
/// divide by 1000 so that `"200 mm"` is the double nearest 0.2, as `0.2`
/// would be (a multiplication by the inexact 0.001 is not).
#[derive(Debug, Clone, Copy)]
pub enum Scale {
    /// SI = value × factor.
    Mul(f64),
    /// SI = value ÷ factor.
    Div(f64),
}

/// A physical dimension: its name and the units accepted for it.
pub trait Dimension {
    /// `speed`, `duration`, ...
    const NAME: &'static str;
    /// The SI unit `to_toml` writes.
    const SI: &'static str;
    /// Every accepted spelling and its scale to SI.
    const UNITS: &'static [(&'static str, Scale)];
}

macro_rules! dimension {
    ($(#[$doc:meta])* $ty:ident, $name:literal, $si:literal, [$(($unit:literal, $scale:expr)),* $(,)?]) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq)]
        pub struct $ty;
        impl Dimension for $ty {
            const NAME: &'static str = $name;
            const SI: &'static str = $si;
            const UNITS: &'static [(&'static str, Scale)] = &[$(($unit, $scale)),*];
        }
    };
}

dimension!(
    /// Metres.
    Length, "length", "m", [("m", Scale::Mul(1.0)), ("mm", Scale::Div(1000.0)), ("cm", Scale::Div(100.0))]
);
dimension!(
    /// Metres per second.
    Speed, "speed", "m/s", [("m/s", Scale::Mul(1.0)), ("mm/s", Scale::Div(1000.0))]
);
dimension!(
    /// Metres per second squared.
    Acceleration, "acceleration", "m/s^2",
    [("m/s^2", Scale::Mul(1.0)), ("m/s²", Scale::Mul(1.0)), ("mm/s^2", Scale::Div(1000.0)), ("mm/s²", Scale::Div(1000.0))]
);
dimension!(
    /// Metres per second cubed.
    Jerk, "jerk", "m/s^3",
    [("m/s^3", Scale::Mul(1.0)), ("m/s³", Scale::Mul(1.0)), ("mm/s^3", Scale::Div(1000.0)), ("mm/s³", Scale::Div(1000.0))]
);
dimension!(
    /// Seconds.
    Duration, "duration", "s", [("s", Scale::Mul(1.0)), ("ms", Scale::Div(1000.0)), ("us", Scale::Div(1e6)), ("µs", Scale::Div(1e6))]
);
dimension!(
    /// Hertz.
    Frequency, "frequency", "Hz", [("Hz", Scale::Mul(1.0)), ("kHz", Scale::Mul(1000.0))]
);
dimension!(
    /// Radians.
    Angle, "angle", "rad", [("rad", Scale::Mul(1.0)), ("deg", Scale::Mul(std::f64::consts::PI / 180.0)), ("°", Scale::Mul(std::f64::consts::PI / 180.0))]
);
dimension!(
    /// Newtons.
    Force, "force", "N", [("N", Scale::Mul(1.0))]
);
dimension!(
    /// Newton-seconds per metre (a damping).
    Damping, "damping", "N s/m", [("N s/m", Scale::Mul(1.0)), ("N·s/m", Scale::Mul(1.0)), ("Ns/m", Scale::Mul(1.0)), ("kg/s", Scale::Mul(1.0))]
);
dimension!(
    /// Kilograms.
    Mass, "mass", "kg", [("kg", Scale::Mul(1.0)), ("g", Scale::Div(1000.0))]
);

/// The accepted units of `D`, for messages: `m/s, mm/s`.
pub fn accepted<D: Dimension>() -> String {
    D::UNITS
        .iter()
        .map(|(u, _)| *u)
        .collect::<Vec<_>>()
        .join(", ")
}

/// `"1.7 m/s"` → 1.7 (SI), or why not.
pub fn parse<D: Dimension>(text: &str) -> Result<f64, String> {
    let text = text.trim();
    let Some((number, unit)) = text.split_once(char::is_whitespace) else {
        return Err(format!(
            "{text:?}: a {} is a number and a unit, as \"1 {}\" (accepted units: {})",
            D::NAME,
            D::SI,
            accepted::<D>()
        ));
    };
    let unit = unit.split_whitespace().collect::<Vec<_>>().join(" ");
    let value: f64 = number.parse().map_err(|_| {
        format!(
            "{text:?}: {number:?} is not a number (a {} is as \"1 {}\")",
            D::NAME,
            D::SI
        )
    })?;
    let Some((_, scale)) = D::UNITS.iter().find(|(u, _)| *u == unit) else {
        return Err(format!(
            "{text:?}: {unit:?} is not a unit of {}; accepted units: {}",
            D::NAME,
            accepted::<D>()
        ));
    };
    let si = match scale {
        Scale::Mul(f) => value * f,
        Scale::Div(f) => value / f,
    };
    if !si.is_finite() {
        return Err(format!("{text:?} must be finite"));
    }
    Ok(si)
}

/// `v` in the SI unit, as `to_toml` writes it (shortest text that reads
/// back to the same double).
pub fn format<D: Dimension>(v: f64) -> String {
    format!("\"{v} {}\"", D::SI)
}

/// How a quantity is bounded.
pub trait Bound {
    /// Whether `v` is allowed.
    fn allows(v: f64) -> bool;
    /// What the bound requires, for messages (`must be positive`).
    const RULE: &'static str;
}

/// Any finite value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Finite;
impl Bound for Finite {
    fn allows(_: f64) -> bool {
        true
    }
    const RULE: &'static str = "must be finite";
}

/// Greater than zero.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositiveBound;
impl Bound for PositiveBound {
    fn allows(v: f64) -> bool {
        v > 0.0
    }
    const RULE: &'static str = "must be positive";
}

/// Zero or more.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NonNegativeBound;
impl Bound for NonNegativeBound {
    fn allows(v: f64) -> bool {
        v >= 0.0
    }
    const RULE: &'static str = "must not be negative";
}

/// A value of dimension `D`, in SI, within bound `B`, read from a string
/// with a unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quantity<D, B = Finite>(pub f64, PhantomData<(D, B)>);

/// A positive quantity (limits, rates, timeouts).
pub type Positive<D> = Quantity<D, PositiveBound>;
/// A quantity that may be zero (latencies, margins).
pub type NonNegative<D> = Quantity<D, NonNegativeBound>;

impl<D, B> Quantity<D, B> {
    /// The SI value.
    pub fn si(self) -> f64 {
        self.0
    }
}

impl<'de, D: Dimension, B: Bound> serde::Deserialize<'de> for Quantity<D, B> {
    fn deserialize<De: Deserializer<'de>>(deserializer: De) -> Result<Self, De::Error> {
        struct V<D, B>(PhantomData<(D, B)>);
        impl<D: Dimension, B: Bound> V<D, B> {
            fn bare<E: de::Error>(v: impl fmt::Display) -> E {
                E::custom(format!(
                    "{v} has no unit: write a {} as \"{v} {}\" (accepted units: {})",
                    D::NAME,
                    D::SI,
                    accepted::<D>()
                ))
            }
        }
        impl<D: Dimension, B: Bound> Visitor<'_> for V<D, B> {
            type Value = Quantity<D, B>;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                write!(
                    f,
                    "a {} as a string with a unit ({})",
                    D::NAME,
                    accepted::<D>()
                )
            }
            fn visit_str<E: de::Error>(self, text: &str) -> Result<Self::Value, E> {
                let v = parse::<D>(text).map_err(E::custom)?;
                if !B::allows(v) {
                    return Err(E::custom(format!("{text:?} {}", B::RULE)));
                }
                Ok(Quantity(v, PhantomData))
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Self::Value, E> {
                Err(Self::bare(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Self::Value, E> {
                Err(Self::bare(v))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Self::Value, E> {
                Err(Self::bare(v))
            }
        }
        deserializer.deserialize_any(V(PhantomData))
    }
}

/// A plain number (integer or float) that must be finite, for
/// dimensionless values (gains, brightness).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Number(pub f64);

impl<'de> serde::Deserialize<'de> for Number {
    fn deserialize<De: Deserializer<'de>>(deserializer: De) -> Result<Self, De::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = Number;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a number (no unit)")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Number, E> {
                if v.is_finite() {
                    Ok(Number(v))
                } else {
                    Err(E::custom(format!("{v} must be finite")))
                }
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Number, E> {
                Ok(Number(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Number, E> {
                Ok(Number(v as f64))
            }
        }
        deserializer.deserialize_any(V)
    }
}

/// A float as TOML writes it (`1.0`, never `1`), reading back to the same double.
pub fn number(v: f64) -> String {
    format!("{v:?}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn units_convert_to_si_exactly_as_the_si_literal() {
        assert_eq!(parse::<Speed>("1.7 m/s"), Ok(1.7));
        assert_eq!(parse::<Speed>("200 mm/s"), Ok(0.2));
        assert_eq!(parse::<Duration>("10 ms"), Ok(0.01));
        assert_eq!(parse::<Length>("-300 mm"), Ok(-0.3));
        assert_eq!(parse::<Frequency>("1 kHz"), Ok(1000.0));
        assert_eq!(parse::<Angle>("90 deg"), Ok(std::f64::consts::FRAC_PI_2));
        assert_eq!(parse::<Damping>("30 N  s/m"), Ok(30.0));
        let wrong = parse::<Speed>("1.7 N").unwrap_err();
        assert!(wrong.contains("m/s, mm/s"), "{wrong}");
        assert!(
            parse::<Speed>("1.7")
                .unwrap_err()
                .contains("accepted units")
        );
        assert!(parse::<Speed>("inf m/s").is_err());
    }
}
