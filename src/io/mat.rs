//! MATLAB Level 5 MAT-files (`save -v6` / `save -v7`), as the DTU evaluation files are:
//! `ObsMaskNNN_10.mat` (`ObsMask` logical 3-D, `BB` 2×3, `Res`) and `PlaneNNN.mat` (`P` 4×1).
//!
//! The variables are decoded by the `matfile` crate (numeric and logical arrays of any storage
//! type, little- or big-endian, plain or zlib-compressed). This module only adds what `matfile`
//! 0.5 lacks, each found while switching to it:
//! - `matfile` stops at the first element it cannot parse and returns the variables before it,
//!   so a truncated file parses "fine" with variables missing. The top-level element tags are
//!   walked here, naming truncation, and each element is handed to `matfile` alone, so one it
//!   cannot decode is an error rather than a missing variable.
//! - It prints to stdout (which carries `mpsim eval`'s tables) on top-level elements that are
//!   not matrices: only matrix and compressed elements are handed to it.
//! - v7.3 (HDF5) and v4 files get a message saying how to re-save them.
//! - It drops cells, structs, chars and sparse arrays (fine: DTU files have none, and a missing
//!   variable is named), and cannot read int32 arrays (it maps mxINT32 to uint32 storage and
//!   refuses the element; DTU files have none).
//!
//! Layout (MathWorks, "MAT-File Format", Level 5): a 128-byte header (116 text bytes, 8
//! subsystem bytes, version 0x0100, endian indicator "IM"/"MI"), then data elements, each an
//! 8-byte tag (type u32, byte count u32) and its data padded to 8 bytes (compressed elements
//! unpadded); a tag whose upper 16 bits are non-zero is a "small element" of ≤ 4 bytes.

use crate::error::{Error, Result};
use std::io::Read;
use std::path::{Path, PathBuf};

const MI_MATRIX: u32 = 14;
const MI_COMPRESSED: u32 = 15;
const HEADER: usize = 128;

/// The real part of a numeric array in column-major (MATLAB) order. Byte-sized storage stays
/// bytes (a DTU ObsMask has ~10⁸ voxels); everything else is widened to f64.
#[derive(Clone, Debug, PartialEq)]
pub enum MatData {
    U8(Vec<u8>),
    I8(Vec<i8>),
    F64(Vec<f64>),
}

impl MatData {
    pub fn len(&self) -> usize {
        match self {
            MatData::U8(v) => v.len(),
            MatData::I8(v) => v.len(),
            MatData::F64(v) => v.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn from_matfile(data: &matfile::NumericData) -> MatData {
        use matfile::NumericData as N;
        fn wide<T: Copy + Into<f64>>(v: &[T]) -> MatData {
            MatData::F64(v.iter().map(|&x| x.into()).collect())
        }
        match data {
            N::UInt8 { real, .. } => MatData::U8(real.clone()),
            N::Int8 { real, .. } => MatData::I8(real.clone()),
            N::Int16 { real, .. } => wide(real),
            N::UInt16 { real, .. } => wide(real),
            N::Int32 { real, .. } => wide(real),
            N::UInt32 { real, .. } => wide(real),
            N::Int64 { real, .. } => MatData::F64(real.iter().map(|&x| x as f64).collect()),
            N::UInt64 { real, .. } => MatData::F64(real.iter().map(|&x| x as f64).collect()),
            N::Single { real, .. } => wide(real),
            N::Double { real, .. } => MatData::F64(real.clone()),
        }
    }
}

/// One numeric (or logical: uint8 storage) variable of a MAT-file.
#[derive(Clone, Debug, PartialEq)]
pub struct MatArray {
    pub name: String,
    /// Dimensions, at least 2 (MATLAB drops trailing singleton dimensions beyond the second).
    pub dims: Vec<usize>,
    pub data: MatData,
}

impl MatArray {
    pub fn numel(&self) -> usize {
        self.dims.iter().product()
    }

    /// All values as f64 (column-major).
    pub fn to_f64(&self) -> Vec<f64> {
        match &self.data {
            MatData::F64(v) => v.clone(),
            MatData::U8(v) => v.iter().map(|&x| x as f64).collect(),
            MatData::I8(v) => v.iter().map(|&x| x as f64).collect(),
        }
    }

    /// Non-zero-ness of every value (column-major): a logical array, or any numeric one.
    pub fn to_bool(&self) -> Vec<bool> {
        match &self.data {
            MatData::U8(v) => v.iter().map(|&x| x != 0).collect(),
            MatData::I8(v) => v.iter().map(|&x| x != 0).collect(),
            MatData::F64(v) => v.iter().map(|&x| x != 0.0).collect(),
        }
    }
}

/// The numeric variables of one MAT-file, in file order.
#[derive(Clone, Debug)]
pub struct MatFile {
    pub path: PathBuf,
    pub variables: Vec<MatArray>,
}

impl MatFile {
    /// The variable `name`, or an error naming the file and the variables it does hold.
    pub fn get(&self, name: &str) -> Result<&MatArray> {
        self.variables.iter().find(|v| v.name == name).ok_or_else(|| {
            let names: Vec<&str> = self.variables.iter().map(|v| v.name.as_str()).collect();
            Error::invalid(
                &self.path,
                format!(
                    "no variable '{name}' in this MAT-file (it holds: {})",
                    if names.is_empty() {
                        "nothing".to_string()
                    } else {
                        names.join(", ")
                    }
                ),
            )
        })
    }

    /// The numeric variable `name` as f64 values with its dimensions.
    pub fn numeric(&self, name: &str) -> Result<(Vec<usize>, Vec<f64>)> {
        let v = self.get(name)?;
        Ok((v.dims.clone(), v.to_f64()))
    }
}

/// Reads a Level 5 MAT-file.
pub fn read_mat(path: &Path) -> Result<MatFile> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_mat(path, &bytes)
}

fn v73_message() -> &'static str {
    "MATLAB v7.3 (HDF5) MAT-file is not supported; re-save it in MATLAB with `save(file, ..., '-v7')`"
}

