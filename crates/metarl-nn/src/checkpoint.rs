//! Checkpoints: several named f32 tensors plus string metadata in one safetensors file, with a
//! checksum, written atomically.
//!
//! A checkpoint holds whatever a run needs to resume (`policy`, `value`, `adam.m`, `adam.v`,
//! normaliser statistics, ...) and string metadata (JSON values via [`Checkpoint::set_json`]).
//! The file is standard safetensors, so Python's `safetensors.safe_open` reads it.
//!
//! Three metadata keys are reserved: `metarl.kernels`, the [`crate::kernels::fingerprint`] of
//! the build that wrote the file (16 hex digits; older files lack it), `metarl.format`
//! (currently [`FORMAT`]) and `metarl.checksum`, the CRC-32 (IEEE, as `zlib.crc32`) as 8 lower-case hex digits over, in
//! order: for each tensor in name order, its name, `F32` and its shape; then each other
//! metadata entry in key order (key, value); then each tensor's little-endian data in name
//! order. Every string is preceded by its byte length and every shape entry is written as a
//! little-endian u64, so no two different contents hash the same bytes. Loading checks the
//! checksum, so a flipped bit anywhere in the file is an error, as are truncation and, on
//! access, a tensor of an unexpected shape: always [`Error::Corrupt`] naming the file and the
//! problem.

use crate::optim::Adam;
use metarl_core::checksum::Crc32;
use metarl_core::{Error, Result};
use safetensors::{Dtype, SafeTensors, tensor::TensorView};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// Value of the `metarl.format` metadata key written by this version.
pub const FORMAT: &str = "metarl-checkpoint-1";
const KEY_FORMAT: &str = "metarl.format";
const KEY_CHECKSUM: &str = "metarl.checksum";
const KEY_KERNELS: &str = "metarl.kernels";
const RESERVED_PREFIX: &str = "metarl.";

/// One named tensor: a shape and its row-major data.
#[derive(Clone, Debug, PartialEq)]
pub struct Tensor {
    shape: Vec<usize>,
    data: Vec<f32>,
}

impl Tensor {
    /// The shape (outermost dimension first).
    pub fn shape(&self) -> &[usize] {
        &self.shape
    }

    /// The row-major data.
    pub fn data(&self) -> &[f32] {
        &self.data
    }
}

/// Named tensors plus string metadata, saved as one safetensors file.
#[derive(Clone, Debug, PartialEq)]
pub struct Checkpoint {
    /// Where this checkpoint was loaded from (for error messages); `<memory>` otherwise.
    source: PathBuf,
    tensors: BTreeMap<String, Tensor>,
    metadata: BTreeMap<String, String>,
    /// The kernel fingerprint of the build that wrote the file (`None`: in memory, or a file
    /// from before the key).
    kernels: Option<u64>,
}

impl Default for Checkpoint {
    fn default() -> Self {
        Self::new()
    }
}

impl Checkpoint {
    /// An empty checkpoint.
    pub fn new() -> Self {
        Checkpoint {
            source: PathBuf::from("<memory>"),
            tensors: BTreeMap::new(),
            metadata: BTreeMap::new(),
            kernels: None,
        }
    }

    /// When the file was written by a build whose kernels compute other bits than this one's
    /// (another instruction set, or a version whose kernels changed): `(the file's, this
    /// build's)` kernel fingerprints. A run resumed from it continues correctly but not bit
    /// for bit as the uninterrupted run would have. `None` when they match, for files from
    /// before the fingerprint was recorded, and for checkpoints built in memory.
    pub fn written_by_other_kernels(&self) -> Option<(u64, u64)> {
        let ours = crate::kernels::fingerprint();
        self.kernels.filter(|&k| k != ours).map(|k| (k, ours))
    }

    /// The file this checkpoint was loaded from, or `<memory>`.
    pub fn source(&self) -> &Path {
        &self.source
    }

    fn corrupt(&self, what: impl Into<String>) -> Error {
        Error::Corrupt {
            path: self.source.clone(),
            what: what.into(),
        }
    }

