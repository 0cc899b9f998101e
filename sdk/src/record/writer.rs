//! Writing recordings: chunked, indexed, zstd-compressed MCAP.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;

use super::cdr::CdrWriter;
use super::messages::{self, IMAGE, POSE_STAMPED, TWIST_STAMPED, WRENCH_STAMPED};
use super::{POSE_TOPIC, TWIST_TOPIC, WRENCH_TOPIC, base_topic, image_topic};
use crate::error::{Error, Result};
use crate::frame::{Frame, SensorId};

/// How to write.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RecorderOptions {
    /// Uncompressed bytes per chunk. A recorder killed mid-run loses at most
    /// the chunk it was filling. Default 4 MiB (about 10 images).
    pub chunk_bytes: u64,
    /// zstd level (1 is fast and what keeps two 60 Hz streams easy).
    pub zstd_level: u32,
}

impl Default for RecorderOptions {
    fn default() -> Self {
        RecorderOptions {
            chunk_bytes: 4 << 20,
            zstd_level: 1,
        }
    }
}

/// Writes one recording.
pub struct Recorder<W: Write + Seek = BufWriter<File>> {
    writer: Option<mcap::Writer<W>>,
    images: [u16; 2],
    bases: [u16; 2],
    twist: u16,
    pose: u16,
    wrench: u16,
    sequence: u32,
    cdr: CdrWriter,
    path: String,
}

fn mcap_err(path: &str) -> impl Fn(mcap::McapError) -> Error + '_ {
    move |e| Error::Decode {
        path: path.into(),
        reason: format!("writing MCAP: {e}"),
    }
}

impl Recorder {
    /// Creates (or truncates) `path`.
    pub fn create(path: impl AsRef<Path>, options: RecorderOptions) -> Result<Self> {
        let path = path.as_ref();
        let file = File::create(path).map_err(|error| Error::Io {
            path: path.to_owned(),
            error,
        })?;
        Recorder::new(
            BufWriter::with_capacity(1 << 20, file),
            &path.display().to_string(),
            options,
        )
    }
}

impl<W: Write + Seek> Recorder<W> {
    /// A recorder writing to `sink`; `name` names it in errors.
    pub fn new(sink: W, name: &str, options: RecorderOptions) -> Result<Self> {
        let err = mcap_err(name);
        let mut writer = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("libtactile ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(options.zstd_level)
            .chunk_size(Some(options.chunk_bytes))
            .create(sink)
            .map_err(&err)?;
        let mut schema = |name: &str| -> Result<u16> {
            let text = messages::schema_text(name).ok_or(Error::Internal("unknown schema"))?;
            writer
                .add_schema(name, "ros2msg", text.as_bytes())
                .map_err(&err)
        };
        let (image, twist, pose, wrench) = (
            schema(IMAGE)?,
            schema(TWIST_STAMPED)?,
            schema(POSE_STAMPED)?,
            schema(WRENCH_STAMPED)?,
        );
        let meta = BTreeMap::new();
        let mut channel = |schema: u16, topic: &str| {
            writer
                .add_channel(schema, topic, "cdr", &meta)
                .map_err(&err)
        };
        let images = [
            channel(image, image_topic(SensorId::Left))?,
            channel(image, image_topic(SensorId::Right))?,
        ];
        let bases = [
            channel(image, base_topic(SensorId::Left))?,
            channel(image, base_topic(SensorId::Right))?,
        ];
        let twist = channel(twist, TWIST_TOPIC)?;
        let pose = channel(pose, POSE_TOPIC)?;
        let wrench = channel(wrench, WRENCH_TOPIC)?;
        Ok(Recorder {
            writer: Some(writer),
            images,
            bases,
            twist,
            pose,
            wrench,
            sequence: 0,
            cdr: CdrWriter::default(),
            path: name.to_string(),
        })
    }

    fn put(&mut self, channel: u16, log_ns: u64, publish_ns: u64) -> Result<()> {
        let writer = self
            .writer
            .as_mut()
            .ok_or(Error::Internal("recorder already finished"))?;
        self.sequence = self.sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: self.sequence,
            log_time: log_ns,
            publish_time: publish_ns,
        };
        writer
            .write_to_known_channel(&header, self.cdr.finish())
            .map_err(mcap_err(&self.path))
    }

