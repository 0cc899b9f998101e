//! The ROS 2 message types of the recording contract (docs/src/recording-format.md), their
//! schemas (`ros2msg`, dependencies appended as `MSG:` sections, as ROS 2
//! bag writers embed them) and their CDR encoding.

use super::ReadLimits;
use super::cdr::{CdrReader, CdrWriter};
use crate::error::{Error, Result};

const SEPARATOR: &str =
    "================================================================================\n";
const TIME: &str = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";
const HEADER: &str = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n";
const VECTOR3: &str = "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n";

fn schema(body: &str, deps: &[&str]) -> String {
    let mut s = body.to_string();
    for d in deps {
        s.push_str(SEPARATOR);
        s.push_str(d);
    }
    s
}

/// `sensor_msgs/msg/Image`.
pub const IMAGE: &str = "sensor_msgs/msg/Image";
/// `sensor_msgs/msg/CompressedImage`.
pub const COMPRESSED_IMAGE: &str = "sensor_msgs/msg/CompressedImage";
/// `geometry_msgs/msg/TwistStamped`.
pub const TWIST_STAMPED: &str = "geometry_msgs/msg/TwistStamped";
/// `geometry_msgs/msg/PoseStamped`.
pub const POSE_STAMPED: &str = "geometry_msgs/msg/PoseStamped";
/// `geometry_msgs/msg/WrenchStamped`.
pub const WRENCH_STAMPED: &str = "geometry_msgs/msg/WrenchStamped";

/// The `ros2msg` schema text of a message type.
pub fn schema_text(type_name: &str) -> Option<String> {
    Some(match type_name {
        IMAGE => schema(
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n",
            &[HEADER, TIME],
        ),
        TWIST_STAMPED => schema(
            "std_msgs/Header header\ngeometry_msgs/Twist twist\n",
            &[
                HEADER,
                TIME,
                "MSG: geometry_msgs/Twist\ngeometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n",
                VECTOR3,
            ],
        ),
        POSE_STAMPED => schema(
            "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
            &[
                HEADER,
                TIME,
                "MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
                "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n",
                "MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n",
            ],
        ),
        WRENCH_STAMPED => schema(
            "std_msgs/Header header\ngeometry_msgs/Wrench wrench\n",
            &[
                HEADER,
                TIME,
                "MSG: geometry_msgs/Wrench\ngeometry_msgs/Vector3 force\ngeometry_msgs/Vector3 torque\n",
                VECTOR3,
            ],
        ),
        COMPRESSED_IMAGE => schema(
            "std_msgs/Header header\nstring format\nuint8[] data\n",
            &[HEADER, TIME],
        ),
        _ => return None,
    })
}

/// A `std_msgs/Header`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Header {
    /// The stamp, ns since the clock's epoch.
    pub stamp_ns: u64,
    /// The frame of reference.
    pub frame_id: String,
}

fn write_header(w: &mut CdrWriter, stamp_ns: u64, frame_id: &str) {
    w.i32((stamp_ns / 1_000_000_000) as i32)
        .u32((stamp_ns % 1_000_000_000) as u32)
        .string(frame_id);
}

fn read_header(r: &mut CdrReader<'_>) -> Result<Header> {
    let sec = r.i32()?;
    let nanosec = r.u32()?;
    let frame_id = r.string()?.to_string();
    let stamp_ns = u64::try_from(sec).unwrap_or(0) * 1_000_000_000 + u64::from(nanosec);
    Ok(Header { stamp_ns, frame_id })
}

/// Encodes a `sensor_msgs/msg/Image` of RGB8 pixels.
pub(crate) fn encode_image(
    w: &mut CdrWriter,
    stamp_ns: u64,
    frame_id: &str,
    rows: u32,
    cols: u32,
    rgb: &[u8],
) {
    w.start();
    write_header(w, stamp_ns, frame_id);
    w.u32(rows)
        .u32(cols)
        .string("rgb8")
        .u8(0)
        .u32(cols * 3)
        .bytes(rgb);
}

/// A decoded image, its pixels borrowed from the message.
#[derive(Debug)]
pub struct ImageMsg<'a> {
    /// Header.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// `rgb8`, `bgr8`, `mono8`, ...
    pub encoding: &'a str,
    /// Bytes per row.
    pub step: u32,
    /// Pixels.
    pub data: &'a [u8],
}

/// Decodes a `sensor_msgs/msg/Image` within the default [`ReadLimits`].
pub fn decode_image(data: &[u8]) -> Result<ImageMsg<'_>> {
    decode_image_within(data, &ReadLimits::default())
}

