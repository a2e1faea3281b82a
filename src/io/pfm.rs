//! Portable Float Map (greyscale `Pf`), the depth format read by COLMAP's and MVSNet's scripts.
//! Rows are stored bottom-to-top; a negative scale means little-endian.

use crate::depth_map::DepthMap;
use crate::error::{Error, Result};
use crate::io::atomic::write_atomic;
use std::path::Path;

pub fn write_pfm(path: &Path, depth: &DepthMap) -> Result<()> {
    write_atomic(path, |w| {
        write!(w, "Pf\n{} {}\n-1.0\n", depth.width, depth.height)?;
        let mut row = Vec::with_capacity(depth.width * 4);
        for y in (0..depth.height).rev() {
            row.clear();
            for x in 0..depth.width {
                row.extend_from_slice(&depth.get(x, y).to_le_bytes());
            }
            w.write_all(&row)?;
        }
        Ok(())
    })
}

pub fn read_pfm(path: &Path) -> Result<DepthMap> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    // Header: three whitespace-separated tokens, then exactly one whitespace byte.
    let mut tokens = Vec::new();
    let mut pos = 0;
    while tokens.len() < 4 && pos < bytes.len() {
        while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        let start = pos;
        while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        tokens.push(String::from_utf8_lossy(&bytes[start..pos]).into_owned());
        if tokens.len() == 4 {
            break;
        }
    }
    if tokens.len() < 4 {
        return Err(Error::parse(path, 1, "truncated PFM header"));
    }
    if tokens[0] != "Pf" {
        return Err(Error::parse(
            path,
            1,
            format!("expected greyscale PFM magic 'Pf', found '{}'", tokens[0]),
        ));
    }
    let w: usize = tokens[1]
        .parse()
        .map_err(|_| Error::parse(path, 2, format!("bad width '{}'", tokens[1])))?;
    let h: usize = tokens[2]
        .parse()
        .map_err(|_| Error::parse(path, 2, format!("bad height '{}'", tokens[2])))?;
    let scale: f64 = tokens[3]
        .parse()
        .map_err(|_| Error::parse(path, 3, format!("bad scale '{}'", tokens[3])))?;
    // The scale's sign is the byte order and its magnitude a unit factor (1 in every file we
    // know of): 0, NaN or infinity leaves the byte order undefined.
    if !(scale.is_finite() && scale != 0.0) {
        return Err(Error::parse(
            path,
            3,
            format!(
                "PFM scale must be a non-zero finite number (its sign gives the byte order), got '{}'",
                tokens[3]
            ),
        ));
    }
    if w == 0 || h == 0 {
        return Err(Error::parse(path, 2, format!("PFM size {w}×{h} is empty")));
    }
    let data_start = pos + 1;
    let need = w
        .checked_mul(h)
        .and_then(|n| n.checked_mul(4))
        .ok_or_else(|| Error::parse(path, 2, format!("PFM size {w}×{h} is too large")))?;
    if bytes.len() < data_start.saturating_add(need) {
        return Err(Error::invalid(
            path,
            format!(
                "PFM {w}×{h} needs {need} data bytes, file has {}",
                bytes.len().saturating_sub(data_start)
            ),
        ));
    }
    let little = scale < 0.0;
    let mut out = DepthMap::new(w, h);
    for (i, chunk) in bytes[data_start..data_start + need].chunks_exact(4).enumerate() {
        let b = [chunk[0], chunk[1], chunk[2], chunk[3]];
        let v = if little {
            f32::from_le_bytes(b)
        } else {
            f32::from_be_bytes(b)
        };
        let (x, y_from_bottom) = (i % w, i / w);
        out.data[(h - 1 - y_from_bottom) * w + x] = v;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pfm_round_trip_keeps_orientation_and_values() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.pfm");
        let d = DepthMap::from_vec(3, 2, vec![1.0, 2.0, 3.0, 4.5, 0.0, f32::INFINITY]);
        write_pfm(&p, &d).unwrap();
        assert_eq!(read_pfm(&p).unwrap(), d);
        assert!(!dir.path().join("d.pfm.tmp").exists());
    }

    #[test]
    fn zero_nan_or_infinite_scale_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.pfm");
        for scale in ["0", "nan", "-0.0", "inf"] {
            let mut bytes = format!("Pf\n1 1\n{scale}\n").into_bytes();
            bytes.extend_from_slice(&1.5f32.to_le_bytes());
            std::fs::write(&p, &bytes).unwrap();
            let e = read_pfm(&p).unwrap_err().to_string();
            assert!(e.contains("s.pfm:3") && e.contains("scale"), "{scale}: {e}");
        }
        std::fs::write(&p, b"Pf\n4294967296 4294967296\n-1\n").unwrap();
        let e = read_pfm(&p).unwrap_err().to_string();
        assert!(e.contains("too large"), "{e}");
    }

    #[test]
    fn truncated_pfm_names_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.pfm");
        std::fs::write(&p, b"Pf\n4 4\n-1.0\n\0\0").unwrap();
        let e = read_pfm(&p).unwrap_err().to_string();
        assert!(e.contains("bad.pfm") && e.contains("needs 64 data bytes"), "{e}");
    }
}