    /// Records a frame on its side's image topic (stamp = capture time; log
    /// time = receive time, when the host had it).
    pub fn image(&mut self, frame: &Frame) -> Result<()> {
        self.frame(self.images[frame.sensor.index()], frame)
    }

    /// Records a frame as its side's base (the undeformed image of a tare).
    pub fn base_image(&mut self, frame: &Frame) -> Result<()> {
        self.frame(self.bases[frame.sensor.index()], frame)
    }

    fn frame(&mut self, channel: u16, frame: &Frame) -> Result<()> {
        let (rows, cols) = frame.image.size();
        let frame_id = match frame.sensor {
            SensorId::Left => "gelslim_left",
            SensorId::Right => "gelslim_right",
        };
        messages::encode_image(
            &mut self.cdr,
            frame.capture_ns,
            frame_id,
            rows as u32,
            cols as u32,
            frame.image.as_bytes(),
        );
        self.put(
            channel,
            frame.receive_ns.max(frame.capture_ns),
            frame.capture_ns,
        )
    }

    /// Records the end-effector velocity (tool frame, m/s) at `t_ns`.
    pub fn twist(&mut self, t_ns: u64, linear: [f64; 3]) -> Result<()> {
        messages::encode_vectors(&mut self.cdr, t_ns, "tool", linear, [0.0; 3]);
        self.put(self.twist, t_ns, t_ns)
    }

    /// Records the end-effector pose (base frame, m; quaternion x, y, z, w).
    pub fn pose(&mut self, t_ns: u64, position: [f64; 3], orientation: [f64; 4]) -> Result<()> {
        messages::encode_pose(&mut self.cdr, t_ns, "base", position, orientation);
        self.put(self.pose, t_ns, t_ns)
    }

    /// Records the wrench at the end effector (tool frame, N and N·m).
    pub fn wrench(&mut self, t_ns: u64, force: [f64; 3], torque: [f64; 3]) -> Result<()> {
        messages::encode_vectors(&mut self.cdr, t_ns, "tool", force, torque);
        self.put(self.wrench, t_ns, t_ns)
    }

    /// Attaches a JSON document named `name` (an MCAP attachment of media
    /// type `application/json`), such as the controller's flight log when a
    /// fault stopped the robot during the recording.
    pub fn attach_json(&mut self, t_ns: u64, name: &str, json: &[u8]) -> Result<()> {
        let writer = self
            .writer
            .as_mut()
            .ok_or(Error::Internal("recorder already finished"))?;
        writer
            .attach(&mcap::Attachment {
                log_time: t_ns,
                create_time: t_ns,
                name: name.to_string(),
                media_type: "application/json".to_string(),
                data: std::borrow::Cow::Borrowed(json),
            })
            .map_err(mcap_err(&self.path))
    }

    /// Writes the summary and index and closes the file.
    pub fn finish(mut self) -> Result<()> {
        self.close()
    }

    fn close(&mut self) -> Result<()> {
        if let Some(mut writer) = self.writer.take() {
            writer.finish().map_err(mcap_err(&self.path))?;
            writer.into_inner().flush().map_err(|error| Error::Io {
                path: self.path.clone().into(),
                error,
            })?;
        }
        Ok(())
    }
}

impl<W: Write + Seek> Drop for Recorder<W> {
    fn drop(&mut self) {
        // A recorder dropped without finish (an error path) still leaves an
        // indexed file; errors here have nowhere to go.
        let _ = self.close();
    }
}
