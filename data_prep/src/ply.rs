//! Point clouds in PLY: read the vertices (x, y, z as float or double, optional red/green/blue)
//! of any PLY encoding — DTU's `Points/stl/stlNNN_total.ply` among them — and write coloured
//! binary little-endian clouds.

use crate::atomic::write_atomic;
use nalgebra::Point3;
use ply_rs_bw::ply::{
    Addable, ElementDef, Encoding, Ply, Property, PropertyAccess, PropertyDef, PropertyType, ScalarType,
};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum PlyError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: {msg}")]
    Format { path: PathBuf, msg: String },
}

/// Points with optional per-point colour (`colors` is empty or as long as `points`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointCloud {
    pub points: Vec<Point3<f64>>,
    pub colors: Vec<[u8; 3]>,
    /// Unit normals (nx ny nz), one per point, or empty. Written when present; the reader
    /// does not keep them.
    pub normals: Vec<[f32; 3]>,
}

#[derive(Clone, Copy, Debug, Default)]
struct Vertex {
    p: [f64; 3],
    n: [f32; 3],
    rgb: [u8; 3],
    has_rgb: bool,
}

impl PropertyAccess for Vertex {
    fn new() -> Self {
        Vertex::default()
    }
    fn set_property(&mut self, key: &str, property: Property) {
        let axis = match key {
            "x" => Some(0),
            "y" => Some(1),
            "z" => Some(2),
            _ => None,
        };
        let channel = match key {
            "red" | "r" => Some(0),
            "green" | "g" => Some(1),
            "blue" | "b" => Some(2),
            _ => None,
        };
        match (axis, channel, property) {
            (Some(i), _, Property::Float(v)) => self.p[i] = v as f64,
            (Some(i), _, Property::Double(v)) => self.p[i] = v,
            (_, Some(c), Property::UChar(v)) => {
                self.rgb[c] = v;
                self.has_rgb = true;
            }
            _ => {} // normals, confidences, ...: not needed
        }
    }
    fn get_float(&self, key: &str) -> Option<f32> {
        match key {
            "x" => Some(self.p[0] as f32),
            "y" => Some(self.p[1] as f32),
            "z" => Some(self.p[2] as f32),
            "nx" => Some(self.n[0]),
            "ny" => Some(self.n[1]),
            "nz" => Some(self.n[2]),
            _ => None,
        }
    }
    fn get_uchar(&self, key: &str) -> Option<u8> {
        match key {
            "red" => Some(self.rgb[0]),
            "green" => Some(self.rgb[1]),
            "blue" => Some(self.rgb[2]),
            _ => None,
        }
    }
}

/// Elements other than `vertex` (faces, ...) are parsed into this and dropped.
#[derive(Debug)]
struct Ignored;

impl PropertyAccess for Ignored {
    fn new() -> Self {
        Ignored
    }
    fn set_property(&mut self, _key: &str, _property: Property) {}
}

/// Reads the vertex positions (and colours when every vertex has them). Fails on a missing file,
/// a malformed header or payload, a missing x/y/z property, non-finite coordinates or no vertices.
pub fn read_point_cloud(path: &Path) -> Result<PointCloud, PlyError> {
    let fmt = |msg: String| PlyError::Format {
        path: path.to_path_buf(),
        msg,
    };
    let file = std::fs::File::open(path).map_err(|e| PlyError::Io {
        path: path.to_path_buf(),
        source: e,
    })?;
    let mut reader = std::io::BufReader::new(file);
    let vertex_parser = ply_rs_bw::parser::Parser::<Vertex>::new();
    let other_parser = ply_rs_bw::parser::Parser::<Ignored>::new();
    let header = vertex_parser
        .read_header(&mut reader)
        .map_err(|e| fmt(format!("bad PLY header: {e}")))?;
    let mut vertices = None;
    for (_, element) in &header.elements {
        if element.name == "vertex" {
            for axis in ["x", "y", "z"] {
                if !element.properties.contains_key(axis) {
                    return Err(fmt(format!("vertex element has no '{axis}' property")));
                }
            }
            let v = vertex_parser
                .read_payload_for_element(&mut reader, element, &header)
                .map_err(|e| fmt(format!("bad vertex data: {e}")))?;
            vertices = Some(v);
        } else {
            other_parser
                .read_payload_for_element(&mut reader, element, &header)
                .map_err(|e| fmt(format!("bad '{}' data: {e}", element.name)))?;
        }
    }
    let vertices = vertices.ok_or_else(|| fmt("no vertex element".into()))?;
    if vertices.is_empty() {
        return Err(fmt("point cloud is empty".into()));
    }
    if let Some(i) = vertices.iter().position(|v| !v.p.iter().all(|c| c.is_finite())) {
        return Err(fmt(format!("vertex {i} has a non-finite coordinate")));
    }
    let all_rgb = vertices.iter().all(|v| v.has_rgb);
    Ok(PointCloud {
        points: vertices.iter().map(|v| Point3::from(v.p)).collect(),
        colors: if all_rgb {
            vertices.iter().map(|v| v.rgb).collect()
        } else {
            Vec::new()
        },
        normals: Vec::new(),
    })
}

