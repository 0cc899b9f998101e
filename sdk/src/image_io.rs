//! PNG files in and out, as [`RgbImage`].
//!
//! PNG is lossless, so any conforming decoder gives the same pixels as the
//! reference pipeline's `cv2.imread`; gray, palette, alpha and 16-bit files
//! are normalised to 8-bit RGB.

use std::fs::File;
use std::io::{BufReader, BufWriter};
use std::path::Path;

use crate::error::{Error, Result};
use crate::frame::RgbImage;

/// Reads a PNG file as 8-bit RGB.
pub fn read_png(path: impl AsRef<Path>) -> Result<RgbImage> {
    let path = path.as_ref();
    let file = File::open(path).map_err(|error| Error::Io {
        path: path.to_owned(),
        error,
    })?;
    decode_png(BufReader::new(file), png::Limits::default().bytes).map_err(|reason| Error::Decode {
        path: path.to_owned(),
        reason,
    })
}

/// Largest image decoded, pixels (a 4096 × 4096 camera); a header
/// claiming more is refused before anything is allocated.
pub(crate) const MAX_DECODED_PIXELS: usize = 4096 * 4096;

/// Decodes an image held in memory, PNG or JPEG (told apart by their magic
/// bytes, not by a format string), as 8-bit RGB. The error says why not.
pub(crate) fn decode_compressed(bytes: &[u8]) -> std::result::Result<RgbImage, String> {
    const PNG_MAGIC: &[u8] = b"\x89PNG\r\n\x1a\n";
    const JPEG_MAGIC: &[u8] = &[0xFF, 0xD8, 0xFF];
    if bytes.starts_with(PNG_MAGIC) {
        decode_png(std::io::Cursor::new(bytes), MAX_DECODED_PIXELS * 8)
    } else if bytes.starts_with(JPEG_MAGIC) {
        decode_jpeg(bytes)
    } else {
        Err(format!(
            "neither PNG nor JPEG (starts {:02x?})",
            &bytes[..bytes.len().min(4)]
        ))
    }
}

/// PNG from `r` as 8-bit RGB (gray, palette, alpha and 16-bit normalised),
/// allocating at most `limit_bytes`.
fn decode_png<R: std::io::BufRead + std::io::Seek>(
    r: R,
    limit_bytes: usize,
) -> std::result::Result<RgbImage, String> {
    let unreadable = |e: png::DecodingError| format!("not a readable PNG image ({e})");
    let mut decoder = png::Decoder::new_with_limits(r, png::Limits { bytes: limit_bytes });
    decoder.set_transformations(png::Transformations::normalize_to_color8());
    let mut reader = decoder.read_info().map_err(unreadable)?;
    // The output buffer is ours, outside the decoder's limits: check the
    // size the header claims before allocating it.
    let (w, h) = (reader.info().width as usize, reader.info().height as usize);
    if w.saturating_mul(h) > MAX_DECODED_PIXELS {
        return Err(format!(
            "a {w}x{h} PNG image, more than {MAX_DECODED_PIXELS} pixels"
        ));
    }
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| "image too large".to_string())?;
    let mut buf = vec![0u8; size];
    let info = reader.next_frame(&mut buf).map_err(unreadable)?;
    let (rows, cols) = (info.height as usize, info.width as usize);
    let pixels = rows * cols;
    let rgb = match info.color_type {
        png::ColorType::Rgb => {
            buf.truncate(pixels * 3);
            buf
        }
        png::ColorType::Rgba => buf[..pixels * 4]
            .chunks_exact(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect(),
        png::ColorType::Grayscale => buf[..pixels].iter().flat_map(|&g| [g, g, g]).collect(),
        png::ColorType::GrayscaleAlpha => buf[..pixels * 2]
            .chunks_exact(2)
            .flat_map(|p| [p[0], p[0], p[0]])
            .collect(),
        png::ColorType::Indexed => return Err("palette image was not expanded".into()),
    };
    RgbImage::from_vec(rows, cols, rgb).map_err(|e| e.to_string())
}

