//! Checkpoints: named f32/f64 arrays and a JSON metadata document in one safetensors file,
//! written atomically. Weights, Adam moments, normaliser statistics and the environments'
//! replay cursors are arrays; counters and RNG state are metadata.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use safetensors::{Dtype, SafeTensors};

use super::files::write_atomic;
use crate::error::{Error, Result};

#[derive(Clone, Debug, PartialEq)]
pub enum Array {
    F32(Vec<usize>, Vec<f32>),
    F64(Vec<usize>, Vec<f64>),
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct Checkpoint {
    pub arrays: BTreeMap<String, Array>,
    pub meta: serde_json::Map<String, serde_json::Value>,
}

/// The format tag every checkpoint carries.
pub const FORMAT: &str = "crane-rl-checkpoint/1";

/// The metadata key of [`digest`]: files written before it existed carry none and are read
/// without the check.
const DIGEST: &str = "arrays_fnv1a64";

/// The arrays whose values must all be finite: the weights, Adam's moments and the normalisers'
/// statistics (training stops before it would save a non-finite one). Others, such as the
/// recent episodes' success flags, hold NaN where an environment reports no such thing.
const FINITE: [&str; 4] = ["param.", "adam.", "obs_rms.", "ret_rms."];

/// FNV-1a (64 bits) over every array's name, dtype, shape and little-endian values, in name
/// order: a byte flipped in the file's data is refused on loading instead of read as a weight.
/// Written here rather than taken from a crate: a dozen lines, and no speed to gain (a
/// checkpoint of 100,000 weights hashes in well under a millisecond).
fn digest(arrays: &BTreeMap<String, Array>) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: &[u8]| {
        for &b in bytes {
            h = (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    for (name, a) in arrays {
        eat(name.as_bytes());
        let (tag, shape) = match a {
            Array::F32(s, _) => (b"f32", s),
            Array::F64(s, _) => (b"f64", s),
        };
        eat(tag);
        shape.iter().for_each(|d| eat(&(*d as u64).to_le_bytes()));
        match a {
            Array::F32(_, v) => v.iter().for_each(|x| eat(&x.to_le_bytes())),
            Array::F64(_, v) => v.iter().for_each(|x| eat(&x.to_le_bytes())),
        }
    }
    h
}

impl Checkpoint {
    pub fn save(&self, path: &Path) -> Result<()> {
        let bytes: Vec<(String, Vec<u8>, Dtype, Vec<usize>)> = self
            .arrays
            .iter()
            .map(|(k, a)| match a {
                Array::F32(s, v) => (
                    k.clone(),
                    v.iter().flat_map(|x| x.to_le_bytes()).collect(),
                    Dtype::F32,
                    s.clone(),
                ),
                Array::F64(s, v) => (
                    k.clone(),
                    v.iter().flat_map(|x| x.to_le_bytes()).collect(),
                    Dtype::F64,
                    s.clone(),
                ),
            })
            .collect();
        let views = bytes
            .iter()
            .map(|(k, b, d, s)| {
                safetensors::tensor::TensorView::new(*d, s.clone(), b).map(|v| (k.clone(), v))
            })
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| Error::Runtime(format!("checkpoint: {e}")))?;
        let mut meta = HashMap::new();
        let mut m = self.meta.clone();
        m.insert("format".into(), FORMAT.into());
        m.insert(
            DIGEST.into(),
            format!("{:016x}", digest(&self.arrays)).into(),
        );
        meta.insert(
            "crane_rl".to_string(),
            serde_json::Value::Object(m).to_string(),
        );
        let data = safetensors::serialize(views, Some(meta))
            .map_err(|e| Error::Runtime(format!("checkpoint: {e}")))?;
        write_atomic(path, &data)
    }

    pub fn load(path: &Path) -> Result<Self> {
        let bad = |message: String| Error::BadFile {
            path: path.to_path_buf(),
            message,
        };
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        let st = SafeTensors::deserialize(&bytes)
            .map_err(|e| bad(format!("not a safetensors checkpoint ({e})")))?;
        let (_, header) = SafeTensors::read_metadata(&bytes)
            .map_err(|e| bad(format!("unreadable header ({e})")))?;
        let meta_text = header
            .metadata()
            .as_ref()
            .and_then(|m| m.get("crane_rl"))
            .ok_or_else(|| bad("not a crane-rl checkpoint (no crane_rl metadata)".into()))?;
        let meta: serde_json::Map<String, serde_json::Value> = serde_json::from_str(meta_text)
            .map_err(|e| bad(format!("metadata is not JSON ({e})")))?;
        if meta.get("format").and_then(|v| v.as_str()) != Some(FORMAT) {
            return Err(bad(format!(
                "unknown checkpoint format (expected {FORMAT})"
            )));
        }
        let mut arrays = BTreeMap::new();
        for (name, view) in st.tensors() {
            let shape = view.shape().to_vec();
            let data = view.data();
            let a = match view.dtype() {
                Dtype::F32 => Array::F32(
                    shape,
                    data.chunks_exact(4)
                        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                        .collect(),
                ),
                Dtype::F64 => Array::F64(
                    shape,
                    data.chunks_exact(8)
                        .map(|c| {
                            f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]])
                        })
                        .collect(),
                ),
                other => return Err(bad(format!("array {name} has unsupported dtype {other:?}"))),
            };
            arrays.insert(name, a);
        }
        if let Some(want) = meta.get(DIGEST) {
            let got = format!("{:016x}", digest(&arrays));
            if want.as_str() != Some(got.as_str()) {
                return Err(bad(format!(
                    "damaged: its arrays do not match the digest it was written with ({want} recorded, {got} read)"
                )));
            }
        }
        for (name, a) in &arrays {
            let finite = match a {
                Array::F32(_, v) => v.iter().position(|x| !x.is_finite()),
                Array::F64(_, v) => v.iter().position(|x| !x.is_finite()),
            };
            if let (true, Some(i)) = (FINITE.iter().any(|p| name.starts_with(p)), finite) {
                return Err(bad(format!(
                    "array `{name}` holds a non-finite value at index {i}"
                )));
            }
        }
        let mut meta = meta;
        meta.remove(DIGEST);
        Ok(Checkpoint { arrays, meta })
    }

    pub fn f32s(&self, path: &Path, name: &str) -> Result<&[f32]> {
        match self.arrays.get(name) {
            Some(Array::F32(_, v)) => Ok(v),
            _ => Err(Error::BadFile {
                path: path.into(),
                message: format!("checkpoint has no f32 array `{name}`"),
            }),
        }
    }

    pub fn f64s(&self, path: &Path, name: &str) -> Result<&[f64]> {
        match self.arrays.get(name) {
            Some(Array::F64(_, v)) => Ok(v),
            _ => Err(Error::BadFile {
                path: path.into(),
                message: format!("checkpoint has no f64 array `{name}`"),
            }),
        }
    }

    pub fn u64_meta(&self, path: &Path, key: &str) -> Result<u64> {
        // u64s are stored as strings: JSON numbers lose precision past 2^53.
        self.meta
            .get(key)
            .and_then(|v| v.as_str())
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| Error::BadFile {
                path: path.into(),
                message: format!("checkpoint metadata lacks `{key}`"),
            })
    }

    /// Stores a one-dimensional f64 array under `name`.
    pub fn put_f64s(&mut self, name: String, v: &[f64]) {
        self.arrays
            .insert(name, Array::F64(vec![v.len()], v.to_vec()));
    }

    pub fn set_u64(&mut self, key: &str, v: u64) {
        self.meta.insert(key.into(), v.to_string().into());
    }

    /// Stores a float; −∞, +∞ and NaN as distinct strings ([`crate::json`]), not as `null`.
    pub fn set_f64(&mut self, key: &str, v: f64) {
        self.meta.insert(key.into(), crate::json::number(v));
    }

    /// A float [`set_f64`](Self::set_f64) stored; `None` if the key is absent or not one.
    pub fn f64_meta(&self, key: &str) -> Option<f64> {
        self.meta.get(key).and_then(crate::json::to_f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roundtrip_and_refusals() {
        let dir = std::env::temp_dir().join(format!("crane-rl-ckpt-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("c.safetensors");
        let mut c = Checkpoint::default();
        c.arrays.insert(
            "w".into(),
            Array::F32(vec![2, 2], vec![1.0, -2.5, 3.0, f32::MIN_POSITIVE]),
        );
        c.arrays.insert("m".into(), Array::F64(vec![1], vec![0.1]));
        c.set_u64("rng0", u64::MAX);
        // Metadata numbers come back bit for bit: normaliser counts (1e-4 + a whole number of
        // rows) and evaluation means, as the resume needs them.
        let numbers: Vec<f64> = (0..2000)
            .map(|k| 1e-4 + 512.0 * k as f64)
            .chain((1..2000).map(|k| -200.0 + 0.1 * k as f64 / 3.0))
            .chain([f64::MIN_POSITIVE, 1.0 / 3.0, 2f64.sqrt() * 1e300])
            .collect();
        c.meta.insert("numbers".into(), numbers.clone().into());
        c.save(&p).unwrap();
        let d = Checkpoint::load(&p).unwrap();
        let back: Vec<f64> = d.meta["numbers"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        for (a, b) in numbers.iter().zip(&back) {
            assert_eq!(a.to_bits(), b.to_bits(), "{a:e} read back as {b:e}");
        }
        assert_eq!(d.arrays, c.arrays);
        assert_eq!(d.u64_meta(&p, "rng0").unwrap(), u64::MAX);
        // Non-finite floats come back as themselves, not as one indistinct null.
        for (k, v) in [
            ("lo", f64::NEG_INFINITY),
            ("hi", f64::INFINITY),
            ("nan", f64::NAN),
        ] {
            c.set_f64(k, v);
        }
        c.set_f64("third", 1.0 / 3.0);
        c.save(&p).unwrap();
        let d = Checkpoint::load(&p).unwrap();
        assert_eq!(d.f64_meta("lo"), Some(f64::NEG_INFINITY));
        assert_eq!(d.f64_meta("hi"), Some(f64::INFINITY));
        assert!(d.f64_meta("nan").is_some_and(f64::is_nan));
        assert_eq!(d.f64_meta("third"), Some(1.0 / 3.0));
        assert_eq!(d.f64_meta("absent"), None);
        // A flipped bit in an array's data (the file's last bytes) is refused, naming the
        // file; so is a weight that is not finite, even in a file whose digest agrees.
        let mut bytes = std::fs::read(&p).unwrap();
        *bytes.last_mut().unwrap() ^= 0x10;
        std::fs::write(&p, &bytes).unwrap();
        let e = Checkpoint::load(&p).unwrap_err();
        assert!(e.to_string().contains("damaged"), "{e}");
        assert_eq!(e.exit_code(), 2);
        c.arrays
            .insert("param.w".into(), Array::F32(vec![2], vec![0.5, f32::NAN]));
        c.save(&p).unwrap();
        let e = Checkpoint::load(&p).unwrap_err().to_string();
        assert!(
            e.contains("`param.w` holds a non-finite value at index 1"),
            "{e}"
        );
        c.arrays.remove("param.w");
        c.arrays
            .insert("window.success".into(), Array::F64(vec![1], vec![f64::NAN]));
        c.save(&p).unwrap();
        Checkpoint::load(&p).unwrap();
        std::fs::write(&p, b"garbage").unwrap();
        let e = Checkpoint::load(&p).unwrap_err().to_string();
        assert!(e.contains("not a safetensors checkpoint"), "{e}");
        assert_eq!(Checkpoint::load(&p).unwrap_err().exit_code(), 2);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