/// Decodes a `sensor_msgs/msg/Image`, refusing one whose sizes are over
/// `limits` (or zero) before anything uses them, and one whose data does
/// not hold `height` rows of `step` bytes, each a row of `width` pixels of
/// a known encoding (`rgb8`, `bgr8`: 3 bytes; `mono8`: 1).
pub fn decode_image_within<'a>(data: &'a [u8], limits: &ReadLimits) -> Result<ImageMsg<'a>> {
    let mut r = CdrReader::new(data, IMAGE)?;
    let header = read_header(&mut r)?;
    let height = r.u32()?;
    let width = r.u32()?;
    for (field, value) in [("height", height), ("width", width)] {
        if value > limits.max_image_side {
            return Err(Error::invalid(
                IMAGE,
                format!(
                    "{field} {value} is over the limit of {} (ReadLimits::max_image_side)",
                    limits.max_image_side
                ),
            ));
        }
        if value == 0 {
            return Err(Error::invalid(
                IMAGE,
                format!("{field} 0 is under the limit of 1 (an image has pixels)"),
            ));
        }
    }
    let encoding = r.string()?;
    let _big_endian = r.u8()?;
    let step = r.u32()?;
    let data = r.bytes()?;
    let bytes_per_pixel = match encoding {
        "rgb8" | "bgr8" => 3,
        "mono8" => 1,
        _ => 1, // at least a byte a pixel; the reader refuses the encoding
    };
    if u64::from(step) < u64::from(width) * bytes_per_pixel {
        return Err(Error::invalid(
            IMAGE,
            format!("step {step} is shorter than a row of {width} {encoding} pixels"),
        ));
    }
    let need = u64::from(step) * u64::from(height);
    if (data.len() as u64) < need {
        return Err(Error::invalid(
            IMAGE,
            format!(
                "{} bytes of data for {height} rows of step {step} (width {width})",
                data.len()
            ),
        ));
    }
    Ok(ImageMsg {
        header,
        height,
        width,
        encoding,
        step,
        data,
    })
}

/// A decoded compressed image (`format` as image_transport writes it:
/// `jpeg`, `png`, `rgb8; jpeg compressed bgr8`, ...), its bytes borrowed.
#[derive(Debug)]
pub struct CompressedImageMsg<'a> {
    /// Header.
    pub header: Header,
    /// What the publisher says the bytes are.
    pub format: &'a str,
    /// The PNG or JPEG file.
    pub data: &'a [u8],
}

/// Decodes a `sensor_msgs/msg/CompressedImage` (the pixels stay compressed).
pub fn decode_compressed_image(data: &[u8]) -> Result<CompressedImageMsg<'_>> {
    let mut r = CdrReader::new(data, COMPRESSED_IMAGE)?;
    let header = read_header(&mut r)?;
    let format = r.string()?;
    let data = r.bytes()?;
    Ok(CompressedImageMsg {
        header,
        format,
        data,
    })
}

/// Encodes a `sensor_msgs/msg/CompressedImage` around `file` (PNG or JPEG).
#[cfg(test)]
pub(crate) fn encode_compressed_image(
    w: &mut CdrWriter,
    stamp_ns: u64,
    frame_id: &str,
    format: &str,
    file: &[u8],
) {
    w.start();
    write_header(w, stamp_ns, frame_id);
    w.string(format).bytes(file);
}

/// Encodes a stamped 3-vector pair (`TwistStamped`: linear, angular;
/// `WrenchStamped`: force, torque).
pub(crate) fn encode_vectors(
    w: &mut CdrWriter,
    stamp_ns: u64,
    frame_id: &str,
    a: [f64; 3],
    b: [f64; 3],
) {
    w.start();
    write_header(w, stamp_ns, frame_id);
    for v in a.iter().chain(&b) {
        w.f64(*v);
    }
}

/// Decodes a `TwistStamped` or `WrenchStamped`: header and two vectors.
pub fn decode_vectors(data: &[u8], what: &'static str) -> Result<(Header, [f64; 3], [f64; 3])> {
    let mut r = CdrReader::new(data, what)?;
    let header = read_header(&mut r)?;
    let mut v = [0.0; 6];
    for x in &mut v {
        *x = r.f64()?;
    }
    Ok((header, [v[0], v[1], v[2]], [v[3], v[4], v[5]]))
}

/// Encodes a `PoseStamped` (position, quaternion x, y, z, w).
pub(crate) fn encode_pose(
    w: &mut CdrWriter,
    stamp_ns: u64,
    frame_id: &str,
    position: [f64; 3],
    orientation: [f64; 4],
) {
    w.start();
    write_header(w, stamp_ns, frame_id);
    for v in position.iter().chain(&orientation) {
        w.f64(*v);
    }
}

/// Decodes a `PoseStamped`.
pub fn decode_pose(data: &[u8]) -> Result<(Header, [f64; 3], [f64; 4])> {
    let mut r = CdrReader::new(data, POSE_STAMPED)?;
    let header = read_header(&mut r)?;
    let mut v = [0.0; 7];
    for x in &mut v {
        *x = r.f64()?;
    }
    Ok((header, [v[0], v[1], v[2]], [v[3], v[4], v[5], v[6]]))
}
