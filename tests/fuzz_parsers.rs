//! Property tests (issue 11, item 6): every parser of the crate gets random bytes and mutated
//! valid files (bit flips, truncation, inserted and deleted bytes, overwritten binary words,
//! huge or odd numbers in place of the numbers of a header) and must return `Ok` or `Err`:
//! no panic, no hang (each call is timed), and no allocation sized by a header number (the
//! global allocator below refuses any single allocation over [`ALLOC_LIMIT`], which aborts the
//! test binary with "memory allocation of N bytes failed").
//!
//! Seeds are tiny files written here or small calibration files of `../shared/data`. The case
//! count per parser is [`CASES`] (override with `PROPTEST_CASES`); the whole file runs in well
//! under a minute in release on 2 cores.

mod common;

use data_prep::index::{IndexReader, IndexWriter};
use data_prep::ply::{PointCloud, read_point_cloud, write_point_cloud};
use data_prep::sample::{MAX_SOURCES, SampleSpec};
use mpsim::depth_map::DepthMap;
use mpsim::eval::ground_plane::GroundPlane;
use mpsim::eval::obs_mask::ObsMask;
use mpsim::eval::sweep_record::SweepRecord;
use mpsim::gray_image::GrayImage;
use mpsim::io::colmap_array::{read_colmap_array, read_colmap_depth, write_colmap_depth};
use mpsim::io::mat::parse_mat;
use mpsim::io::pfm::{read_pfm, write_pfm};
use mpsim::learned::checkpoint::{
    TrainState, list_checkpoints, load_model_config, load_model_from_bytes, load_newest_valid, model_bytes,
    save_checkpoint, save_model,
};
use mpsim::learned::config::TrainingConfig;
use mpsim::readers::{colmap, dtu, middlebury2005, mview, mvsnet, strecha, video};
use mpsim::synth::SynthConfig;
use nalgebra::Point3;
use proptest::prelude::*;
use proptest::sample::Index;
use proptest::test_runner::{Config, TestRunner};
use std::alloc::{GlobalAlloc, Layout, System};
use std::path::Path;
use std::time::{Duration, Instant};

/// The largest single allocation a parser may make from these inputs (all ≤ a few KiB, or a
/// few hundred KiB for the model weights). The image crate's own default limit is 512 MiB, so
/// a decoder may go that far on a header that promises a huge image; nothing else should.
const ALLOC_LIMIT: usize = 600 << 20;

struct Bounded;

// SAFETY: forwards to the system allocator unchanged; only refuses (null) oversized requests,
// which the GlobalAlloc contract allows.
unsafe impl GlobalAlloc for Bounded {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if layout.size() > ALLOC_LIMIT {
            return std::ptr::null_mut();
        }
        // SAFETY: same layout, as the caller guarantees for `alloc`.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if layout.size() > ALLOC_LIMIT {
            return std::ptr::null_mut();
        }
        // SAFETY: as above.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if new_size > ALLOC_LIMIT {
            return std::ptr::null_mut();
        }
        // SAFETY: `ptr` came from `System` with `layout`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: Bounded = Bounded;

/// Cases per parser.
const CASES: u32 = 256;

/// One parser call may take this long (they take milliseconds; a hang or a header-sized loop
/// shows up as seconds).
const TIME_LIMIT: Duration = Duration::from_secs(5);

/// Numbers a mutation puts in place of a number of the file: limits of the integer types, one
/// past them, float extremes, non-finite values, zero and negatives.
const ODD_NUMBERS: &[&str] = &[
    "0",
    "-1",
    "-0",
    "1000000000",
    "4294967295",
    "4294967296",
    "9223372036854775807",
    "9223372036854775808",
    "9223372036854775809", // 2^63 + 1: 2n + 1 wraps to 3
    "18446744073709551615",
    "18446744073709551616",
    "99999999999999999999999999",
    "1e308",
    "-1e308",
    "1e-320",
    "nan",
    "inf",
    "-inf",
    "0x10",
    "1.5",
];

/// Binary words a mutation writes over the bytes of a file (either byte order).
const ODD_WORDS: &[&[u8]] = &[
    &[0xff, 0xff, 0xff, 0xff],
    &[0xff, 0xff, 0xff, 0x7f],
    &[0x7f, 0xff, 0xff, 0xff],
    &[0x00, 0x00, 0x00, 0x80],
    &[0x80, 0x00, 0x00, 0x00],
    &[0xf8, 0xff, 0xff, 0xff],
    &[0x00, 0x00, 0x00, 0x00],
    &[0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff],
    &[0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x40],
    &[0x00, 0x00, 0xc0, 0x7f], // f32 NaN (little-endian)
];

