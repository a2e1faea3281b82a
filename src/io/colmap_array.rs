//! COLMAP's dense array format, the files of `stereo/depth_maps/` and `stereo/normal_maps/`
//! (`<image name>.photometric.bin`, `.geometric.bin`), as `Mat<float>::Write` writes them
//! (`src/colmap/mvs/mat.cc`) and COLMAP's `read_array` (`scripts/python/read_write_dense.py`)
//! reads them: the ASCII header `WIDTH&HEIGHT&CHANNELS&`, then WIDTH·HEIGHT·CHANNELS
//! little-endian f32, channel after channel, each row-major from the top row (value (x, y, c)
//! at index `c·W·H + y·W + x`). A depth map has one channel, 0 where the depth is unknown.
//!
//! The reader refuses a header that is not three positive decimal numbers each followed by `&`,
//! and a file whose data is shorter or longer than the header says (numpy's `reshape` in
//! `read_array` refuses both too), before allocating anything.

use crate::depth_map::DepthMap;
use crate::error::{Error, Result};
use crate::io::atomic::write_atomic;
use std::path::Path;

/// A dense COLMAP array: `data[c·width·height + y·width + x]`.
#[derive(Clone, Debug, PartialEq)]
pub struct ColmapArray {
    pub width: usize,
    pub height: usize,
    pub channels: usize,
    pub data: Vec<f32>,
}

/// Digits of one header number at most (u64::MAX has 20).
const MAX_DIGITS: usize = 20;

pub fn write_colmap_array(path: &Path, a: &ColmapArray) -> Result<()> {
    let n = a.width.checked_mul(a.height).and_then(|n| n.checked_mul(a.channels));
    if a.width == 0 || a.height == 0 || a.channels == 0 || n != Some(a.data.len()) {
        return Err(Error::invalid(
            path,
            format!(
                "a {}×{}×{} array cannot hold {} values",
                a.width,
                a.height,
                a.channels,
                a.data.len()
            ),
        ));
    }
    write_atomic(path, |w| {
        write!(w, "{}&{}&{}&", a.width, a.height, a.channels)?;
        let mut bytes = Vec::with_capacity(a.data.len() * 4);
        for v in &a.data {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        w.write_all(&bytes)
    })
}

pub fn read_colmap_array(path: &Path) -> Result<ColmapArray> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let mut dims = [0usize; 3];
    let mut pos = 0;
    for (k, what) in ["width", "height", "channels"].iter().enumerate() {
        let start = pos;
        while pos < bytes.len() && bytes[pos].is_ascii_digit() && pos - start < MAX_DIGITS {
            pos += 1;
        }
        if pos == start || pos >= bytes.len() || bytes[pos] != b'&' {
            return Err(Error::parse(
                path,
                0,
                format!(
                    "byte {pos}: not a COLMAP dense array: expected the {what} as decimal digits then '&' (header WIDTH&HEIGHT&CHANNELS&)"
                ),
            ));
        }
        let text = std::str::from_utf8(&bytes[start..pos]).unwrap_or_default();
        dims[k] = text.parse::<usize>().ok().filter(|v| *v > 0).ok_or_else(|| {
            Error::parse(
                path,
                0,
                format!("byte {start}: the {what} {text} is not a positive size"),
            )
        })?;
        pos += 1;
    }
    let [width, height, channels] = dims;
    let data_bytes = bytes.len() - pos;
    let need = width
        .checked_mul(height)
        .and_then(|n| n.checked_mul(channels))
        .and_then(|n| n.checked_mul(4));
    if need != Some(data_bytes) {
        return Err(Error::invalid(
            path,
            format!(
                "the header says {width}×{height}×{channels} float32 values ({}), the file has {data_bytes} data bytes",
                match need {
                    Some(n) => format!("{n} bytes"),
                    None => "more bytes than any file holds".into(),
                }
            ),
        ));
    }
    let data = bytes[pos..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    Ok(ColmapArray {
        width,
        height,
        channels,
        data,
    })
}

/// Writes a depth map as COLMAP does: one channel, 0 where the depth is not valid
/// ([`DepthMap::is_valid`]: non-finite or ≤ 0).
pub fn write_colmap_depth(path: &Path, depth: &DepthMap) -> Result<()> {
    let data = depth
        .data
        .iter()
        .map(|v| if DepthMap::is_valid(*v) { *v } else { 0.0 })
        .collect();
    write_colmap_array(
        path,
        &ColmapArray {
            width: depth.width,
            height: depth.height,
            channels: 1,
            data,
        },
    )
}

/// Reads a one-channel COLMAP array as a depth map (values as stored; 0 = unknown).
pub fn read_colmap_depth(path: &Path) -> Result<DepthMap> {
    let a = read_colmap_array(path)?;
    if a.channels != 1 {
        return Err(Error::invalid(
            path,
            format!(
                "a depth map has 1 channel, this COLMAP array has {} (a normal map?)",
                a.channels
            ),
        ));
    }
    Ok(DepthMap::from_vec(a.width, a.height, a.data))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_and_layout_are_colmaps() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.bin");
        let a = ColmapArray {
            width: 3,
            height: 2,
            channels: 2,
            data: (0..12).map(|i| i as f32 * 0.5).collect(),
        };
        write_colmap_array(&p, &a).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        assert_eq!(&bytes[..6], b"3&2&2&");
        assert_eq!(&bytes[6 + 4 * 7..6 + 4 * 8], &3.5f32.to_le_bytes());
        assert_eq!(read_colmap_array(&p).unwrap(), a);
        assert!(!dir.path().join("a.bin.tmp").exists());
    }

    #[test]
    fn invalid_depth_becomes_zero() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.bin");
        let d = DepthMap::from_vec(2, 2, vec![1.5, f32::NAN, -2.0, f32::INFINITY]);
        write_colmap_depth(&p, &d).unwrap();
        assert_eq!(read_colmap_depth(&p).unwrap().data, [1.5, 0.0, 0.0, 0.0]);
    }
}
