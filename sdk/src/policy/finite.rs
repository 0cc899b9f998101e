//! Every number a model file carries is finite: the check the loader runs
//! before ONNX Runtime sees the file.
//!
//! A NaN or an infinity in a weight does not show at load (ONNX Runtime
//! takes it as it is) and need not show at the warm-up either: behind a
//! `Where` or an `If` that a zero input never takes, it waits for the
//! input that selects it and then reaches the robot as a NaN velocity
//! (which the policy refuses, stopping the robot mid-task). So every place
//! a model can store a floating-point value is looked at:
//!
//! - tensors: the graph's initializers and sparse initializers, and tensor
//!   attributes of any node (`Constant`'s `value` and `sparse_value`,
//!   `ConstantOfShape`'s `value`, ...), in every floating-point type
//!   (float32, float16, bfloat16, double, complex64/128, the float8
//!   types), whether the values are in `raw_data` or in the typed field
//!   (`float_data`, `double_data`, `int32_data`);
//! - float attributes of any node (`value_float`, `value_floats`, `alpha`,
//!   `epsilon`, ...);
//! - subgraphs (the branches of `If`, the bodies of `Loop` and `Scan`) and
//!   model-local functions, recursively, with all of the above.
//!
//! Tensors whose values live in another file (external data) are refused:
//! their values cannot be checked here, and a model loaded from memory has
//! no folder they could be read from safely.
//!
//! Nesting is bounded by the protobuf decoder (prost refuses messages
//! nested more than 100 deep), so the walk is too.

use super::onnx_proto::*;
use crate::error::{Error, Result};

/// Where in the model a value is: the path of graph elements to it, as
/// `node if_3 (If) attribute else_branch / initializer w`.
#[derive(Clone, Default)]
struct Place(Vec<String>);

impl Place {
    fn then(&self, step: String) -> Place {
        let mut steps = self.0.clone();
        steps.push(step);
        Place(steps)
    }

    fn describe(&self) -> String {
        self.0.join(" / ")
    }
}

/// The first non-finite value of `model`, as a [`Error::Model`] naming
/// where it is (the field) and what it is (the reason).
pub(super) fn check_model(model: &str, proto: &ModelProto) -> Result<()> {
    let found = |place: Place, reason: String| Error::Model {
        model: model.to_string(),
        field: place.describe(),
        reason,
    };
    let walk = Walk { found: &found };
    if let Some(graph) = &proto.graph {
        walk.graph(&Place::default(), graph)?;
    }
    for function in &proto.functions {
        let place = Place::default().then(format!(
            "function {}{}",
            if function.domain.is_empty() {
                String::new()
            } else {
                format!("{}.", function.domain)
            },
            function.name
        ));
        walk.nodes(&place, &function.node)?;
        for attribute in &function.attribute_proto {
            walk.attribute(&place, attribute)?;
        }
    }
    Ok(())
}

struct Walk<'a> {
    found: &'a dyn Fn(Place, String) -> Error,
}

impl Walk<'_> {
    fn graph(&self, place: &Place, graph: &GraphProto) -> Result<()> {
        for tensor in &graph.initializer {
            self.tensor(&place.then(format!("initializer {}", tensor.name)), tensor)?;
        }
        for (i, sparse) in graph.sparse_initializer.iter().enumerate() {
            let name = sparse
                .values
                .as_ref()
                .map(|v| v.name.clone())
                .filter(|n| !n.is_empty())
                .unwrap_or_else(|| format!("#{i}"));
            self.sparse(&place.then(format!("sparse initializer {name}")), sparse)?;
        }
        self.nodes(place, &graph.node)
    }

    fn nodes(&self, place: &Place, nodes: &[NodeProto]) -> Result<()> {
        for (i, node) in nodes.iter().enumerate() {
            let name = if node.name.is_empty() {
                format!("#{i}")
            } else {
                node.name.clone()
            };
            let place = place.then(format!("node {name} ({})", node.op_type));
            for attribute in &node.attribute {
                self.attribute(&place, attribute)?;
            }
        }
        Ok(())
    }

    fn attribute(&self, node: &Place, a: &AttributeProto) -> Result<()> {
        let place = node.then(format!("attribute {}", a.name));
        if !a.f.is_finite() {
            return Err((self.found)(place, format!("is {}", a.f)));
        }
        if let Some(i) = a.floats.iter().position(|v| !v.is_finite()) {
            return Err((self.found)(
                place,
                format!(
                    "element {i} of {} is {} (floats)",
                    a.floats.len(),
                    a.floats[i]
                ),
            ));
        }
        if let Some(t) = &a.t {
            self.tensor(&place, t)?;
        }
        for (i, t) in a.tensors.iter().enumerate() {
            self.tensor(&place.then(format!("tensor {i}")), t)?;
        }
        if let Some(s) = &a.sparse_tensor {
            self.sparse(&place, s)?;
        }
        for (i, s) in a.sparse_tensors.iter().enumerate() {
            self.sparse(&place.then(format!("sparse tensor {i}")), s)?;
        }
        if let Some(g) = &a.g {
            self.graph(&place.then(format!("graph {}", g.name)), g)?;
        }
        for (i, g) in a.graphs.iter().enumerate() {
            self.graph(&place.then(format!("graph {i} {}", g.name)), g)?;
        }
        Ok(())
    }

    fn sparse(&self, place: &Place, s: &SparseTensorProto) -> Result<()> {
        match &s.values {
            Some(values) => self.tensor(&place.then("values".into()), values),
            None => Ok(()),
        }
    }

    fn tensor(&self, place: &Place, t: &TensorProto) -> Result<()> {
        if t.data_location == EXTERNAL || !t.external_data.is_empty() {
            return Err((self.found)(
                place.clone(),
                "its values are stored in another file (external data), which is not \
                 supported: they could not be checked"
                    .into(),
            ));
        }
        match first_non_finite(t) {
            Some(bad) => Err((self.found)(
                place.clone(),
                format!(
                    "element {} of {} is {} ({} in {})",
                    bad.index,
                    bad.count,
                    bad.value,
                    type_name(t.data_type),
                    bad.field
                ),
            )),
            None => Ok(()),
        }
    }
}