#[derive(Clone, Debug)]
enum Mutation {
    FlipBit(Index, u8),
    Truncate(Index),
    Insert(Index, Vec<u8>),
    Delete(Index, usize),
    Overwrite(Index, &'static [u8]),
    /// An odd word at a 4-byte-aligned offset of the first 32 bytes (binary headers).
    HeaderWord(u8, &'static [u8]),
    /// Replaces the digit run (with sign, dot and exponent) the index picks among all of them.
    Number(Index, &'static str),
    /// The same among the first three (headers, counts and sizes come first).
    HeaderNumber(Index, &'static str),
    /// Duplicates a line (a header line twice, a row too many).
    DuplicateLine(Index),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        3 => (any::<Index>(), 0u8..8).prop_map(|(i, b)| Mutation::FlipBit(i, b)),
        1 => any::<Index>().prop_map(Mutation::Truncate),
        2 => (any::<Index>(), proptest::collection::vec(any::<u8>(), 1..12)).prop_map(|(i, v)| Mutation::Insert(i, v)),
        1 => (any::<Index>(), 1usize..40).prop_map(|(i, n)| Mutation::Delete(i, n)),
        2 => (any::<Index>(), proptest::sample::select(ODD_WORDS)).prop_map(|(i, w)| Mutation::Overwrite(i, w)),
        3 => (any::<Index>(), proptest::sample::select(ODD_NUMBERS)).prop_map(|(i, n)| Mutation::Number(i, n)),
        3 => (any::<Index>(), proptest::sample::select(ODD_NUMBERS)).prop_map(|(i, n)| Mutation::HeaderNumber(i, n)),
        1 => any::<Index>().prop_map(Mutation::DuplicateLine),
        1 => (0u8..8, proptest::sample::select(ODD_WORDS)).prop_map(|(k, w)| Mutation::HeaderWord(k, w)),
    ]
}

/// Byte ranges of the numbers of `b` (as text).
fn number_spans(b: &[u8]) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if b[i].is_ascii_digit() {
            let mut s = i;
            if s > 0 && b[s - 1] == b'-' {
                s -= 1;
            }
            let mut e = i;
            while e < b.len() && (b[e].is_ascii_digit() || matches!(b[e], b'.' | b'e' | b'E' | b'+' | b'-')) {
                e += 1;
            }
            spans.push((s, e));
            i = e;
        } else {
            i += 1;
        }
    }
    spans
}

fn apply(seed: &[u8], mutations: &[Mutation]) -> Vec<u8> {
    let mut b = seed.to_vec();
    for m in mutations {
        let n = b.len();
        match m {
            Mutation::FlipBit(i, bit) if n > 0 => b[i.index(n)] ^= 1 << bit,
            Mutation::Truncate(i) => b.truncate(i.index(n + 1)),
            Mutation::Insert(i, v) => {
                let at = i.index(n + 1);
                b.splice(at..at, v.iter().copied());
            }
            Mutation::Delete(i, k) if n > 0 => {
                let at = i.index(n);
                b.drain(at..(at + k).min(n));
            }
            Mutation::Overwrite(i, w) if n > 0 => {
                let at = i.index(n);
                for (k, byte) in w.iter().enumerate() {
                    if at + k < n {
                        b[at + k] = *byte;
                    }
                }
            }
            Mutation::Number(i, s) | Mutation::HeaderNumber(i, s) => {
                let mut spans = number_spans(&b);
                if matches!(m, Mutation::HeaderNumber(..)) {
                    spans.truncate(3);
                }
                if !spans.is_empty() {
                    let (s0, e0) = spans[i.index(spans.len())];
                    b.splice(s0..e0, s.bytes());
                }
            }
            Mutation::HeaderWord(k, w) => {
                let at = 4 * *k as usize;
                for (j, byte) in w.iter().enumerate() {
                    if at + j < n {
                        b[at + j] = *byte;
                    }
                }
            }
            Mutation::DuplicateLine(i) => {
                let starts: Vec<usize> = std::iter::once(0)
                    .chain(b.iter().enumerate().filter(|(_, c)| **c == b'\n').map(|(k, _)| k + 1))
                    .filter(|&k| k < n)
                    .collect();
                if !starts.is_empty() {
                    let s = starts[i.index(starts.len())];
                    let e = b[s..].iter().position(|c| *c == b'\n').map(|p| s + p + 1).unwrap_or(n);
                    let line = b[s..e].to_vec();
                    b.splice(s..s, line);
                }
            }
            _ => {}
        }
    }
    b
}

/// Random bytes (1 in 5) or the seed with 1–4 mutations.
fn input(seed: Vec<u8>) -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![
        1 => proptest::collection::vec(any::<u8>(), 0..600),
        4 => proptest::collection::vec(mutation(), 1..5).prop_map(move |m| apply(&seed, &m)),
    ]
}

