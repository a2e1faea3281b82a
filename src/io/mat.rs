//! MATLAB Level 5 MAT-file reader (the format of `save -v6` / `save -v7`), enough for the DTU
//! evaluation files: `ObsMaskNNN_10.mat` (`ObsMask` logical 3-D, `BB` 2×3, `Res`) and
//! `PlaneNNN.mat` (`P` 4×1).
//!
//! Reads numeric and logical arrays of any storage type, little- or big-endian, plain or
//! zlib-compressed (`miCOMPRESSED`, v7). Cells, structs, objects, sparse and char arrays are
//! listed by name and class but carry no data. v4 and v7.3 (HDF5) files are refused with a
//! message that says how to re-save them.
//!
//! Layout (MathWorks, "MAT-File Format", Level 5): a 128-byte header (116 text bytes, 8
//! subsystem bytes, version 0x0100, endian indicator "IM"/"MI"), then data elements, each an
//! 8-byte tag (type u32, byte count u32) and its data padded to 8 bytes; a tag whose upper 16
//! bits are non-zero is a "small element" holding ≤ 4 data bytes in the tag's second word.

use crate::error::{Error, Result};
use std::io::Read;
use std::path::{Path, PathBuf};

// Data types (miXXX).
const MI_INT8: u32 = 1;
const MI_UINT8: u32 = 2;
const MI_INT16: u32 = 3;
const MI_UINT16: u32 = 4;
const MI_INT32: u32 = 5;
const MI_UINT32: u32 = 6;
const MI_SINGLE: u32 = 7;
const MI_DOUBLE: u32 = 9;
const MI_INT64: u32 = 12;
const MI_UINT64: u32 = 13;
const MI_MATRIX: u32 = 14;
const MI_COMPRESSED: u32 = 15;
const MI_UTF8: u32 = 16;

/// Array class (mxXXX_CLASS) of a variable.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MatClass {
    Cell,
    Struct,
    Object,
    Char,
    Sparse,
    Double,
    Single,
    Int8,
    UInt8,
    Int16,
    UInt16,
    Int32,
    UInt32,
    Int64,
    UInt64,
    /// A class number this reader does not know (function handles, opaque objects).
    Other(u8),
}

impl MatClass {
    fn from_code(c: u8) -> MatClass {
        match c {
            1 => MatClass::Cell,
            2 => MatClass::Struct,
            3 => MatClass::Object,
            4 => MatClass::Char,
            5 => MatClass::Sparse,
            6 => MatClass::Double,
            7 => MatClass::Single,
            8 => MatClass::Int8,
            9 => MatClass::UInt8,
            10 => MatClass::Int16,
            11 => MatClass::UInt16,
            12 => MatClass::Int32,
            13 => MatClass::UInt32,
            14 => MatClass::Int64,
            15 => MatClass::UInt64,
            other => MatClass::Other(other),
        }
    }

    /// Whether variables of this class carry a plain numeric (or logical) array.
    pub fn is_numeric(self) -> bool {
        matches!(
            self,
            MatClass::Double
                | MatClass::Single
                | MatClass::Int8
                | MatClass::UInt8
                | MatClass::Int16
                | MatClass::UInt16
                | MatClass::Int32
                | MatClass::UInt32
                | MatClass::Int64
                | MatClass::UInt64
        )
    }
}

/// The real part of a numeric array in column-major (MATLAB) order. Byte-sized storage stays
/// bytes (a DTU ObsMask has ~10⁸ voxels); everything else is widened to f64.
#[derive(Clone, Debug, PartialEq)]
pub enum MatData {
    /// No data: a non-numeric class (cell, struct, char, sparse, ...).
    None,
    U8(Vec<u8>),
    I8(Vec<i8>),
    F64(Vec<f64>),
}