/// Baseline or progressive JPEG as 8-bit RGB (gray expanded).
fn decode_jpeg(bytes: &[u8]) -> std::result::Result<RgbImage, String> {
    let unreadable = |e: jpeg_decoder::Error| format!("not a readable JPEG image ({e})");
    let mut decoder = jpeg_decoder::Decoder::new(bytes);
    decoder.read_info().map_err(unreadable)?;
    let info = decoder
        .info()
        .ok_or_else(|| "a JPEG image without a frame header".to_string())?;
    let (rows, cols) = (usize::from(info.height), usize::from(info.width));
    if rows * cols > MAX_DECODED_PIXELS {
        return Err(format!(
            "a {cols}x{rows} JPEG image, more than {MAX_DECODED_PIXELS} pixels"
        ));
    }
    decoder.set_max_decoding_buffer_size(MAX_DECODED_PIXELS * 4);
    let pixels = decoder.decode().map_err(unreadable)?;
    let rgb = match info.pixel_format {
        jpeg_decoder::PixelFormat::RGB24 => pixels,
        jpeg_decoder::PixelFormat::L8 => pixels.iter().flat_map(|&g| [g, g, g]).collect(),
        other => return Err(format!("a {other:?} JPEG image (supported: RGB and gray)")),
    };
    RgbImage::from_vec(rows, cols, rgb).map_err(|e| e.to_string())
}

/// Writes an RGB image as PNG.
pub fn write_png(path: impl AsRef<Path>, image: &RgbImage) -> Result<()> {
    let path = path.as_ref();
    let io_err = |error| Error::Io {
        path: path.to_owned(),
        error,
    };
    let file = File::create(path).map_err(io_err)?;
    let encode_err = |e: png::EncodingError| Error::Io {
        path: path.to_owned(),
        error: std::io::Error::other(e.to_string()),
    };
    let mut encoder = png::Encoder::new(
        BufWriter::new(file),
        image.cols() as u32,
        image.rows() as u32,
    );
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().map_err(encode_err)?;
    writer
        .write_image_data(image.as_bytes())
        .map_err(encode_err)?;
    writer.finish().map_err(encode_err)
}

/// One sample of a sensor pair on disk: base and current image per side.
#[derive(Debug, Clone)]
pub struct SamplePair {
    /// The files' common prefix (`pair00` for `pair00_left_base.png`).
    pub name: String,
    /// `(base, current)` of the left sensor.
    pub left: (RgbImage, RgbImage),
    /// `(base, current)` of the right sensor.
    pub right: (RgbImage, RgbImage),
}

/// Reads every sample pair in `dir`, named like the reference data:
/// `<name>_left_base.png`, `<name>_left_current.png`, `<name>_right_base.png`,
/// `<name>_right_current.png`. Sorted by name.
///
/// Errors: the folder cannot be read, holds no pair, a pair is incomplete,
/// an image is unreadable, or a pair's images differ in size.
pub fn read_sample_pairs(dir: impl AsRef<Path>) -> Result<Vec<SamplePair>> {
    let dir = dir.as_ref();
    let io = |error| Error::Io {
        path: dir.to_owned(),
        error,
    };
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .map_err(io)?
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let file = e.file_name().into_string().ok()?;
            file.strip_suffix("_left_base.png").map(str::to_owned)
        })
        .collect();
    names.sort();
    if names.is_empty() {
        return Err(Error::Decode {
            path: dir.to_owned(),
            reason: "no sample pairs (<name>_left_base.png and its three companions)".into(),
        });
    }
    names
        .into_iter()
        .map(|name| {
            let load =
                |side: &str, which: &str| read_png(dir.join(format!("{name}_{side}_{which}.png")));
            let pair = SamplePair {
                left: (load("left", "base")?, load("left", "current")?),
                right: (load("right", "base")?, load("right", "current")?),
                name,
            };
            let size = pair.left.0.size();
            for (what, img) in [
                ("left current", &pair.left.1),
                ("right base", &pair.right.0),
                ("right current", &pair.right.1),
            ] {
                if img.size() != size {
                    return Err(Error::Decode {
                        path: dir.join(format!("{}_{}.png", pair.name, what.replace(' ', "_"))),
                        reason: format!(
                            "{what} image is {}x{}, the left base is {}x{}",
                            img.rows(),
                            img.cols(),
                            size.0,
                            size.1
                        ),
                    });
                }
            }
            Ok(pair)
        })
        .collect()
}
