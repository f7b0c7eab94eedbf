//! TensorBoard event files, written and read back without TensorFlow.
//!
//! The format is a sequence of TFRecords (`u64` length, masked CRC-32C of the length, payload,
//! masked CRC-32C of the payload), each payload a serialized `tensorflow.Event` protobuf. We
//! write the first record with `file_version = "brain.Event:2"` and then one event per scalar
//! with a `Summary.Value { tag, simple_value }`, which TensorBoard shows under Scalars.

use metarl_core::{Error, Result};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

pub use metarl_core::checksum::crc32c;

/// TFRecord's masking of a CRC (so that CRCs of CRCs are not trivially related).
pub fn masked_crc(data: &[u8]) -> u32 {
    let c = crc32c(data);
    (c.rotate_right(15)).wrapping_add(0xA282_EAD8)
}

fn varint(mut v: u64, out: &mut Vec<u8>) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn key(field: u32, wire: u32, out: &mut Vec<u8>) {
    varint(((field << 3) | wire) as u64, out);
}

fn bytes_field(field: u32, data: &[u8], out: &mut Vec<u8>) {
    key(field, 2, out);
    varint(data.len() as u64, out);
    out.extend_from_slice(data);
}

fn now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// Encodes an `Event` with an optional file version and optional scalar.
fn encode_event(
    wall_time: f64,
    step: i64,
    file_version: Option<&str>,
    scalar: Option<(&str, f32)>,
) -> Vec<u8> {
    let mut ev = Vec::with_capacity(64);
    key(1, 1, &mut ev);
    ev.extend_from_slice(&wall_time.to_le_bytes());
    if step != 0 {
        key(2, 0, &mut ev);
        varint(step as u64, &mut ev);
    }
    if let Some(v) = file_version {
        bytes_field(3, v.as_bytes(), &mut ev);
    }
    if let Some((tag, value)) = scalar {
        let mut val = Vec::with_capacity(tag.len() + 8);
        bytes_field(1, tag.as_bytes(), &mut val);
        key(2, 5, &mut val);
        val.extend_from_slice(&value.to_le_bytes());
        let mut summary = Vec::with_capacity(val.len() + 2);
        bytes_field(1, &val, &mut summary);
        bytes_field(5, &summary, &mut ev);
    }
    ev
}

fn frame(payload: &[u8], out: &mut Vec<u8>) {
    let len = (payload.len() as u64).to_le_bytes();
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc(&len).to_le_bytes());
    out.extend_from_slice(payload);
    out.extend_from_slice(&masked_crc(payload).to_le_bytes());
}

/// Appends scalar events to a new event file.
pub struct EventWriter {
    path: PathBuf,
    out: BufWriter<File>,
    buf: Vec<u8>,
}

impl EventWriter {
    /// Creates `dir/events.out.tfevents.<secs>.<host>.<pid>` and writes its version record.
    pub fn create(dir: &Path) -> Result<Self> {
        let host = std::fs::read_to_string("/etc/hostname")
            .ok()
            .map(|h| h.trim().to_string())
            .filter(|h| !h.is_empty() && !h.contains('/'))
            .unwrap_or_else(|| "localhost".into());
        let name = format!(
            "events.out.tfevents.{}.{host}.{}",
            now() as u64,
            std::process::id()
        );
        let path = dir.join(name);
        let file = File::create(&path).map_err(|e| Error::io(&path, e))?;
        let mut w = EventWriter {
            path,
            out: BufWriter::new(file),
            buf: Vec::new(),
        };
        w.write_payload(&encode_event(now(), 0, Some("brain.Event:2"), None))?;
        Ok(w)
    }

