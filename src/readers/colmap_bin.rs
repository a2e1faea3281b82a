//! COLMAP's binary sparse model (`cameras.bin`, `images.bin`, `points3D.bin`), read exactly as
//! COLMAP writes it (`src/colmap/scene/reconstruction_io_binary.cc`): little-endian throughout,
//! each file a `u64` record count followed by the records.
//!
//! - cameras.bin: `u32 camera_id, i32 model_id, u64 width, u64 height, f64 params[n]`, with `n`
//!   given by the model (0 SIMPLE_PINHOLE: 3, 1 PINHOLE: 4, 2 SIMPLE_RADIAL: 4, 3 RADIAL: 5,
//!   4 OPENCV: 8, 6 FULL_OPENCV: 12, 7 FOV: 5; the ids of the other models are named in the
//!   error that refuses them).
//! - images.bin: `u32 image_id, f64 qw qx qy qz tx ty tz, u32 camera_id, NAME\0, u64
//!   num_points2D, (f64 x, f64 y, u64 point3D_id)[num_points2D]`.
//! - points3D.bin: `u64 point3D_id, f64 x y z, u8 r g b, f64 error, u64 track_length,
//!   (u32 image_id, u32 point2D_idx)[track_length]`.
//!
//! The camera-model rules, the pixel-centre shift and the depth ranges are the text reader's
//! ([`super::colmap`]). Errors name the file, the record (0-based) and the byte offset of the
//! field at fault. No count is trusted: each is bounded by the bytes left in the file before
//! anything is reserved or read, and bytes after the last record are refused.

use super::colmap::{ImageEntry, Intrinsics, Loc, ModelReaders, intrinsics, rotation};
use crate::error::{Error, Result};
use nalgebra::{Point3, Vector3};
use std::collections::{HashMap, HashSet};
use std::path::Path;

/// COLMAP's camera model names by id (`CameraModelId` in `src/colmap/sensor/models.h`).
const MODEL_NAMES: [&str; 18] = [
    "SIMPLE_PINHOLE",
    "PINHOLE",
    "SIMPLE_RADIAL",
    "RADIAL",
    "OPENCV",
    "OPENCV_FISHEYE",
    "FULL_OPENCV",
    "FOV",
    "SIMPLE_RADIAL_FISHEYE",
    "RADIAL_FISHEYE",
    "THIN_PRISM_FISHEYE",
    "RAD_TAN_THIN_PRISM_FISHEYE",
    "SIMPLE_DIVISION",
    "DIVISION",
    "SIMPLE_FISHEYE",
    "FISHEYE",
    "EUCM",
    "EQUIRECTANGULAR",
];

/// Smallest record of each file, in bytes (a camera without parameters, an image with a
/// one-byte name and no 2D points, a point with an empty track).
const MIN_CAMERA: usize = 4 + 4 + 8 + 8;
const MIN_IMAGE: usize = 4 + 7 * 8 + 4 + 1 + 8;
const MIN_POINT: usize = 8 + 3 * 8 + 3 + 8 + 8;

/// The binary files' readers, for `colmap::read_model`.
pub(crate) const BINARY: ModelReaders = ModelReaders {
    ext: "bin",
    cameras: read_cameras,
    images: read_images,
    points: read_points,
};

/// A little-endian reader over one file's bytes that names the file, the record and the offset
/// of whatever it fails to read.
struct Reader<'a> {
    path: &'a Path,
    bytes: Vec<u8>,
    pos: usize,
    /// The record being read (for messages), `None` while reading the count.
    record: Option<usize>,
}

impl<'a> Reader<'a> {
    fn open(path: &'a Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        Ok(Reader {
            path,
            bytes,
            pos: 0,
            record: None,
        })
    }

    fn left(&self) -> usize {
        self.bytes.len() - self.pos
    }

    /// The place `offset` of the current record.
    fn at(&self, offset: usize) -> Loc {
        Loc::Record {
            index: self.record.unwrap_or(0),
            offset,
        }
    }

    fn error_at(&self, offset: usize, msg: impl Into<String>) -> Error {
        match self.record {
            Some(_) => self.at(offset).error(self.path, msg),
            None => Error::parse(self.path, 0, format!("byte {offset}: {}", msg.into())),
        }
    }

    fn take(&mut self, n: usize, what: &str) -> Result<&[u8]> {
        if self.left() < n {
            return Err(self.error_at(
                self.pos,
                format!("truncated: {what} needs {n} bytes, the file ends after {}", self.left()),
            ));
        }
        let start = self.pos;
        self.pos += n;
        Ok(&self.bytes[start..self.pos])
    }

    fn array<const N: usize>(&mut self, what: &str) -> Result<[u8; N]> {
        let b = self.take(N, what)?;
        let mut out = [0u8; N];
        out.copy_from_slice(b);
        Ok(out)
    }

    fn u8(&mut self, what: &str) -> Result<u8> {
        Ok(self.array::<1>(what)?[0])
    }

    fn u32(&mut self, what: &str) -> Result<u32> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }

    fn i32(&mut self, what: &str) -> Result<i32> {
        Ok(i32::from_le_bytes(self.array(what)?))
    }

    fn u64(&mut self, what: &str) -> Result<u64> {
        Ok(u64::from_le_bytes(self.array(what)?))
    }

    /// A finite f64.
    fn f64(&mut self, what: &str) -> Result<f64> {
        let at = self.pos;
        let v = f64::from_le_bytes(self.array(what)?);
        if !v.is_finite() {
            return Err(self.error_at(at, format!("{what} is {v}, not a finite number")));
        }
        Ok(v)
    }

    /// A count of items of at least `min_size` bytes each, checked against the bytes left.
    fn count(&mut self, min_size: usize, what: &str) -> Result<usize> {
        let at = self.pos;
        let n = self.u64(what)?;
        let left = self.left();
        match usize::try_from(n).ok().and_then(|n| n.checked_mul(min_size)) {
            Some(need) if need <= left => Ok(n as usize),
            _ => Err(self.error_at(
                at,
                format!(
                    "{what} is {n}, but the {left} bytes left hold at most {}",
                    left / min_size
                ),
            )),
        }
    }

    /// Skips `n` items of `size` bytes (the count was checked by [`Self::count`]).
    fn skip(&mut self, n: usize, size: usize, what: &str) -> Result<()> {
        self.take(n * size, what).map(|_| ())
    }

    /// Errors unless the whole file was read.
    fn finish(&self, what: &str) -> Result<()> {
        if self.left() > 0 {
            return Err(Error::parse(
                self.path,
                0,
                format!(
                    "byte {}: {} bytes after the last of the {what} the header counts",
                    self.pos,
                    self.left()
                ),
            ));
        }
        Ok(())
    }
}