impl MatData {
    pub fn len(&self) -> usize {
        match self {
            MatData::None => 0,
            MatData::U8(v) => v.len(),
            MatData::I8(v) => v.len(),
            MatData::F64(v) => v.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// One variable of a MAT-file.
#[derive(Clone, Debug, PartialEq)]
pub struct MatArray {
    pub name: String,
    pub class: MatClass,
    /// The logical flag (MATLAB `logical` arrays are stored as uint8 with this flag).
    pub logical: bool,
    pub complex: bool,
    /// Dimensions, at least 2 (MATLAB drops trailing singleton dimensions beyond the second).
    pub dims: Vec<usize>,
    pub data: MatData,
}

impl MatArray {
    pub fn numel(&self) -> usize {
        self.dims.iter().product()
    }

    /// All values as f64 (column-major); an error for non-numeric classes.
    pub fn to_f64(&self, path: &Path) -> Result<Vec<f64>> {
        match &self.data {
            MatData::F64(v) => Ok(v.clone()),
            MatData::U8(v) => Ok(v.iter().map(|&x| x as f64).collect()),
            MatData::I8(v) => Ok(v.iter().map(|&x| x as f64).collect()),
            MatData::None => Err(self.not_numeric(path)),
        }
    }

    /// Non-zero-ness of every value (column-major): a logical array, or any numeric one.
    pub fn to_bool(&self, path: &Path) -> Result<Vec<bool>> {
        match &self.data {
            MatData::U8(v) => Ok(v.iter().map(|&x| x != 0).collect()),
            MatData::I8(v) => Ok(v.iter().map(|&x| x != 0).collect()),
            MatData::F64(v) => Ok(v.iter().map(|&x| x != 0.0).collect()),
            MatData::None => Err(self.not_numeric(path)),
        }
    }

    fn not_numeric(&self, path: &Path) -> Error {
        Error::invalid(
            path,
            format!(
                "variable '{}' is a {:?} array, expected a numeric or logical one",
                self.name, self.class
            ),
        )
    }
}

/// The variables of one MAT-file, in file order.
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
        Ok((v.dims.clone(), v.to_f64(&self.path)?))
    }
}

/// Reads a Level 5 MAT-file.
pub fn read_mat(path: &Path) -> Result<MatFile> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_mat(path, &bytes)
}

/// Parses the bytes of a Level 5 MAT-file (`path` only names it in errors).
pub fn parse_mat(path: &Path, bytes: &[u8]) -> Result<MatFile> {
    if bytes.len() >= 4 && &bytes[..4] == b"\x89HDF" {
        return Err(Error::invalid(path, v73_message()));
    }
    if bytes.len() < 128 {
        return Err(Error::invalid(
            path,
            format!("{} bytes is too short for a MAT-file header (128 bytes)", bytes.len()),
        ));
    }
    let text = String::from_utf8_lossy(&bytes[..116]);
    if text.starts_with("MATLAB 7.3") || (bytes.len() >= 516 && &bytes[512..516] == b"\x89HDF") {
        return Err(Error::invalid(path, v73_message()));
    }
    let endian = match &bytes[126..128] {
        b"IM" => Endian::Little,
        b"MI" => Endian::Big,
        _ => {
            return Err(Error::invalid(
                path,
                "not a MATLAB Level 5 MAT-file (no 'MATLAB 5.0' header with endian indicator; a v4 file?); \
                 re-save it in MATLAB with `save(file, ..., '-v7')`",
            ));
        }
    };
    let version = endian.u16(&bytes[124..126]);
    if version != 0x0100 {
        return Err(Error::invalid(
            path,
            format!("unsupported MAT-file version 0x{version:04x} (expected 0x0100, Level 5)"),
        ));
    }
    let reader = ElementReader { path, endian };
    let mut variables = Vec::new();
    let mut pos = 128;
    while pos < bytes.len() {
        let el = reader.element(bytes, pos)?;
        pos = el.next;
        match el.kind {
            MI_MATRIX => variables.push(reader.matrix(el.data, el.offset)?),
            MI_COMPRESSED => {
                let mut inflated = Vec::new();
                flate2::read::ZlibDecoder::new(el.data)
                    .read_to_end(&mut inflated)
                    .map_err(|e| Error::invalid(path, format!("compressed element at byte {}: {e}", el.offset)))?;
                // A compressed element holds exactly one (uncompressed) element, a matrix.
                let inner = reader.element(&inflated, 0).map_err(|e| {
                    Error::invalid(path, format!("inside compressed element at byte {}: {e}", el.offset))
                })?;
                if inner.kind == MI_MATRIX {
                    variables.push(reader.matrix(inner.data, el.offset)?);
                }
            }
            _ => {} // top-level non-matrix elements carry no variables
        }
    }
    Ok(MatFile {
        path: path.to_path_buf(),
        variables,
    })
}