/// Runs `CASES` cases of `check` on inputs derived from `seed` (which must itself parse: the
/// caller checks that, so a seed that stops parsing does not make the property vacuous).
fn fuzz(name: &str, seed: Vec<u8>, check: impl Fn(&[u8])) {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(CASES);
    let mut runner = TestRunner::new(Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    });
    let result = runner.run(&input(seed), |bytes| {
        let start = Instant::now();
        check(&bytes);
        let took = start.elapsed();
        prop_assert!(took < TIME_LIMIT, "{name}: one call took {took:?}");
        Ok(())
    });
    if let Err(e) = result {
        panic!("{name}: {e}");
    }
}

/// `fuzz` for a parser of one file at `path`: writes each input there and calls `parse`.
fn fuzz_file<T, E: std::fmt::Display>(name: &str, path: &Path, seed: Vec<u8>, parse: impl Fn(&Path) -> Result<T, E>) {
    std::fs::write(path, &seed).unwrap();
    if let Err(e) = parse(path) {
        panic!("{name}: the seed itself does not parse: {e}");
    }
    fuzz(name, seed, |bytes| {
        std::fs::write(path, bytes).unwrap();
        let _ = parse(path);
    });
}

fn shared(rel: &str) -> Vec<u8> {
    std::fs::read(common::shared_data().join(rel)).unwrap()
}

fn tiny_png(w: u32, h: u32) -> Vec<u8> {
    let img = image::RgbImage::from_fn(w, h, |x, y| image::Rgb([(x * 30) as u8, (y * 40) as u8, 128]));
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).unwrap();
    out.into_inner()
}

#[test]
fn pfm_reader() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("d.pfm");
    let d = DepthMap::from_vec(3, 2, vec![1.0, 2.0, 3.0, 4.5, 0.0, 7.0]);
    write_pfm(&p, &d).unwrap();
    let seed = std::fs::read(&p).unwrap();
    fuzz_file("PFM", &p, seed, read_pfm);
}

#[test]
fn ply_reader() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("c.ply");
    let cloud = PointCloud {
        points: vec![Point3::new(1.0, 2.5, -3.0), Point3::new(0.0, 0.25, 1e3)],
        colors: vec![[1, 2, 3], [250, 128, 0]],
        normals: Vec::new(),
    };
    write_point_cloud(&p, &cloud).unwrap();
    let binary = std::fs::read(&p).unwrap();
    fuzz_file("PLY (binary)", &p, binary, read_point_cloud);
    let ascii = b"ply\nformat ascii 1.0\nelement vertex 3\nproperty double x\nproperty double y\nproperty double z\n\
                  property float nx\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n\
                  0 0 0 1\n1 0 0 1\n0 1.5 0 1\n3 0 1 2\n"
        .to_vec();
    fuzz_file("PLY (ascii)", &p, ascii.clone(), read_point_cloud);
    fuzz_file(
        "PLY (eval load_cloud)",
        &p,
        ascii,
        mpsim::eval::cloud_metrics::load_cloud,
    );
}