/// Parses the bytes of a Level 5 MAT-file (`path` only names it in errors).
pub fn parse_mat(path: &Path, bytes: &[u8]) -> Result<MatFile> {
    if bytes.len() >= 4 && &bytes[..4] == b"\x89HDF" {
        return Err(Error::invalid(path, v73_message()));
    }
    if bytes.len() < HEADER {
        return Err(Error::invalid(
            path,
            format!(
                "{} bytes is too short for a MAT-file header ({HEADER} bytes)",
                bytes.len()
            ),
        ));
    }
    let text = String::from_utf8_lossy(&bytes[..116]);
    if text.starts_with("MATLAB 7.3") || (bytes.len() >= 516 && &bytes[512..516] == b"\x89HDF") {
        return Err(Error::invalid(path, v73_message()));
    }
    let little = match &bytes[126..128] {
        b"IM" => true,
        b"MI" => false,
        _ => {
            return Err(Error::invalid(
                path,
                "not a MATLAB Level 5 MAT-file (no 'MATLAB 5.0' header with endian indicator; a v4 file?); \
                 re-save it in MATLAB with `save(file, ..., '-v7')`",
            ));
        }
    };
    let u32_at = |b: &[u8], i: usize| {
        let w = [b[i], b[i + 1], b[i + 2], b[i + 3]];
        if little {
            u32::from_le_bytes(w)
        } else {
            u32::from_be_bytes(w)
        }
    };
    let version = if little {
        u16::from_le_bytes([bytes[124], bytes[125]])
    } else {
        u16::from_be_bytes([bytes[124], bytes[125]])
    };
    if version != 0x0100 {
        return Err(Error::invalid(
            path,
            format!("unsupported MAT-file version 0x{version:04x} (expected 0x0100, Level 5)"),
        ));
    }
    let truncated = |pos: usize, what: &str| {
        Error::invalid(
            path,
            format!("truncated MAT-file: {what} at byte {pos} runs past the end"),
        )
    };
    let mut variables = Vec::new();
    let mut pos = HEADER;
    while pos < bytes.len() {
        if pos + 8 > bytes.len() {
            return Err(truncated(pos, "data element tag"));
        }
        let kind = u32_at(bytes, pos);
        if kind >> 16 != 0 {
            pos += 8; // a small element: no variable at the top level
            continue;
        }
        let n = u32_at(bytes, pos + 4) as usize;
        let start = pos + 8;
        if start + n > bytes.len() {
            return Err(truncated(pos, &format!("data element of {n} bytes")));
        }
        let next = if kind == MI_COMPRESSED {
            start + n
        } else {
            (start + n.div_ceil(8) * 8).min(bytes.len())
        };
        if kind == MI_MATRIX || kind == MI_COMPRESSED {
            let data = &bytes[start..start + n];
            let class = element_class(kind, data, &u32_at)
                .map_err(|m| Error::invalid(path, format!("element at byte {pos}: {m}")))?;
            // Classes 6..=15: double, single, (u)int8..64. Others (cell, struct, object, char,
            // sparse) carry no numeric data; matfile skips them.
            if (6..=15).contains(&class) {
                let mut one = Vec::with_capacity(HEADER + next - pos);
                one.extend_from_slice(&bytes[..HEADER]);
                one.extend_from_slice(&bytes[pos..next]);
                let parsed = matfile::MatFile::parse(one.as_slice()).map_err(|e| {
                    Error::invalid(path, format!("numeric element at byte {pos} cannot be decoded: {e}"))
                })?;
                let array = parsed.arrays().first().ok_or_else(|| {
                    Error::invalid(
                        path,
                        format!("numeric element at byte {pos} cannot be decoded (corrupt or truncated data)"),
                    )
                })?;
                variables.push(MatArray {
                    name: array.name().to_string(),
                    dims: array.size().clone(),
                    data: MatData::from_matfile(array.data()),
                });
            }
        }
        pos = next;
    }
    Ok(MatFile {
        path: path.to_path_buf(),
        variables,
    })
}