fn v73_message() -> &'static str {
    "MATLAB v7.3 (HDF5) MAT-file is not supported; re-save it in MATLAB with `save(file, ..., '-v7')`"
}

#[derive(Clone, Copy)]
enum Endian {
    Little,
    Big,
}

impl Endian {
    fn u16(self, b: &[u8]) -> u16 {
        let a = [b[0], b[1]];
        match self {
            Endian::Little => u16::from_le_bytes(a),
            Endian::Big => u16::from_be_bytes(a),
        }
    }
    fn u32(self, b: &[u8]) -> u32 {
        let a = [b[0], b[1], b[2], b[3]];
        match self {
            Endian::Little => u32::from_le_bytes(a),
            Endian::Big => u32::from_be_bytes(a),
        }
    }
    fn u64(self, b: &[u8]) -> u64 {
        let mut a = [0u8; 8];
        a.copy_from_slice(&b[..8]);
        match self {
            Endian::Little => u64::from_le_bytes(a),
            Endian::Big => u64::from_be_bytes(a),
        }
    }
}

/// One data element: its type, its data bytes and where the next element starts.
struct Element<'a> {
    kind: u32,
    data: &'a [u8],
    /// Byte offset of the tag (for messages).
    offset: usize,
    next: usize,
}

struct ElementReader<'p> {
    path: &'p Path,
    endian: Endian,
}