/// A little-endian Level 5 MAT-file with an ObsMask-like set of variables: `ObsMask` (logical
/// 2×2×2, uint8 storage), `BB` (2×3 double), `Res` (1×1 double, zlib-compressed element) and
/// `P` (4×1 double).
fn mat_seed() -> Vec<u8> {
    fn tag(kind: u32, n: u32) -> Vec<u8> {
        [kind.to_le_bytes(), n.to_le_bytes()].concat()
    }
    fn pad8(v: &mut Vec<u8>) {
        while !v.len().is_multiple_of(8) {
            v.push(0);
        }
    }
    // mxCLASS, logical flag, dims, name, (storage type, data bytes).
    fn matrix(class: u32, logical: bool, dims: &[i32], name: &str, storage: u32, data: &[u8]) -> Vec<u8> {
        let mut body = tag(6, 8); // miUINT32 array flags
        body.extend_from_slice(&(class | if logical { 0x200 } else { 0 }).to_le_bytes());
        body.extend_from_slice(&0u32.to_le_bytes());
        body.extend(tag(5, 4 * dims.len() as u32)); // miINT32 dimensions
        for d in dims {
            body.extend_from_slice(&d.to_le_bytes());
        }
        pad8(&mut body);
        body.extend(tag(1, name.len() as u32)); // miINT8 name
        body.extend_from_slice(name.as_bytes());
        pad8(&mut body);
        body.extend(tag(storage, data.len() as u32));
        body.extend_from_slice(data);
        pad8(&mut body);
        let mut el = tag(14, body.len() as u32);
        el.extend(body);
        el
    }
    let f64s = |v: &[f64]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    let mut h = b"MATLAB 5.0 MAT-file, fuzz seed".to_vec();
    h.resize(116, b' ');
    h.extend_from_slice(&[0; 8]);
    h.extend_from_slice(&0x0100u16.to_le_bytes());
    h.extend_from_slice(b"IM");
    h.extend(matrix(9, true, &[2, 2, 2], "ObsMask", 2, &[1, 0, 1, 1, 0, 0, 1, 0]));
    h.extend(matrix(
        6,
        false,
        &[2, 3],
        "BB",
        9,
        &f64s(&[0.0, 2.0, 0.0, 2.0, 0.0, 2.0]),
    ));
    let res = matrix(6, false, &[1, 1], "Res", 9, &f64s(&[1.0]));
    let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
    std::io::Write::write_all(&mut z, &res).unwrap();
    let z = z.finish().unwrap();
    h.extend(tag(15, z.len() as u32));
    h.extend(z);
    h.extend(matrix(6, false, &[4, 1], "P", 9, &f64s(&[0.0, 0.0, 1.0, -0.5])));
    h
}

#[test]
fn mat_reader() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("ObsMask001_10.mat");
    let seed = mat_seed();
    std::fs::write(&p, &seed).unwrap();
    let m = ObsMask::load(&p).unwrap();
    assert_eq!((m.dims, m.res), ([2, 2, 2], 1.0));
    GroundPlane::load(&p).unwrap();
    fuzz("MAT (parse_mat)", seed.clone(), |bytes| {
        let _ = parse_mat(&p, bytes);
    });
    fuzz_file("MAT (ObsMask::load)", &p, seed.clone(), ObsMask::load);
    fuzz_file("MAT (GroundPlane::load)", &p, seed, GroundPlane::load);
}

#[test]
fn mvsnet_cam_and_pair() {
    let dir = tempfile::tempdir().unwrap();
    let cam = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/mvsnet/dtu_pos001_cam.txt"
    ))
    .unwrap();
    let p = dir.path().join("00000000_cam.txt");
    fuzz_file("MVSNet cam", &p, cam, mvsnet::read_cam);
    let names: Vec<String> = (0..3).map(|i| format!("{i:08}")).collect();
    let pair = b"3\n0\n2 1 100.5 2 50.0\n1\n2 0 100.5 2 80.0\n2\n1 1 80.0\n".to_vec();
    let p = dir.path().join("pair.txt");
    fuzz_file("MVSNet pair", &p, pair, |p| mvsnet::read_pairs(p, &names));
}

/// Writes `files` (relative path, contents) under `dir`, replacing what was there.
fn write_all(dir: &Path, files: &[(&str, Vec<u8>)]) {
    for (rel, bytes) in files {
        let p = dir.join(rel);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, bytes).unwrap();
    }
}

/// Fuzzes a scene folder reader: each case mutates one of the `mutable` files of the valid
/// folder `files` (the others stay valid) and loads the folder.
fn fuzz_folder<T, E: std::fmt::Display>(
    name: &str,
    files: &[(&str, Vec<u8>)],
    mutable: &[&str],
    load: impl Fn(&Path) -> Result<T, E>,
) {
    let dir = tempfile::tempdir().unwrap();
    write_all(dir.path(), files);
    if let Err(e) = load(dir.path()) {
        panic!("{name}: the seed folder does not load: {e}");
    }
    for target in mutable {
        let seed = files.iter().find(|(r, _)| r == target).unwrap().1.clone();
        fuzz(&format!("{name}: {target}"), seed, |bytes| {
            write_all(dir.path(), files);
            std::fs::write(dir.path().join(target), bytes).unwrap();
            let _ = load(dir.path());
        });
    }
}