/// Writes a binary little-endian PLY (float x y z; float nx ny nz when `cloud.normals` is
/// non-empty; uchar red green blue when `cloud.colors` is), atomically — the vertex layout
/// Open3D and MeshLab read.
pub fn write_point_cloud(path: &Path, cloud: &PointCloud) -> Result<(), PlyError> {
    let colored = !cloud.colors.is_empty();
    let with_normals = !cloud.normals.is_empty();
    if with_normals && cloud.normals.len() != cloud.points.len() {
        return Err(PlyError::Format {
            path: path.to_path_buf(),
            msg: format!("{} normals for {} points", cloud.normals.len(), cloud.points.len()),
        });
    }
    if colored && cloud.colors.len() != cloud.points.len() {
        return Err(PlyError::Format {
            path: path.to_path_buf(),
            msg: format!("{} colours for {} points", cloud.colors.len(), cloud.points.len()),
        });
    }
    let mut ply = Ply::<Vertex>::new();
    ply.header.encoding = Encoding::BinaryLittleEndian;
    ply.header.comments.push("written by mpsim".into());
    let mut element = ElementDef::new("vertex".into());
    for name in ["x", "y", "z"] {
        element
            .properties
            .add(PropertyDef::new(name.into(), PropertyType::Scalar(ScalarType::Float)));
    }
    if with_normals {
        for name in ["nx", "ny", "nz"] {
            element
                .properties
                .add(PropertyDef::new(name.into(), PropertyType::Scalar(ScalarType::Float)));
        }
    }
    if colored {
        for name in ["red", "green", "blue"] {
            element
                .properties
                .add(PropertyDef::new(name.into(), PropertyType::Scalar(ScalarType::UChar)));
        }
    }
    ply.header.elements.add(element);
    let vertices: Vec<Vertex> = cloud
        .points
        .iter()
        .enumerate()
        .map(|(i, p)| Vertex {
            p: [p.x, p.y, p.z],
            n: cloud.normals.get(i).copied().unwrap_or_default(),
            rgb: cloud.colors.get(i).copied().unwrap_or_default(),
            has_rgb: colored,
        })
        .collect();
    ply.payload.insert("vertex".into(), vertices);
    let writer = ply_rs_bw::writer::Writer::<Vertex>::new();
    write_atomic(path, |w| writer.write_ply(&mut { w }, &mut ply).map(|_| ())).map_err(|e| PlyError::Io {
        path: path.to_path_buf(),
        source: e,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn binary_round_trip_with_colours() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.ply");
        let cloud = PointCloud {
            points: vec![Point3::new(1.0, 2.5, -3.0), Point3::new(0.0, 0.25, 1e3)],
            colors: vec![[1, 2, 3], [250, 128, 0]],
            normals: Vec::new(),
        };
        write_point_cloud(&path, &cloud).unwrap();
        assert_eq!(read_point_cloud(&path).unwrap(), cloud);
    }

    #[test]
    fn ascii_with_faces_and_double_coordinates() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.ply");
        std::fs::write(
            &path,
            "ply\nformat ascii 1.0\nelement vertex 3\nproperty double x\nproperty double y\nproperty double z\n\
             property float nx\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n\
             0 0 0 1\n1 0 0 1\n0 1.5 0 1\n3 0 1 2\n",
        )
        .unwrap();
        let c = read_point_cloud(&path).unwrap();
        assert_eq!(c.points.len(), 3);
        assert_eq!(c.points[2], Point3::new(0.0, 1.5, 0.0));
        assert!(c.colors.is_empty());
    }

    #[test]
    fn empty_and_missing_clouds_are_errors_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("empty.ply");
        std::fs::write(&path, "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\nend_header\n").unwrap();
        let e = read_point_cloud(&path).unwrap_err().to_string();
        assert!(e.contains("empty.ply") && e.contains("empty"), "{e}");
        let e = read_point_cloud(&dir.path().join("none.ply")).unwrap_err().to_string();
        assert!(e.contains("none.ply"), "{e}");
    }
}