/// The array class (mxCLASS) of a matrix element's data, inflating the start of a compressed
/// one: the array-flags subelement comes first (tag, then the flags word, class in its low byte).
fn element_class(kind: u32, data: &[u8], u32_at: &dyn Fn(&[u8], usize) -> u32) -> std::result::Result<u32, String> {
    let mut head = [0u8; 24];
    let flags: &[u8] = if kind == MI_COMPRESSED {
        flate2::read::ZlibDecoder::new(data)
            .read_exact(&mut head)
            .map_err(|e| format!("compressed element cannot be inflated: {e}"))?;
        if u32_at(&head, 0) != MI_MATRIX {
            return Ok(0); // a compressed non-matrix element: no variable
        }
        &head[8..]
    } else {
        data
    };
    if flags.len() < 12 {
        return Err("matrix element too short for its array flags".into());
    }
    Ok(u32_at(flags, 8) & 0xff)
}

#[cfg(test)]
mod tests {
    use super::*;

    // Storage types (miXXX) for the hand-made fixtures.
    const MI_INT8: u32 = 1;
    const MI_UINT8: u32 = 2;
    const MI_INT16: u32 = 3;
    const MI_INT32: u32 = 5;
    const MI_UINT32: u32 = 6;

    /// Hand-assembled bytes (independent of any writer): header + one element per variable.
    fn header(endian: &[u8; 2], version: [u8; 2]) -> Vec<u8> {
        let mut h = b"MATLAB 5.0 MAT-file, hand-made test fixture".to_vec();
        h.resize(116, b' ');
        h.extend_from_slice(&[0; 8]);
        h.extend_from_slice(&version);
        h.extend_from_slice(endian);
        h
    }

    fn tag_le(kind: u32, n: u32) -> Vec<u8> {
        [kind.to_le_bytes(), n.to_le_bytes()].concat()
    }

    fn pad8(v: &mut Vec<u8>) {
        while !v.len().is_multiple_of(8) {
            v.push(0);
        }
    }

    /// A little-endian 2×2 int16-stored double matrix "A" with a small-element name.
    fn small_matrix_le() -> Vec<u8> {
        let mut body = tag_le(MI_UINT32, 8);
        body.extend_from_slice(&6u32.to_le_bytes()); // mxDOUBLE_CLASS
        body.extend_from_slice(&0u32.to_le_bytes());
        body.extend(tag_le(MI_INT32, 8));
        body.extend_from_slice(&2i32.to_le_bytes());
        body.extend_from_slice(&2i32.to_le_bytes());
        // Small element name: type miINT8 (1), 1 byte, "A".
        body.extend_from_slice(&((1u32 << 16) | MI_INT8).to_le_bytes());
        body.extend_from_slice(&[b'A', 0, 0, 0]);
        body.extend(tag_le(MI_INT16, 8));
        for v in [1i16, -2, 3, 400] {
            body.extend_from_slice(&v.to_le_bytes());
        }
        let mut el = tag_le(MI_MATRIX, body.len() as u32);
        el.extend(body);
        el
    }

    #[test]
    fn reads_hand_made_little_endian_matrix_with_small_name() {
        let mut bytes = header(b"IM", [0x00, 0x01]);
        bytes.extend(small_matrix_le());
        let m = parse_mat(Path::new("a.mat"), &bytes).unwrap();
        let (dims, v) = m.numeric("A").unwrap();
        assert_eq!(dims, vec![2, 2]);
        assert_eq!(v, vec![1.0, -2.0, 3.0, 400.0]); // column-major as stored
    }