    /// Creates `dir` if needed, deletes the event files already in it and starts a new one:
    /// a run rewritten from a record (a study's curve so far) rather than appended to.
    pub fn replace(dir: &Path) -> Result<Self> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        for entry in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
            let path = entry.map_err(|e| Error::io(dir, e))?.path();
            let is_events = path
                .file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("events.out.tfevents."));
            if is_events {
                std::fs::remove_file(&path).map_err(|e| Error::io(&path, e))?;
            }
        }
        Self::create(dir)
    }

    fn write_payload(&mut self, payload: &[u8]) -> Result<()> {
        self.buf.clear();
        frame(payload, &mut self.buf);
        self.out
            .write_all(&self.buf)
            .map_err(|e| Error::io(&self.path, e))
    }

    /// Adds one scalar.
    pub fn add_scalar(&mut self, tag: &str, step: i64, value: f32) -> Result<()> {
        let ev = encode_event(now(), step, None, Some((tag, value)));
        self.write_payload(&ev)
    }

    /// Flushes buffered records to the file.
    pub fn flush(&mut self) -> Result<()> {
        self.out.flush().map_err(|e| Error::io(&self.path, e))
    }

    /// The event file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// A scalar read back from an event file.
#[derive(Clone, Debug, PartialEq)]
pub struct Scalar {
    /// Tag (the metric name).
    pub tag: String,
    /// Step.
    pub step: i64,
    /// Value.
    pub value: f32,
    /// Seconds since the Unix epoch when it was written.
    pub wall_time: f64,
}

/// Everything [`read_events`] found.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EventFile {
    /// The `file_version` of the first record.
    pub file_version: Option<String>,
    /// Scalars in file order.
    pub scalars: Vec<Scalar>,
}

impl EventFile {
    /// The `(step, value)` pairs of one tag, in file order.
    pub fn series(&self, tag: &str) -> Vec<(i64, f32)> {
        self.scalars
            .iter()
            .filter(|s| s.tag == tag)
            .map(|s| (s.step, s.value))
            .collect()
    }
}

struct Cursor<'a> {
    data: &'a [u8],
    pos: usize,
}

impl<'a> Cursor<'a> {
    fn varint(&mut self) -> Option<u64> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let b = *self.data.get(self.pos)?;
            self.pos += 1;
            v |= ((b & 0x7F) as u64) << shift;
            if b & 0x80 == 0 {
                return Some(v);
            }
        }
        None
    }
    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        let s = self.data.get(self.pos..self.pos.checked_add(n)?)?;
        self.pos += n;
        Some(s)
    }
    fn fields(mut self) -> Option<Vec<(u32, Field<'a>)>> {
        let mut out = Vec::new();
        while self.pos < self.data.len() {
            let k = self.varint()?;
            let (field, wire) = ((k >> 3) as u32, (k & 7) as u32);
            let f = match wire {
                0 => Field::Varint(self.varint()?),
                1 => Field::Fixed64(u64::from_le_bytes(self.take(8)?.try_into().ok()?)),
                2 => {
                    let n = self.varint()? as usize;
                    Field::Bytes(self.take(n)?)
                }
                5 => Field::Fixed32(u32::from_le_bytes(self.take(4)?.try_into().ok()?)),
                _ => return None,
            };
            out.push((field, f));
        }
        Some(out)
    }
}

enum Field<'a> {
    Varint(u64),
    Fixed64(u64),
    Bytes(&'a [u8]),
    Fixed32(u32),
}

fn parse_fields(data: &[u8]) -> Option<Vec<(u32, Field<'_>)>> {
    Cursor { data, pos: 0 }.fields()
}