/// A non-finite element: where it is and what it reads as.
struct NonFinite {
    index: usize,
    count: usize,
    /// `NaN`, `inf` or `-inf`.
    value: &'static str,
    /// The field that holds it.
    field: &'static str,
}

fn name_of(v: f64) -> &'static str {
    if v.is_nan() {
        "NaN"
    } else if v > 0.0 {
        "inf"
    } else {
        "-inf"
    }
}

/// The first element of `values` that is not finite (`classify` says
/// what a non-finite element is, `None` when finite).
fn first<T: Copy>(
    values: impl ExactSizeIterator<Item = T>,
    field: &'static str,
    classify: impl Fn(T) -> Option<&'static str>,
) -> Option<NonFinite> {
    let count = values.len();
    values.enumerate().find_map(|(index, v)| {
        classify(v).map(|value| NonFinite {
            index,
            count,
            value,
            field,
        })
    })
}

fn f32_class(v: f32) -> Option<&'static str> {
    (!v.is_finite()).then(|| name_of(f64::from(v)))
}

fn f64_class(v: f64) -> Option<&'static str> {
    (!v.is_finite()).then(|| name_of(v))
}

/// A small float format by its bit pattern: `sign` the sign bit, non-finite
/// when `bits & mask == nan_or_inf` (the exponent all ones, for the IEEE
/// formats), infinite rather than NaN when also `bits & !sign & !mask == 0`
/// and the format has infinities.
#[derive(Clone, Copy)]
struct SmallFloat {
    sign: u32,
    mask: u32,
    special: u32,
    has_inf: bool,
}

impl SmallFloat {
    fn classify(self, bits: u32) -> Option<&'static str> {
        if bits & self.mask != self.special {
            return None;
        }
        let mantissa = bits & !self.sign & !self.mask;
        Some(
            match (self.has_inf && mantissa == 0, bits & self.sign != 0) {
                (false, _) => "NaN",
                (true, false) => "inf",
                (true, true) => "-inf",
            },
        )
    }
}

/// The bit layouts of the small float types, and bytes per element in
/// `raw_data` (the float8 and float4 types are stored one per byte in
/// `int32_data`, packed in `raw_data`: float4 has no special values).
fn small_float(data_type: i32) -> Option<(SmallFloat, usize)> {
    let ieee = |sign, exponent| SmallFloat {
        sign,
        mask: exponent,
        special: exponent,
        has_inf: true,
    };
    let only = |sign, pattern| SmallFloat {
        sign,
        mask: 0xFF,
        special: pattern,
        has_inf: false,
    };
    Some(match data_type {
        FLOAT16 => (ieee(0x8000, 0x7C00), 2),
        BFLOAT16 => (ieee(0x8000, 0x7F80), 2),
        FLOAT8E5M2 => (ieee(0x80, 0x7C), 1),
        // E4M3FN: no infinity; S.1111.111 is NaN.
        FLOAT8E4M3FN => (
            SmallFloat {
                sign: 0x80,
                mask: 0x7F,
                special: 0x7F,
                has_inf: false,
            },
            1,
        ),
        // The FNUZ types: no infinity, no negative zero; 0x80 is NaN.
        FLOAT8E4M3FNUZ | FLOAT8E5M2FNUZ => (only(0, 0x80), 1),
        // E8M0: exponent only; 0xFF is NaN.
        FLOAT8E8M0 => (only(0, 0xFF), 1),
        _ => return None,
    })
}

fn type_name(data_type: i32) -> &'static str {
    match data_type {
        FLOAT => "float32",
        DOUBLE => "double",
        COMPLEX64 => "complex64",
        COMPLEX128 => "complex128",
        FLOAT16 => "float16",
        BFLOAT16 => "bfloat16",
        FLOAT8E4M3FN => "float8e4m3fn",
        FLOAT8E4M3FNUZ => "float8e4m3fnuz",
        FLOAT8E5M2 => "float8e5m2",
        FLOAT8E5M2FNUZ => "float8e5m2fnuz",
        FLOAT8E8M0 => "float8e8m0",
        _ => "a floating-point type",
    }
}