#[test]
fn colmap_text_model() {
    let files = [
        (
            "sparse/cameras.txt",
            b"# Camera list\n1 PINHOLE 8 6 10.0 10.0 4.0 3.0\n2 SIMPLE_RADIAL 8 6 9.0 4.0 3.0 0\n".to_vec(),
        ),
        (
            "sparse/images.txt",
            b"# Image list\n1 1 0 0 0 0 0 0 1 a.png\n1.0 2.0 1\n2 0.9998 0.02 0 0 -0.1 0 0 2 b.png\n\n".to_vec(),
        ),
        (
            "sparse/points3D.txt",
            b"# 3D points\n1 0.1 0.2 5.0 255 0 0 0.5 1 0 2 0\n2 -0.3 0.1 6.0 0 255 0 0.4 1 1\n".to_vec(),
        ),
        ("images/a.png", tiny_png(8, 6)),
        ("images/b.png", tiny_png(8, 6)),
    ];
    fuzz_folder(
        "COLMAP",
        &files,
        &["sparse/cameras.txt", "sparse/images.txt", "sparse/points3D.txt"],
        colmap::load,
    );
}

/// The model of [`colmap_text_model`] in COLMAP's binary format (`reconstruction_io_binary.cc`).
fn colmap_binary_files() -> [(&'static str, Vec<u8>); 3] {
    fn f64s(b: &mut Vec<u8>, v: &[f64]) {
        for x in v {
            b.extend_from_slice(&x.to_le_bytes());
        }
    }
    let mut cams = 2u64.to_le_bytes().to_vec();
    for (id, model, params) in [(1u32, 1i32, &[10.0, 10.0, 4.0, 3.0][..]), (2, 2, &[9.0, 4.0, 3.0, 0.0])] {
        cams.extend_from_slice(&id.to_le_bytes());
        cams.extend_from_slice(&model.to_le_bytes());
        cams.extend_from_slice(&8u64.to_le_bytes());
        cams.extend_from_slice(&6u64.to_le_bytes());
        f64s(&mut cams, params);
    }
    let mut imgs = 2u64.to_le_bytes().to_vec();
    for (id, pose, camera, name, points) in [
        (1u32, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 1u32, "a.png", 1u64),
        (2, [0.9998, 0.02, 0.0, 0.0, -0.1, 0.0, 0.0], 2, "b.png", 0),
    ] {
        imgs.extend_from_slice(&id.to_le_bytes());
        f64s(&mut imgs, &pose);
        imgs.extend_from_slice(&camera.to_le_bytes());
        imgs.extend_from_slice(name.as_bytes());
        imgs.push(0);
        imgs.extend_from_slice(&points.to_le_bytes());
        for _ in 0..points {
            f64s(&mut imgs, &[1.0, 2.0]);
            imgs.extend_from_slice(&1u64.to_le_bytes());
        }
    }
    let mut pts = 2u64.to_le_bytes().to_vec();
    for (id, xyz, track) in [
        (1u64, [0.1, 0.2, 5.0], &[(1u32, 0u32), (2, 0)][..]),
        (2, [-0.3, 0.1, 6.0], &[(1, 1)]),
    ] {
        pts.extend_from_slice(&id.to_le_bytes());
        f64s(&mut pts, &xyz);
        pts.extend_from_slice(&[255, 0, 0]);
        f64s(&mut pts, &[0.5]);
        pts.extend_from_slice(&(track.len() as u64).to_le_bytes());
        for (image, idx) in track {
            pts.extend_from_slice(&image.to_le_bytes());
            pts.extend_from_slice(&idx.to_le_bytes());
        }
    }
    [
        ("sparse/cameras.bin", cams),
        ("sparse/images.bin", imgs),
        ("sparse/points3D.bin", pts),
    ]
}

#[test]
fn colmap_binary_model() {
    let mut files = colmap_binary_files().to_vec();
    files.push(("images/a.png", tiny_png(8, 6)));
    files.push(("images/b.png", tiny_png(8, 6)));
    fuzz_folder(
        "COLMAP binary",
        &files,
        &["sparse/cameras.bin", "sparse/images.bin", "sparse/points3D.bin"],
        colmap::load,
    );
}

#[test]
fn colmap_dense_array() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("d.photometric.bin");
    let d = DepthMap::from_vec(3, 2, vec![1.0, 2.0, 3.0, 4.5, 0.0, 7.0]);
    write_colmap_depth(&p, &d).unwrap();
    let seed = std::fs::read(&p).unwrap();
    fuzz_file("COLMAP dense array", &p, seed.clone(), read_colmap_array);
    fuzz_file("COLMAP depth map", &p, seed, read_colmap_depth);
}