/// Reads an event file, checking every record's CRCs, and returns its scalars.
pub fn read_events(path: &Path) -> Result<EventFile> {
    let data = metarl_core::io::read(path)?;
    let corrupt = |what: String| Error::Corrupt {
        path: path.to_path_buf(),
        what,
    };
    let mut pos = 0;
    let mut out = EventFile::default();
    let mut record = 0;
    while pos < data.len() {
        let header = data
            .get(pos..pos + 12)
            .ok_or_else(|| corrupt(format!("record {record}: truncated header")))?;
        let len_bytes = &header[..8];
        let len = u64::from_le_bytes(len_bytes.try_into().unwrap_or([0; 8])) as usize;
        if u32::from_le_bytes(header[8..12].try_into().unwrap_or([0; 4])) != masked_crc(len_bytes) {
            return Err(corrupt(format!("record {record}: length CRC mismatch")));
        }
        let payload = data
            .get(pos + 12..pos + 12 + len)
            .ok_or_else(|| corrupt(format!("record {record}: truncated payload")))?;
        let crc = data
            .get(pos + 12 + len..pos + 16 + len)
            .ok_or_else(|| corrupt(format!("record {record}: truncated CRC")))?;
        if u32::from_le_bytes(crc.try_into().unwrap_or([0; 4])) != masked_crc(payload) {
            return Err(corrupt(format!("record {record}: payload CRC mismatch")));
        }
        let fields = parse_fields(payload)
            .ok_or_else(|| corrupt(format!("record {record}: bad protobuf")))?;
        let mut step = 0i64;
        let mut wall_time = 0.0;
        let mut values = Vec::new();
        for (f, v) in fields {
            match (f, v) {
                (1, Field::Fixed64(t)) => wall_time = f64::from_bits(t),
                (2, Field::Varint(s)) => step = s as i64,
                (3, Field::Bytes(b)) => {
                    out.file_version = Some(String::from_utf8_lossy(b).into_owned())
                }
                (5, Field::Bytes(summary)) => {
                    for (sf, sv) in parse_fields(summary).unwrap_or_default() {
                        if let (1, Field::Bytes(val)) = (sf, sv) {
                            let (mut tag, mut value) = (String::new(), None);
                            for (vf, vv) in parse_fields(val).unwrap_or_default() {
                                match (vf, vv) {
                                    (1, Field::Bytes(t)) => {
                                        tag = String::from_utf8_lossy(t).into_owned()
                                    }
                                    (2, Field::Fixed32(x)) => value = Some(f32::from_bits(x)),
                                    _ => {}
                                }
                            }
                            if let Some(value) = value {
                                values.push((tag, value));
                            }
                        }
                    }
                }
                (_, Field::Fixed64(_) | Field::Fixed32(_) | Field::Varint(_) | Field::Bytes(_)) => {
                }
            }
        }
        for (tag, value) in values {
            out.scalars.push(Scalar {
                tag,
                step,
                value,
                wall_time,
            });
        }
        pos += 16 + len;
        record += 1;
    }
    Ok(out)
}

/// Finds the event file in a folder.
pub fn find_event_file(dir: &Path) -> Option<PathBuf> {
    std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .find(|p| {
            p.file_name()
                .map(|n| n.to_string_lossy().starts_with("events.out.tfevents."))
                .unwrap_or(false)
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_matches_the_standard_check_value() {
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(crc32c(b""), 0);
    }

    #[test]
    fn scalars_round_trip_and_corruption_is_caught() {
        let dir = std::env::temp_dir().join(format!("metarl-tb-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut w = EventWriter::create(&dir).unwrap();
        for step in 0..50 {
            w.add_scalar("return", step, step as f32 * 0.5).unwrap();
            w.add_scalar("epsilon", step, 1.0 / (1 + step) as f32)
                .unwrap();
        }
        w.flush().unwrap();
        let path = w.path().to_path_buf();
        drop(w);
        assert_eq!(find_event_file(&dir).as_deref(), Some(path.as_path()));
        let ev = read_events(&path).unwrap();
        assert_eq!(ev.file_version.as_deref(), Some("brain.Event:2"));
        assert_eq!(ev.scalars.len(), 100);
        let s = &ev.scalars[20];
        assert_eq!((s.tag.as_str(), s.step, s.value), ("return", 10, 5.0));
        assert!(s.wall_time > 1.7e9, "wall time {}", s.wall_time);
        let mut bytes = std::fs::read(&path).unwrap();
        let n = bytes.len();
        bytes[n - 10] ^= 0xFF;
        std::fs::write(&path, &bytes).unwrap();
        let e = read_events(&path).unwrap_err().to_string();
        assert!(e.contains("CRC mismatch"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