impl ElementReader<'_> {
    fn truncated(&self, offset: usize, what: &str) -> Error {
        Error::invalid(
            self.path,
            format!("truncated MAT-file: {what} at byte {offset} runs past the end"),
        )
    }

    fn element<'a>(&self, buf: &'a [u8], pos: usize) -> Result<Element<'a>> {
        if pos + 8 > buf.len() {
            return Err(self.truncated(pos, "data element tag"));
        }
        let first = self.endian.u32(&buf[pos..]);
        if first >> 16 != 0 {
            // Small element: type in the low 16 bits, byte count in the high 16, data in word 2.
            let n = (first >> 16) as usize;
            if n > 4 {
                return Err(Error::invalid(
                    self.path,
                    format!("malformed small data element at byte {pos}: {n} bytes (at most 4)"),
                ));
            }
            return Ok(Element {
                kind: first & 0xffff,
                data: &buf[pos + 4..pos + 4 + n],
                offset: pos,
                next: pos + 8,
            });
        }
        let n = self.endian.u32(&buf[pos + 4..]) as usize;
        let start = pos + 8;
        if start + n > buf.len() {
            return Err(self.truncated(pos, &format!("data element of {n} bytes")));
        }
        // Compressed elements are not padded; all others are padded to a multiple of 8 bytes
        // (a matrix's own size already is one).
        let next = if first == MI_COMPRESSED {
            start + n
        } else {
            (start + n.div_ceil(8) * 8).min(buf.len())
        };
        Ok(Element {
            kind: first,
            data: &buf[start..start + n],
            offset: pos,
            next,
        })
    }

    /// Parses the body of an miMATRIX element.
    fn matrix(&self, body: &[u8], offset: usize) -> Result<MatArray> {
        let bad = |msg: String| Error::invalid(self.path, format!("matrix element at byte {offset}: {msg}"));
        let flags = self.element(body, 0)?;
        if flags.kind != MI_UINT32 || flags.data.len() < 8 {
            return Err(bad("missing array flags".into()));
        }
        let word = self.endian.u32(flags.data);
        let class = MatClass::from_code((word & 0xff) as u8);
        let bits = (word >> 8) & 0xff;
        let (complex, logical) = (bits & 0x08 != 0, bits & 0x02 != 0);
        let dims_el = self.element(body, flags.next)?;
        if dims_el.kind != MI_INT32 || dims_el.data.len() < 8 || !dims_el.data.len().is_multiple_of(4) {
            return Err(bad("missing or malformed dimensions".into()));
        }
        let mut dims = Vec::new();
        for c in dims_el.data.chunks_exact(4) {
            let d = self.endian.u32(c) as i32;
            if d < 0 {
                return Err(bad(format!("negative dimension {d}")));
            }
            dims.push(d as usize);
        }
        let name_el = self.element(body, dims_el.next)?;
        if name_el.kind != MI_INT8 && name_el.kind != MI_UTF8 {
            return Err(bad("missing array name".into()));
        }
        let name = String::from_utf8_lossy(name_el.data).into_owned();
        let mut array = MatArray {
            name,
            class,
            logical,
            complex,
            dims,
            data: MatData::None,
        };
        if !class.is_numeric() {
            return Ok(array);
        }
        let real = self.element(body, name_el.next)?;
        let data = self
            .numeric(&real)
            .map_err(|m| bad(format!("variable '{}': {m}", array.name)))?;
        if data.len() != array.numel() {
            return Err(bad(format!(
                "variable '{}' has dimensions {:?} ({} values) but {} stored values",
                array.name,
                array.dims,
                array.numel(),
                data.len()
            )));
        }
        array.data = data;
        Ok(array)
    }

    /// Decodes a numeric data element of any storage type.
    fn numeric(&self, el: &Element) -> std::result::Result<MatData, String> {
        let e = self.endian;
        let size = match el.kind {
            MI_INT8 | MI_UINT8 => 1,
            MI_INT16 | MI_UINT16 => 2,
            MI_INT32 | MI_UINT32 | MI_SINGLE => 4,
            MI_DOUBLE | MI_INT64 | MI_UINT64 => 8,
            other => return Err(format!("unsupported numeric storage type {other}")),
        };
        if !el.data.len().is_multiple_of(size) {
            return Err(format!(
                "{} data bytes is not a multiple of the element size {size}",
                el.data.len()
            ));
        }
        let chunks = el.data.chunks_exact(size);
        Ok(match el.kind {
            MI_UINT8 => MatData::U8(el.data.to_vec()),
            MI_INT8 => MatData::I8(el.data.iter().map(|&b| b as i8).collect()),
            MI_INT16 => MatData::F64(chunks.map(|c| e.u16(c) as i16 as f64).collect()),
            MI_UINT16 => MatData::F64(chunks.map(|c| e.u16(c) as f64).collect()),
            MI_INT32 => MatData::F64(chunks.map(|c| e.u32(c) as i32 as f64).collect()),
            MI_UINT32 => MatData::F64(chunks.map(|c| e.u32(c) as f64).collect()),
            MI_SINGLE => MatData::F64(chunks.map(|c| f32::from_bits(e.u32(c)) as f64).collect()),
            MI_DOUBLE => MatData::F64(chunks.map(|c| f64::from_bits(e.u64(c))).collect()),
            MI_INT64 => MatData::F64(chunks.map(|c| e.u64(c) as i64 as f64).collect()),
            _ => MatData::F64(chunks.map(|c| e.u64(c) as f64).collect()), // MI_UINT64
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
        assert!(mask.logical);
        assert_eq!(mask.dims, vec![1, 2, 3]);
        assert_eq!(
            mask.to_bool(Path::new("m.mat")).unwrap(),
            vec![true, false, false, true, true, false]
        );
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
}