#[test]
fn intrinsics_and_poses() {
    let dir = tempfile::tempdir().unwrap();
    let k = dir.path().join("K.txt");
    fuzz_file("K.txt", &k, shared("sun3d/fragment-1/K.txt"), video::read_intrinsics);
    let poses: Vec<u8> = shared("sun3d/fragment-1/poses.txt")
        .split(|b| *b == b'\n')
        .take(4)
        .flat_map(|l| l.iter().copied().chain([b'\n']))
        .collect();
    let p = dir.path().join("poses.txt");
    fuzz_file("poses.txt", &p, poses, video::read_poses);
    let pos = dir.path().join("pos_001.txt");
    let seed = shared("dtu/Calibration/cal18/pos_001.txt");
    fuzz_file("DTU pos_PPP.txt", &pos, seed.clone(), dtu::read_projection);
    fuzz_file(
        "synth DTU pos_PPP.txt",
        &pos,
        seed,
        mpsim::synth::dtu_layout::read_projection,
    );
}

#[test]
fn strecha_camera() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("0000.jpg.camera");
    fuzz_file(
        "Strecha .camera",
        &p,
        shared("strecha/fountain-P11/gt_dense_cameras/0000.jpg.camera"),
        strecha::read_camera,
    );
}

#[test]
fn middlebury_par_dmin_and_bounding_box() {
    let par = shared("middlebury_mview/templeSparseRing/templeSR_par.txt");
    let text = String::from_utf8(par).unwrap();
    let mut lines = text.lines().filter(|l| !l.trim().is_empty()).skip(1);
    let rename = |l: &str, name: &str| format!("{name} {}\n", l.split_once(' ').unwrap().1);
    let par = format!(
        "2\n{}{}",
        rename(lines.next().unwrap(), "a.png"),
        rename(lines.next().unwrap(), "b.png")
    );
    let readme = b"The temple\nbounding box\n(-0.05 0.0 -0.1)\n(0.1, 0.18, 0.03)\n".to_vec();
    let files = [
        ("t_par.txt", par.into_bytes()),
        ("README.txt", readme.clone()),
        ("a.png", tiny_png(8, 6)),
        ("b.png", tiny_png(8, 6)),
    ];
    fuzz_folder("Middlebury mview", &files, &["t_par.txt", "README.txt"], mview::load);
    fuzz_folder(
        "mview bounding box",
        &[("README.txt", readme)],
        &["README.txt"],
        mview::read_bounding_box,
    );
    fuzz_folder(
        "Middlebury dmin.txt",
        &[("dmin.txt", shared("middlebury2005/Art/dmin.txt"))],
        &["dmin.txt"],
        middlebury2005::read_dmin,
    );
}

#[test]
fn images() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("i.png");
    fuzz_file("PNG", &p, tiny_png(8, 6), GrayImage::load);
    let img = image::RgbImage::from_fn(16, 8, |x, y| image::Rgb([(x * 15) as u8, (y * 30) as u8, 7]));
    let mut jpeg = std::io::Cursor::new(Vec::new());
    img.write_to(&mut jpeg, image::ImageFormat::Jpeg).unwrap();
    let p = dir.path().join("i.jpg");
    fuzz_file("JPEG", &p, jpeg.into_inner(), GrayImage::load);
    let p = dir.path().join("i.pgm");
    fuzz_file(
        "PGM",
        &p,
        b"P5\n4 2\n255\n\x01\x02\x03\x04\x05\x06\x07\x08".to_vec(),
        GrayImage::load,
    );
    let depth =
        image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(4, 3, |x, y| image::Luma([(x * 1000 + y) as u16]));
    let mut png16 = std::io::Cursor::new(Vec::new());
    depth.write_to(&mut png16, image::ImageFormat::Png).unwrap();
    let p = dir.path().join("depth.png");
    fuzz_file("16-bit depth PNG", &p, png16.into_inner(), |p| {
        video::read_depth_png(&p.to_path_buf(), 4, 3)
    });
    let p = dir.path().join("disp1.png");
    fuzz_file("disparity PNG", &p, tiny_png(8, 6), |p| {
        middlebury2005::read_disparity(p, 8, 6)
    });
}