fn read_cameras(path: &Path) -> Result<HashMap<u64, Intrinsics>> {
    let mut r = Reader::open(path)?;
    let n = r.count(MIN_CAMERA, "the camera count")?;
    let mut out = HashMap::with_capacity(n);
    for i in 0..n {
        r.record = Some(i);
        let start = r.pos;
        let id = r.u32("the camera id")?;
        let model_at = r.pos;
        let model_id = r.i32("the camera model id")?;
        let model = usize::try_from(model_id)
            .ok()
            .and_then(|m| MODEL_NAMES.get(m))
            .ok_or_else(|| r.error_at(model_at, format!("unknown camera model id {model_id}")))?;
        let size_at = r.pos;
        let (w, h) = (r.u64("the image width")?, r.u64("the image height")?);
        let size = |v: u64| usize::try_from(v).ok().filter(|v| *v > 0);
        let (Some(width), Some(height)) = (size(w), size(h)) else {
            return Err(r.error_at(size_at, format!("image size {w}×{h} is not positive")));
        };
        // The parameter count comes from the model; an unsupported model stops here (its count
        // is not needed).
        let count = super::colmap::param_layout(model)
            .map_err(|m| r.error_at(model_at, m))?
            .0;
        let mut p = Vec::with_capacity(count);
        for _ in 0..count {
            p.push(r.f64("a camera parameter")?);
        }
        let intr = intrinsics(path, r.at(start), model, width, height, &p)?;
        if out.insert(u64::from(id), intr).is_some() {
            return Err(r.error_at(start, format!("camera id {id} appears twice")));
        }
    }
    r.finish("cameras")?;
    if out.is_empty() {
        return Err(Error::invalid(path, "no cameras"));
    }
    Ok(out)
}

fn read_images(path: &Path) -> Result<Vec<ImageEntry>> {
    let mut r = Reader::open(path)?;
    let n = r.count(MIN_IMAGE, "the image count")?;
    let mut out = Vec::with_capacity(n);
    let mut ids = HashSet::with_capacity(n);
    for i in 0..n {
        r.record = Some(i);
        let start = r.pos;
        let id = r.u32("the image id")?;
        let q_at = r.pos;
        let mut v = [0.0; 7];
        for (k, x) in v.iter_mut().enumerate() {
            *x = r.f64(["QW", "QX", "QY", "QZ", "TX", "TY", "TZ"][k])?;
        }
        let camera_id = r.u32("the camera id")?;
        let name_at = r.pos;
        let len = r.bytes[r.pos..]
            .iter()
            .position(|b| *b == 0)
            .ok_or_else(|| r.error_at(name_at, "truncated: the image name has no terminating NUL byte"))?;
        let name = std::str::from_utf8(&r.bytes[name_at..name_at + len])
            .map_err(|_| r.error_at(name_at, "the image name is not UTF-8"))?
            .to_string();
        if name.is_empty() {
            return Err(r.error_at(name_at, "empty image name"));
        }
        r.pos += len + 1;
        let points = r.count(8 + 8 + 8, "the 2D point count")?;
        r.skip(points, 24, "the 2D points")?;
        let rot = rotation(path, r.at(q_at), [v[0], v[1], v[2], v[3]])?;
        if !ids.insert(id) {
            return Err(r.error_at(start, format!("image id {id} appears twice")));
        }
        out.push(ImageEntry {
            at: r.at(start),
            id: u64::from(id),
            r: rot,
            t: Vector3::new(v[4], v[5], v[6]),
            camera_id: u64::from(camera_id),
            name,
        });
    }
    r.finish("images")?;
    Ok(out)
}

/// Appends each 3D point to the samples of every image that observes it.
fn read_points(path: &Path, index_of: &HashMap<u64, usize>, samples: &mut [Vec<Point3<f64>>]) -> Result<()> {
    let mut r = Reader::open(path)?;
    let n = r.count(MIN_POINT, "the 3D point count")?;
    for i in 0..n {
        r.record = Some(i);
        r.u64("the 3D point id")?;
        let p = Point3::new(r.f64("X")?, r.f64("Y")?, r.f64("Z")?);
        for c in ["R", "G", "B"] {
            r.u8(c)?;
        }
        // The reprojection error is not needed, but COLMAP writes -1 or a finite value.
        r.take(8, "the reprojection error")?;
        let track = r.count(8, "the track length")?;
        for _ in 0..track {
            let at = r.pos;
            let image = u64::from(r.u32("a track's image id")?);
            r.u32("a track's 2D point index")?;
            let k = index_of
                .get(&image)
                .ok_or_else(|| r.error_at(at, format!("track refers to image {image}, not in images.bin")))?;
            samples[*k].push(p);
        }
    }
    r.finish("3D points")
}