/// The first non-finite element of a tensor of any floating-point type,
/// from whichever field holds its values (a tensor of another type holds
/// no float and has none).
fn first_non_finite(t: &TensorProto) -> Option<NonFinite> {
    match t.data_type {
        // Complex values are pairs of the real type, stored the same way.
        FLOAT | COMPLEX64 => {
            first(t.float_data.iter().copied(), "float_data", f32_class).or_else(|| {
                first(
                    t.raw_data
                        .chunks_exact(4)
                        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                    "raw_data",
                    f32_class,
                )
            })
        }
        DOUBLE | COMPLEX128 => first(t.double_data.iter().copied(), "double_data", f64_class)
            .or_else(|| {
                first(
                    t.raw_data.chunks_exact(8).map(|b| {
                        f64::from_le_bytes(b.try_into().expect("chunks_exact gives 8 bytes"))
                    }),
                    "raw_data",
                    f64_class,
                )
            }),
        other => {
            let (layout, width) = small_float(other)?;
            // int32_data holds one element's bit pattern per entry.
            first(t.int32_data.iter().copied(), "int32_data", |v| {
                layout.classify(v as u32 & if width == 2 { 0xFFFF } else { 0xFF })
            })
            .or_else(|| {
                first(
                    t.raw_data.chunks_exact(width).map(|b| match b {
                        [lo, hi] => u32::from(u16::from_le_bytes([*lo, *hi])),
                        [byte] => u32::from(*byte),
                        _ => 0,
                    }),
                    "raw_data",
                    |bits| layout.classify(bits),
                )
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tensor(data_type: i32, raw: Vec<u8>) -> TensorProto {
        TensorProto {
            data_type,
            raw_data: raw,
            name: "t".into(),
            ..TensorProto::default()
        }
    }

    fn verdict(t: &TensorProto) -> Option<(usize, &'static str, &'static str)> {
        first_non_finite(t).map(|b| (b.index, b.value, b.field))
    }

    #[test]
    fn each_float_type_is_read_from_its_own_bits() {
        // float16: 1.0 = 0x3C00, +inf = 0x7C00, NaN = 0x7E00, -inf = 0xFC00.
        let half = |bits: &[u16]| bits.iter().flat_map(|b| b.to_le_bytes()).collect();
        assert_eq!(verdict(&tensor(FLOAT16, half(&[0x3C00, 0x7BFF]))), None);
        assert_eq!(
            verdict(&tensor(FLOAT16, half(&[0x3C00, 0x7E00]))),
            Some((1, "NaN", "raw_data"))
        );
        assert_eq!(
            verdict(&tensor(FLOAT16, half(&[0xFC00]))),
            Some((0, "-inf", "raw_data"))
        );
        // bfloat16: the top half of an f32.
        let inf = (f32::INFINITY.to_bits() >> 16) as u16;
        let max = (f32::MAX.to_bits() >> 16) as u16;
        assert_eq!(verdict(&tensor(BFLOAT16, half(&[max]))), None);
        assert_eq!(
            verdict(&tensor(BFLOAT16, half(&[max, inf]))),
            Some((1, "inf", "raw_data"))
        );
        // In int32_data, one pattern per entry.
        let typed = TensorProto {
            data_type: FLOAT16,
            int32_data: vec![0x3C00, 0x3C00, 0x7C01],
            ..TensorProto::default()
        };
        assert_eq!(verdict(&typed), Some((2, "NaN", "int32_data")));
        // double, raw and typed.
        let raw: Vec<u8> = [1.0f64, f64::NEG_INFINITY]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        assert_eq!(verdict(&tensor(DOUBLE, raw)), Some((1, "-inf", "raw_data")));
        let typed = TensorProto {
            data_type: COMPLEX128,
            double_data: vec![1.0, 2.0, 3.0, f64::NAN],
            ..TensorProto::default()
        };
        assert_eq!(verdict(&typed), Some((3, "NaN", "double_data")));
        // The float8 types: E4M3FN has NaN at S.1111.111 and 0x7E = 448 is
        // finite; E5M2 is IEEE-like; the FNUZ types' NaN is 0x80.
        assert_eq!(verdict(&tensor(FLOAT8E4M3FN, vec![0x7E, 0xFE])), None);
        assert_eq!(
            verdict(&tensor(FLOAT8E4M3FN, vec![0x7E, 0xFF])),
            Some((1, "NaN", "raw_data"))
        );
        assert_eq!(
            verdict(&tensor(FLOAT8E5M2, vec![0x7B, 0x7C])),
            Some((1, "inf", "raw_data"))
        );
        assert_eq!(verdict(&tensor(FLOAT8E5M2FNUZ, vec![0x7F, 0xFF])), None);
        assert_eq!(
            verdict(&tensor(FLOAT8E4M3FNUZ, vec![0x00, 0x80])),
            Some((1, "NaN", "raw_data"))
        );
        // Integer tensors hold no float: a 0xFF byte is 255.
        assert_eq!(verdict(&tensor(2, vec![0xFF; 8])), None);
    }
}