#[test]
fn toml_configs() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("train.toml");
    for name in ["tiny.toml", "cpu_mix.toml"] {
        let seed = std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("configs").join(name)).unwrap();
        fuzz_file(
            &format!("training config (configs/{name})"),
            &p,
            seed,
            TrainingConfig::load,
        );
    }
    let p = dir.path().join("synth.toml");
    for name in ["synth.toml", "synth_train.toml"] {
        let seed = std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("configs").join(name)).unwrap();
        fuzz_file(&format!("synth config (configs/{name})"), &p, seed, SynthConfig::load);
    }
}

fn tiny_net() -> mpsim::learned::model::MultiPatchNetConfig {
    mpsim::learned::bench::tiny_model_config()
}

#[test]
fn model_records() {
    let dir = tempfile::tempdir().unwrap();
    let device = burn::tensor::Device::flex();
    let cfg = tiny_net();
    let model = cfg.init(&device);
    let path = dir.path().join("model.bpk");
    save_model(&path, &model, &cfg).unwrap();
    let json = std::fs::read(dir.path().join("model.json")).unwrap();
    let weights = model_bytes(&model).unwrap();
    load_model_from_bytes(&path, std::str::from_utf8(&json).unwrap(), &weights, &device).unwrap();

    // model.json, with its digest (a mutation of the architecture fails the checksum or the
    // validation; none may panic).
    let cpath = dir.path().join("model.json");
    fuzz_file("model.json", &cpath, json.clone(), load_model_config);
    fuzz("model.json + weights", json.clone(), |bytes| {
        let text = String::from_utf8_lossy(bytes);
        let _ = load_model_from_bytes(&path, &text, &weights, &device);
    });

    // The weights, under a model.json without a digest (as written before it had one), so the
    // bytes reach the record decoder.
    let mut value: serde_json::Value = serde_json::from_slice(&json).unwrap();
    value.as_object_mut().unwrap().remove("sha256");
    let plain = value.to_string();
    fuzz("model.bpk (record decoder)", weights.clone(), |bytes| {
        let _ = load_model_from_bytes(&path, &plain, bytes, &device);
    });
}

#[test]
fn checkpoints() {
    let dir = tempfile::tempdir().unwrap();
    let device = burn::tensor::Device::flex();
    let cfg = tiny_net();
    let model = cfg.init(&device);
    let optim = burn::optim::SgdConfig::new().init();
    let state = TrainState {
        step: 3,
        order_seed: 1,
        batch_size: 16,
        log: Vec::new(),
    };
    let cp = save_checkpoint(dir.path(), &model, &optim, &state, 1).unwrap();
    let cps = list_checkpoints(dir.path()).unwrap();
    let fresh = || (cfg.init(&device), burn::optim::SgdConfig::new().init());
    for name in ["state.json", "model.bpk", "optim.bpk"] {
        let file = cp.join(name);
        let seed = std::fs::read(&file).unwrap();
        // Without the digests in state.json, so mutated weights reach the decoders.
        let state_json = std::fs::read(cp.join("state.json")).unwrap();
        let mut value: serde_json::Value = serde_json::from_slice(&state_json).unwrap();
        value.as_object_mut().unwrap().retain(|k, _| !k.ends_with("sha256"));
        let unchecked = value.to_string();
        assert!(load_newest_valid(&cps, fresh).unwrap().is_some());
        fuzz(&format!("checkpoint {name}"), seed.clone(), |bytes| {
            if name != "state.json" {
                std::fs::write(cp.join("state.json"), &unchecked).unwrap();
            }
            std::fs::write(&file, bytes).unwrap();
            let _ = load_newest_valid(&cps, fresh);
        });
        std::fs::write(&file, &seed).unwrap();
        std::fs::write(cp.join("state.json"), &state_json).unwrap();
    }
}