    /// Adds (or replaces) tensor `name` with the given shape; `data.len()` must equal the
    /// product of `shape`.
    pub fn insert(&mut self, name: &str, shape: &[usize], data: &[f32]) -> Result<()> {
        if name.is_empty() || name == "__metadata__" {
            return Err(Error::invalid(
                "tensor name",
                name,
                "a non-empty name other than __metadata__",
            ));
        }
        let n: usize = shape.iter().product();
        if n != data.len() {
            return Err(Error::invalid(
                format!("tensor `{name}`"),
                format!("{} values", data.len()),
                format!("{n} values for shape {shape:?}"),
            ));
        }
        self.tensors.insert(
            name.to_string(),
            Tensor {
                shape: shape.to_vec(),
                data: data.to_vec(),
            },
        );
        Ok(())
    }

    /// Adds (or replaces) a 1-D tensor, e.g. a flat parameter vector.
    pub fn insert_vector(&mut self, name: &str, data: &[f32]) -> Result<()> {
        self.insert(name, &[data.len()], data)
    }

    /// Tensor names in sorted order.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.tensors.keys().map(|s| s.as_str())
    }

    /// The tensor `name`, if present.
    pub fn get(&self, name: &str) -> Option<&Tensor> {
        self.tensors.get(name)
    }

    /// The data of tensor `name`, which must exist and have exactly `shape`.
    pub fn tensor(&self, name: &str, shape: &[usize]) -> Result<&[f32]> {
        let t = self.tensors.get(name).ok_or_else(|| {
            let have: Vec<&str> = self.names().collect();
            self.corrupt(format!("no tensor `{name}` (tensors present: {have:?})"))
        })?;
        if t.shape != shape {
            return Err(self.corrupt(format!(
                "tensor `{name}` has shape {:?}, expected {shape:?}",
                t.shape
            )));
        }
        Ok(&t.data)
    }

    /// Copies the 1-D tensor `name` into `dst`, which fixes the expected length.
    pub fn read_vector(&self, name: &str, dst: &mut [f32]) -> Result<()> {
        let src = self.tensor(name, &[dst.len()])?;
        dst.copy_from_slice(src);
        Ok(())
    }

    /// Sets a metadata string. Keys starting with `metarl.` are reserved for the format and
    /// panic (they are constants in code, not user input).
    pub fn set_meta(&mut self, key: &str, value: impl Into<String>) {
        assert!(
            !key.starts_with(RESERVED_PREFIX),
            "metadata key `{key}` is reserved"
        );
        self.metadata.insert(key.to_string(), value.into());
    }

    /// The metadata string under `key`, if present.
    pub fn meta(&self, key: &str) -> Option<&str> {
        self.metadata.get(key).map(|s| s.as_str())
    }

    /// The metadata string under `key`, or an error naming the missing key.
    pub fn require_meta(&self, key: &str) -> Result<&str> {
        self.meta(key)
            .ok_or_else(|| self.corrupt(format!("no metadata entry `{key}`")))
    }

    /// Stores `value` as JSON under `key`.
    pub fn set_json<T: serde::Serialize>(&mut self, key: &str, value: &T) -> Result<()> {
        let s = serde_json::to_string(value)
            .map_err(|e| Error::Other(format!("cannot encode metadata `{key}` as JSON: {e}")))?;
        self.set_meta(key, s);
        Ok(())
    }

    /// Decodes the JSON stored under `key`.
    pub fn json<T: serde::de::DeserializeOwned>(&self, key: &str) -> Result<T> {
        let s = self.require_meta(key)?;
        serde_json::from_str(s)
            .map_err(|e| self.corrupt(format!("metadata `{key}` is not the expected JSON: {e}")))
    }

    /// Metadata entries (reserved keys excluded), sorted by key.
    pub fn metadata(&self) -> impl Iterator<Item = (&str, &str)> {
        self.metadata.iter().map(|(k, v)| (k.as_str(), v.as_str()))
    }

    /// Stores an Adam optimiser's state as tensors `{prefix}.m`, `{prefix}.v` and metadata
    /// `{prefix}.t`.
    pub fn insert_adam(&mut self, prefix: &str, adam: &Adam) -> Result<()> {
        self.insert_vector(&format!("{prefix}.m"), adam.m())?;
        self.insert_vector(&format!("{prefix}.v"), adam.v())?;
        self.set_meta(&format!("{prefix}.t"), adam.steps().to_string());
        Ok(())
    }

    /// Restores an Adam state stored by [`Checkpoint::insert_adam`]; the optimiser's length
    /// fixes the expected shapes.
    pub fn restore_adam(&self, prefix: &str, adam: &mut Adam) -> Result<()> {
        let n = adam.len();
        let m = self.tensor(&format!("{prefix}.m"), &[n])?.to_vec();
        let v = self.tensor(&format!("{prefix}.v"), &[n])?;
        let key = format!("{prefix}.t");
        let t: u64 = self
            .require_meta(&key)?
            .parse()
            .map_err(|e| self.corrupt(format!("metadata `{key}` is not a step count: {e}")))?;
        adam.set_state(&m, v, t)
    }

    /// The checksum of the contents, with `kernels` (the hex fingerprint the file records, if
    /// any) as one more metadata entry in key order.
    fn checksum(&self, kernels: Option<&str>) -> u32 {
        let mut c = Crc32::ieee();
        let put_str = |c: &mut Crc32, s: &str| {
            c.update(&(s.len() as u64).to_le_bytes());
            c.update(s.as_bytes());
        };
        for (name, t) in &self.tensors {
            put_str(&mut c, name);
            put_str(&mut c, "F32");
            c.update(&(t.shape.len() as u64).to_le_bytes());
            for &d in &t.shape {
                c.update(&(d as u64).to_le_bytes());
            }
        }
        let mut meta: BTreeMap<&str, &str> = self
            .metadata
            .iter()
            .map(|(k, v)| (k.as_str(), v.as_str()))
            .collect();
        if let Some(k) = kernels {
            meta.insert(KEY_KERNELS, k);
        }
        for (k, v) in meta {
            put_str(&mut c, k);
            put_str(&mut c, v);
        }
        let mut buf = Vec::new();
        for t in self.tensors.values() {
            f32_to_le(&t.data, &mut buf);
            c.update(&buf);
        }
        c.finish()
    }

    /// The file's bytes (safetensors with format, kernel fingerprint and checksum metadata).
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        self.to_bytes_with_kernels(&format!("{:016x}", crate::kernels::fingerprint()))
    }

    fn to_bytes_with_kernels(&self, kernels: &str) -> Result<Vec<u8>> {
        let bytes: Vec<(String, Vec<u8>, Vec<usize>)> = self
            .tensors
            .iter()
            .map(|(k, t)| {
                let mut b = Vec::new();
                f32_to_le(&t.data, &mut b);
                (k.clone(), b, t.shape.clone())
            })
            .collect();
        let mut views = Vec::with_capacity(bytes.len());
        for (name, b, shape) in &bytes {
            let v = TensorView::new(Dtype::F32, shape.clone(), b)
                .map_err(|e| Error::Other(format!("tensor `{name}`: {e}")))?;
            views.push((name.clone(), v));
        }
        let mut meta: HashMap<String, String> = self
            .metadata
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        meta.insert(KEY_FORMAT.into(), FORMAT.into());
        meta.insert(KEY_KERNELS.into(), kernels.into());
        meta.insert(
            KEY_CHECKSUM.into(),
            format!("{:08x}", self.checksum(Some(kernels))),
        );
        safetensors::serialize(views, Some(meta))
            .map_err(|e| Error::Other(format!("cannot serialise checkpoint: {e}")))
    }

    /// Parses checkpoint bytes; `path` names the source in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self> {
        let corrupt = |what: String| Error::Corrupt {
            path: path.to_path_buf(),
            what,
        };
        let st = SafeTensors::deserialize(bytes).map_err(|e| {
            corrupt(format!(
                "not a valid safetensors file (truncated or damaged?): {e}"
            ))
        })?;
        let (_, header) = SafeTensors::read_metadata(bytes)
            .map_err(|e| corrupt(format!("unreadable safetensors header: {e}")))?;
        let mut metadata: BTreeMap<String, String> = header
            .metadata()
            .clone()
            .unwrap_or_default()
            .into_iter()
            .collect();
        match metadata.remove(KEY_FORMAT).as_deref() {
            Some(FORMAT) => {}
            Some(other) => {
                return Err(corrupt(format!(
                    "unsupported checkpoint format `{other}` (expected `{FORMAT}`)"
                )));
            }
            None => {
                return Err(corrupt(format!(
                    "no `{KEY_FORMAT}` metadata: not a metarl checkpoint"
                )));
            }
        }
        let stored = metadata
            .remove(KEY_CHECKSUM)
            .ok_or_else(|| corrupt(format!("no `{KEY_CHECKSUM}` metadata")))?;
        let kernels_hex = metadata.remove(KEY_KERNELS);
        let mut tensors = BTreeMap::new();
        for (name, view) in st.tensors() {
            if view.dtype() != Dtype::F32 {
                return Err(corrupt(format!(
                    "tensor `{name}` has dtype {:?}; only F32 is supported",
                    view.dtype()
                )));
            }
            let data: Vec<f32> = view
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            tensors.insert(
                name,
                Tensor {
                    shape: view.shape().to_vec(),
                    data,
                },
            );
        }
        let mut ck = Checkpoint {
            source: path.to_path_buf(),
            tensors,
            metadata,
            kernels: None,
        };
        let computed = format!("{:08x}", ck.checksum(kernels_hex.as_deref()));
        if stored != computed {
            return Err(corrupt(format!(
                "checksum mismatch (stored {stored}, computed {computed}): the file is damaged"
            )));
        }
        if let Some(hex) = kernels_hex {
            ck.kernels =
                Some(u64::from_str_radix(&hex, 16).map_err(|_| {
                    corrupt(format!("`{KEY_KERNELS}` is `{hex}`, not 16 hex digits"))
                })?);
        }
        Ok(ck)
    }

    /// Writes the checkpoint to `path` atomically (temporary file, then rename).
    pub fn save(&self, path: &Path) -> Result<()> {
        metarl_core::io::write_atomic(path, &self.to_bytes()?)
    }

    /// The string metadata of a checkpoint file, from its header alone: the tensors are
    /// neither read nor verified (for a quick look at a large file, such as a study's
    /// progress; [`Checkpoint::load`] is what resumes from it).
    pub fn read_metadata(path: &Path) -> Result<BTreeMap<String, String>> {
        use std::io::Read;
        let corrupt = |what: String| Error::Corrupt {
            path: path.to_path_buf(),
            what,
        };
        let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
        let mut len = [0u8; 8];
        f.read_exact(&mut len)
            .map_err(|e| corrupt(format!("no safetensors header: {e}")))?;
        let len = u64::from_le_bytes(len);
        let size = f.metadata().map_err(|e| Error::io(path, e))?.len();
        if len > size.saturating_sub(8) {
            return Err(corrupt(format!(
                "header length {len} exceeds the file ({size} bytes)"
            )));
        }
        let mut header = vec![0u8; len as usize];
        f.read_exact(&mut header)
            .map_err(|e| corrupt(format!("truncated safetensors header: {e}")))?;
        #[derive(serde::Deserialize)]
        struct Header {
            #[serde(rename = "__metadata__", default)]
            metadata: BTreeMap<String, String>,
        }
        let mut metadata = serde_json::from_slice::<Header>(&header)
            .map_err(|e| corrupt(format!("unreadable safetensors header: {e}")))?
            .metadata;
        if metadata.remove(KEY_FORMAT).as_deref() != Some(FORMAT) {
            return Err(corrupt(format!(
                "no `{KEY_FORMAT}` = `{FORMAT}` metadata: not a metarl checkpoint"
            )));
        }
        metadata.remove(KEY_CHECKSUM);
        metadata.remove(KEY_KERNELS);
        Ok(metadata)
    }

    /// Reads and verifies a checkpoint file.
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = metarl_core::io::read(path)?;
        Self::from_bytes(&bytes, path)
    }
}