    #[test]
    fn reads_big_endian_logical_array() {
        let mut bytes = header(b"MI", [0x01, 0x00]);
        let mut body = Vec::new();
        body.extend_from_slice(&MI_UINT32.to_be_bytes());
        body.extend_from_slice(&8u32.to_be_bytes());
        body.extend_from_slice(&(9u32 | (0x02 << 8)).to_be_bytes()); // uint8 + logical
        body.extend_from_slice(&0u32.to_be_bytes());
        body.extend_from_slice(&MI_INT32.to_be_bytes());
        body.extend_from_slice(&12u32.to_be_bytes());
        for d in [1i32, 2, 3] {
            body.extend_from_slice(&d.to_be_bytes());
        }
        pad8(&mut body);
        body.extend_from_slice(&MI_INT8.to_be_bytes());
        body.extend_from_slice(&4u32.to_be_bytes());
        body.extend_from_slice(b"Mask");
        pad8(&mut body);
        body.extend_from_slice(&MI_UINT8.to_be_bytes());
        body.extend_from_slice(&6u32.to_be_bytes());
        body.extend_from_slice(&[1, 0, 0, 1, 1, 0]);
        pad8(&mut body);
        bytes.extend_from_slice(&MI_MATRIX.to_be_bytes());
        bytes.extend_from_slice(&(body.len() as u32).to_be_bytes());
        bytes.extend(body);
        let m = parse_mat(Path::new("m.mat"), &bytes).unwrap();
        let mask = m.get("Mask").unwrap();
        assert_eq!(mask.dims, vec![1, 2, 3]);
        assert_eq!(mask.to_bool(), vec![true, false, false, true, true, false]);
    }

    #[test]
    fn compressed_element_is_inflated() {
        use std::io::Write;
        let mut enc = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
        enc.write_all(&small_matrix_le()).unwrap();
        let z = enc.finish().unwrap();
        let mut bytes = header(b"IM", [0x00, 0x01]);
        bytes.extend(tag_le(MI_COMPRESSED, z.len() as u32));
        bytes.extend(z);
        let m = parse_mat(Path::new("z.mat"), &bytes).unwrap();
        assert_eq!(m.numeric("A").unwrap().1, vec![1.0, -2.0, 3.0, 400.0]);
    }

    #[test]
    fn refuses_other_versions_and_names_missing_variables() {
        let p = Path::new("obs.mat");
        let e = parse_mat(p, b"\x89HDF\r\n\x1a\n").unwrap_err().to_string();
        assert!(e.contains("obs.mat") && e.contains("v7.3"), "{e}");
        let mut v73 = b"MATLAB 7.3 MAT-file, Platform: GLNXA64".to_vec();
        v73.resize(128, 0);
        assert!(parse_mat(p, &v73).unwrap_err().to_string().contains("v7.3"));
        let v4 = vec![0u8; 200]; // a v4 file starts with a numeric header, no text
        let e = parse_mat(p, &v4).unwrap_err().to_string();
        assert!(e.contains("not a MATLAB Level 5 MAT-file"), "{e}");
        let e = parse_mat(p, b"short").unwrap_err().to_string();
        assert!(e.contains("too short"), "{e}");

        let mut bytes = header(b"IM", [0x00, 0x01]);
        bytes.extend(small_matrix_le());
        let m = parse_mat(p, &bytes).unwrap();
        let e = m.get("ObsMask").unwrap_err().to_string();
        assert!(
            e.contains("obs.mat") && e.contains("no variable 'ObsMask'") && e.contains("holds: A"),
            "{e}"
        );

        let cut = &bytes[..bytes.len() - 5];
        let e = parse_mat(p, cut).unwrap_err().to_string();
        assert!(e.contains("truncated MAT-file"), "{e}");
    }

    #[test]
    fn a_corrupt_element_is_an_error_not_a_missing_variable() {
        use std::io::Write;
        let p = Path::new("bad.mat");
        let mut enc = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
        enc.write_all(&small_matrix_le()).unwrap();
        let mut z = enc.finish().unwrap();
        let n = z.len();
        z[n - 6] ^= 0xff; // breaks the deflate stream's end (and the Adler-32)
        let mut bytes = header(b"IM", [0x00, 0x01]);
        bytes.extend(tag_le(MI_COMPRESSED, z.len() as u32));
        bytes.extend(z);
        let e = parse_mat(p, &bytes).unwrap_err().to_string();
        assert!(
            e.contains("bad.mat") && e.contains("byte 128") && e.contains("cannot be"),
            "{e}"
        );

        // A stored value count that disagrees with the dimensions.
        let mut el = small_matrix_le();
        let dims_at = 8 + 16 + 8; // matrix tag, flags subelement, dims tag
        el[dims_at..dims_at + 4].copy_from_slice(&3i32.to_le_bytes());
        let mut bytes = header(b"IM", [0x00, 0x01]);
        bytes.extend(el);
        let e = parse_mat(p, &bytes).unwrap_err().to_string();
        assert!(e.contains("cannot be decoded"), "{e}");
    }
}