#[test]
fn records_logs_and_indexes() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("sweep.json");
    let sweep = br#"{"scene":"Art","format":"middlebury2005","reference":"1","scale":0.25,"planes":64,"depth_min":500.5,"depth_max":1200,"similarity":"zncc","width":347,"height":277}"#;
    fuzz_file("sweep.json", &p, sweep.to_vec(), SweepRecord::load);

    let p = dir.path().join("log.csv");
    let log = b"step,learning_rate,train_loss,train_accuracy,val_loss,val_accuracy,samples_per_second\n\
                0,0.001,,,0.69,0.5,\n10,0.001,0.6,0.7,0.5,0.8,1200.5\n"
        .to_vec();
    fuzz_file("log.csv", &p, log, mpsim::learned::curves::read_log_csv);
    fuzz_folder(
        "run config.json",
        &[("config.json", br#"{"name":"tiny","train":{"batch_size":16}}"#.to_vec())],
        &["config.json"],
        mpsim::learned::curves::read_run_info,
    );

    let csv = b"scene,method,accuracy\nArt,zncc,1.5\n\"Do,lls\",\"a \"\"b\"\"\",2\n".to_vec();
    let p = dir.path().join("t.csv");
    mpsim::eval::report::parse_csv(&p, std::str::from_utf8(&csv).unwrap()).unwrap();
    fuzz("report CSV", csv, |bytes| {
        let _ = mpsim::eval::report::parse_csv(&p, &String::from_utf8_lossy(bytes));
    });

    let p = dir.path().join("train.idx");
    let mut w = IndexWriter::create(&p, "{\"scenes\":[\"a\"]}").unwrap();
    for i in 0..3u16 {
        let mut sources = [0u16; MAX_SOURCES];
        sources[..2].copy_from_slice(&[i + 1, i + 2]);
        w.push(&SampleSpec {
            scene: 0,
            reference: i,
            source_count: 2,
            sources,
            x: 1.5,
            y: 2.5,
            depth: 600.0,
            label: 1,
        })
        .unwrap();
    }
    w.finish().unwrap();
    let seed = std::fs::read(&p).unwrap();
    fuzz_file("sample index", &p, seed, |p| {
        let r = IndexReader::open(p)?;
        let n = r.len();
        r.read_range(0, n.min(8) as usize)?;
        r.read_range(n.saturating_sub(1), 1).map(|_| ())
    });
}

/// Regressions the properties found, each a named error now.
#[test]
fn header_counts_do_not_allocate() {
    let dir = tempfile::tempdir().unwrap();
    // mview: the image count of the first line was a Vec capacity.
    std::fs::write(dir.path().join("t_par.txt"), "18446744073709551615\n").unwrap();
    let e = mview::load(dir.path()).err().unwrap().to_string();
    assert!(e.contains("t_par.txt") && e.contains("lists 0"), "{e}");
    // MVSNet pair.txt: a source count near usize::MAX wrapped 1 + 2n to 1 and became a capacity.
    let p = dir.path().join("pair.txt");
    std::fs::write(&p, "1\n0\n9223372036854775808\n").unwrap();
    let names = vec!["00000000".to_string()];
    let e = mvsnet::read_pairs(&p, &names).unwrap_err().to_string();
    assert!(e.contains("pair.txt:3") && e.contains("sources"), "{e}");
    // Sample index: the metadata length of the header was allocated before it was compared
    // with the file (4 GiB for 0xffffffff), and count · record size could wrap.
    let p = dir.path().join("train.idx");
    IndexWriter::create(&p, "{}").unwrap().finish().unwrap();
    let good = std::fs::read(&p).unwrap();
    let mut bad = good.clone();
    bad[24..28].copy_from_slice(&u32::MAX.to_le_bytes());
    std::fs::write(&p, &bad).unwrap();
    let e = IndexReader::open(&p).err().unwrap().to_string();
    assert!(
        e.contains("train.idx") && e.contains("4294967295 bytes of metadata"),
        "{e}"
    );
    let mut bad = good;
    bad[16..24].copy_from_slice(&(1u64 << 62).to_le_bytes());
    std::fs::write(&p, &bad).unwrap();
    let e = IndexReader::open(&p).err().unwrap().to_string();
    assert!(e.contains("train.idx") && e.contains("records"), "{e}");
    // COLMAP binary model and dense array: counts and sizes are bounded by the file's length.
    let cdir = tempfile::tempdir().unwrap();
    let mut files = colmap_binary_files().to_vec();
    files.push(("images/a.png", tiny_png(8, 6)));
    files.push(("images/b.png", tiny_png(8, 6)));
    write_all(cdir.path(), &files);
    let mut pts = files[2].1.clone();
    pts[51..59].copy_from_slice(&u64::MAX.to_le_bytes());
    std::fs::write(cdir.path().join("sparse/points3D.bin"), &pts).unwrap();
    let e = colmap::load(cdir.path()).err().unwrap().to_string();
    assert!(e.contains("points3D.bin: record 0 at byte 51: the track length"), "{e}");
    let p = dir.path().join("x.photometric.bin");
    std::fs::write(&p, b"4294967295&4294967295&4294967295&").unwrap();
    let e = read_colmap_array(&p).unwrap_err().to_string();
    assert!(
        e.contains("x.photometric.bin") && e.contains("more bytes than any file holds"),
        "{e}"
    );
}