fn f32_to_le(data: &[f32], out: &mut Vec<u8>) {
    out.clear();
    out.reserve(data.len() * 4);
    for x in data {
        out.extend_from_slice(&x.to_le_bytes());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::optim::AdamConfig;

    fn sample() -> Checkpoint {
        let mut c = Checkpoint::new();
        c.insert("policy", &[2, 3], &[1.0, -2.0, 3.5, 0.0, 1e-30, f32::MAX])
            .unwrap();
        c.insert_vector("value", &[0.25; 5]).unwrap();
        let mut adam = Adam::new(5, AdamConfig::default());
        adam.step(&mut [0.0; 5], &[1.0, 2.0, 3.0, 4.0, 5.0]);
        c.insert_adam("adam", &adam).unwrap();
        c.set_meta("step", "1234");
        c.set_json(
            "obs_norm",
            &serde_json::json!({"mean": [0.5, 1.5], "count": 10}),
        )
        .unwrap();
        c
    }

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("metarl-nn-ckpt-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d.join(name)
    }

    fn corrupt_what(r: Result<Checkpoint>) -> String {
        match r {
            Err(Error::Corrupt { what, .. }) => what,
            other => panic!("expected Error::Corrupt, got {other:?}"),
        }
    }

    #[test]
    fn a_file_records_the_kernels_that_wrote_it() {
        let c = sample();
        assert_eq!(c.written_by_other_kernels(), None);
        let bytes = c.to_bytes().unwrap();
        let back = Checkpoint::from_bytes(&bytes, Path::new("a")).unwrap();
        assert_eq!(back.written_by_other_kernels(), None);
        assert_eq!(back.metadata, c.metadata);
        // As another build (or CPU) would have written it.
        let other = !crate::kernels::fingerprint();
        let forged = c.to_bytes_with_kernels(&format!("{other:016x}")).unwrap();
        let f = Checkpoint::from_bytes(&forged, Path::new("f")).unwrap();
        assert_eq!(
            f.written_by_other_kernels(),
            Some((other, crate::kernels::fingerprint()))
        );
        assert_eq!(f.metadata, c.metadata);
        // The fingerprint is covered by the checksum, and must be hex.
        let bad = c.to_bytes_with_kernels("not-hex-at-all!!").unwrap();
        let what = corrupt_what(Checkpoint::from_bytes(&bad, Path::new("g")));
        assert!(what.contains("metarl.kernels"), "{what}");
        let i = forged
            .windows(16)
            .position(|w| w == format!("{other:016x}").as_bytes())
            .unwrap();
        let mut flipped = forged.clone();
        flipped[i] ^= 1;
        let what = corrupt_what(Checkpoint::from_bytes(&flipped, Path::new("h")));
        assert!(what.contains("checksum"), "{what}");
    }

    #[test]
    fn crc32_matches_the_standard_check_value() {
        let mut c = Crc32::ieee();
        c.update(b"123456789");
        assert_eq!(c.finish(), 0xCBF4_3926);
        // Split updates and the 8-byte fast path give the same result.
        let data: Vec<u8> = (0..1000u32).map(|i| (i * 31 % 251) as u8).collect();
        let mut a = Crc32::ieee();
        a.update(&data);
        let mut b = Crc32::ieee();
        for ch in data.chunks(7) {
            b.update(ch);
        }
        assert_eq!(a.finish(), b.finish());
    }

    #[test]
    fn round_trip_through_a_file() {
        let c = sample();
        let p = tmp("round.safetensors");
        c.save(&p).unwrap();
        let back = Checkpoint::load(&p).unwrap();
        assert_eq!(back.tensors, c.tensors);
        assert_eq!(back.metadata, c.metadata);
        assert_eq!(back.source(), p.as_path());
        assert_eq!(back.tensor("policy", &[2, 3]).unwrap()[5], f32::MAX);
        assert_eq!(back.meta("step"), Some("1234"));
        let norm: serde_json::Value = back.json("obs_norm").unwrap();
        assert_eq!(norm["count"], 10);
        let mut adam = Adam::new(5, AdamConfig::default());
        back.restore_adam("adam", &mut adam).unwrap();
        assert_eq!(adam.steps(), 1);
        assert_eq!(adam.m(), c.tensor("adam.m", &[5]).unwrap());
        let mut v = [0f32; 5];
        back.read_vector("value", &mut v).unwrap();
        assert_eq!(v, [0.25; 5]);
    }

    #[test]
    fn metadata_reads_from_the_header_alone() {
        let c = sample();
        let p = tmp("meta.safetensors");
        c.save(&p).unwrap();
        assert_eq!(Checkpoint::read_metadata(&p).unwrap(), c.metadata);
        // Damaged tensor bytes do not matter to it (load still refuses the file) ...
        let mut bytes = std::fs::read(&p).unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 0xff;
        std::fs::write(&p, &bytes).unwrap();
        assert_eq!(Checkpoint::read_metadata(&p).unwrap(), c.metadata);
        assert!(Checkpoint::load(&p).is_err());
        // ... but a truncated header or another file is an error naming the problem.
        std::fs::write(&p, &bytes[..20]).unwrap();
        let e = Checkpoint::read_metadata(&p).unwrap_err().to_string();
        assert!(e.contains("header"), "{e}");
        let plain = safetensors::serialize(
            Vec::<(String, safetensors::tensor::TensorView<'_>)>::new(),
            None,
        )
        .unwrap();
        std::fs::write(&p, &plain).unwrap();
        let e = Checkpoint::read_metadata(&p).unwrap_err().to_string();
        assert!(e.contains("not a metarl checkpoint"), "{e}");
    }

    #[test]
    fn file_is_plain_safetensors() {
        let bytes = sample().to_bytes().unwrap();
        let st = SafeTensors::deserialize(&bytes).unwrap();
        let t = st.tensor("policy").unwrap();
        assert_eq!(t.shape(), &[2, 3]);
        assert_eq!(t.dtype(), Dtype::F32);
        assert_eq!(&t.data()[4..8], &(-2.0f32).to_le_bytes());
    }

    #[test]
    fn every_flipped_byte_is_detected() {
        let bytes = sample().to_bytes().unwrap();
        let p = Path::new("flip.safetensors");
        for i in 0..bytes.len() {
            for mask in [0x01u8, 0x80] {
                let mut b = bytes.clone();
                b[i] ^= mask;
                let r = Checkpoint::from_bytes(&b, p);
                assert!(
                    matches!(r, Err(Error::Corrupt { .. })),
                    "flip {mask:#x} at byte {i} of {} not detected",
                    bytes.len()
                );
            }
        }
        // A data flip is reported as a checksum mismatch, naming the file.
        let mut b = bytes.clone();
        let last = b.len() - 1;
        b[last] ^= 0x10;
        let err = Checkpoint::from_bytes(&b, p).unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("flip.safetensors") && msg.contains("checksum mismatch"),
            "{msg}"
        );
    }

    #[test]
    fn every_truncation_is_detected() {
        let bytes = sample().to_bytes().unwrap();
        for len in 0..bytes.len() {
            let what = corrupt_what(Checkpoint::from_bytes(&bytes[..len], Path::new("t")));
            assert!(what.contains("safetensors"), "at {len}: {what}");
        }
        let mut longer = bytes.clone();
        longer.push(0);
        corrupt_what(Checkpoint::from_bytes(&longer, Path::new("t")));
    }

    #[test]
    fn truncated_file_on_disk_names_path() {
        let p = tmp("trunc.safetensors");
        let bytes = sample().to_bytes().unwrap();
        std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
        let msg = Checkpoint::load(&p).unwrap_err().to_string();
        assert!(msg.contains("trunc.safetensors"), "{msg}");
        let missing = tmp("missing.safetensors");
        assert!(matches!(Checkpoint::load(&missing), Err(Error::Io { .. })));
    }

    #[test]
    fn wrong_shapes_and_missing_entries_are_named() {
        let c = Checkpoint::from_bytes(&sample().to_bytes().unwrap(), Path::new("c.st")).unwrap();
        let e = c.tensor("policy", &[3, 2]).unwrap_err().to_string();
        assert!(
            e.contains("c.st") && e.contains("`policy` has shape [2, 3], expected [3, 2]"),
            "{e}"
        );
        let mut short = [0f32; 4];
        let e = c.read_vector("value", &mut short).unwrap_err().to_string();
        assert!(e.contains("`value` has shape [5], expected [4]"), "{e}");
        let e = c.tensor("critic", &[1]).unwrap_err().to_string();
        assert!(e.contains("no tensor `critic`"), "{e}");
        let mut big = Adam::new(6, AdamConfig::default());
        assert!(c.restore_adam("adam", &mut big).is_err());
        assert!(c.json::<u32>("missing").is_err());
        assert!(
            c.json::<u32>("obs_norm").is_err(),
            "wrong JSON type is an error"
        );
    }

    #[test]
    fn foreign_files_are_rejected() {
        // Valid safetensors without metarl's metadata.
        let data = 1f32.to_le_bytes();
        let v = TensorView::new(Dtype::F32, vec![1], &data).unwrap();
        let bytes = safetensors::serialize([("x", v)], None).unwrap();
        let what = corrupt_what(Checkpoint::from_bytes(&bytes, Path::new("f")));
        assert!(what.contains("not a metarl checkpoint"), "{what}");
    }

    #[test]
    fn insert_checks_shapes_and_names() {
        let mut c = Checkpoint::new();
        assert!(c.insert("a", &[2, 2], &[0.0; 3]).is_err());
        assert!(c.insert("", &[1], &[0.0]).is_err());
        assert!(c.insert("__metadata__", &[1], &[0.0]).is_err());
        c.insert("empty", &[0], &[]).unwrap();
        let back = Checkpoint::from_bytes(&c.to_bytes().unwrap(), Path::new("e")).unwrap();
        assert_eq!(back.tensor("empty", &[0]).unwrap().len(), 0);
    }
}
