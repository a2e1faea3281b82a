//! COLMAP interoperability (issue 9, item 4): the binary sparse model, the dense array format
//! of `stereo/depth_maps/`, and `mpsim infer`/`eval` on them. The fixtures in
//! `tests/data/colmap/` were written by the real COLMAP (pycolmap) with
//! `scripts/colmap_roundtrip.py fixtures` (see the README there), so no Python runs here.

mod common;

use mpsim::depth_map::DepthMap;
use mpsim::io::colmap_array::{
    ColmapArray, read_colmap_array, read_colmap_depth, write_colmap_array, write_colmap_depth,
};
use mpsim::io::pfm::read_pfm;
use mpsim::readers::{Format, detect, load_scene};
use nalgebra::{Matrix3, Matrix4};
use std::path::{Path, PathBuf};
use std::process::Command;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/colmap")
}

fn hololens() -> PathBuf {
    common::shared_data().join("hololens/000")
}

/// The five frames of the fixture model (frames 0, 3, 6, 9, 12 of hololens/000).
const NAMES: [&str; 5] = ["00003.png", "00006.png", "00009.png", "00012.png", "00015.png"];

/// An undistorted COLMAP workspace in a temporary folder: `sparse/` holds the fixture model's
/// files of each format in `formats` ("text", "bin"), `images/` links the five frames.
fn workspace(formats: &[&str]) -> tempfile::TempDir {
    let t = tempfile::tempdir().unwrap();
    let sparse = t.path().join("sparse");
    std::fs::create_dir_all(&sparse).unwrap();
    std::fs::create_dir_all(t.path().join("images")).unwrap();
    for f in formats {
        for e in std::fs::read_dir(fixtures().join("hololens5").join(f)).unwrap() {
            let p = e.unwrap().path();
            std::fs::copy(&p, sparse.join(p.file_name().unwrap())).unwrap();
        }
    }
    for n in NAMES {
        std::os::unix::fs::symlink(hololens().join("images").join(n), t.path().join("images").join(n)).unwrap();
    }
    t
}

fn load_err(dir: &Path) -> String {
    load_scene(dir, Some("colmap")).unwrap_err().to_string()
}

#[test]
fn text_and_binary_models_load_to_identical_scenes() {
    let text = workspace(&["text"]);
    let bin = workspace(&["bin"]);
    assert_eq!(detect(bin.path()).unwrap(), Format::Colmap);
    let a = load_scene(text.path(), None).unwrap();
    let b = load_scene(bin.path(), None).unwrap();
    assert_eq!(a.views.len(), 5);
    assert_eq!((a.format.as_str(), a.unit.as_str()), ("colmap", "arbitrary"));
    assert_eq!(a.depth_range, b.depth_range);
    assert!(a.depth_range.is_some());
    for (va, vb) in a.views.iter().zip(&b.views) {
        // Exactly equal: pycolmap prints 17 significant digits, which parse back to the same f64.
        assert_eq!(va.name, vb.name);
        assert_eq!(va.camera, vb.camera, "{}", va.name);
        assert_eq!(va.depth_range, vb.depth_range, "{}", va.name);
        assert_eq!(va.image, vb.image);
        assert_eq!(va.path.file_name(), vb.path.file_name());
    }
    let names: Vec<&str> = b.views.iter().map(|v| v.name.as_str()).collect();
    assert_eq!(names, ["00003", "00006", "00009", "00012", "00015"]);
    // Every view observes some of the 3D points, so each has its own depth range, and the
    // range holds the GT depth the points were sampled from (metres, 2–6 m indoors).
    for v in &b.views {
        let r = v.depth_range.unwrap_or_else(|| panic!("{} has no depth range", v.name));
        assert!(r.min > 0.5 && r.max < 12.0, "{}: {r:?}", v.name);
    }

    // The calibration is the one the model was built from: K.txt (COLMAP's principal point is
    // K's + 0.5, shifted back on loading) and the camera-to-world poses.txt, inverted.
    let k = numbers(&hololens().join("K.txt"));
    let k = Matrix3::from_row_slice(&k);
    let poses = numbers(&hololens().join("poses.txt"));
    for (j, v) in b.views.iter().enumerate() {
        let c2w = Matrix4::from_row_slice(&poses[16 * 3 * j..16 * (3 * j + 1)]);
        let rc: Matrix3<f64> = c2w.fixed_view::<3, 3>(0, 0).into_owned();
        let r = rc.transpose();
        let t = -r * c2w.fixed_view::<3, 1>(0, 3);
        assert!((v.camera.k - k).abs().max() < 1e-9, "{}: {}", v.name, v.camera.k);
        // poses.txt has 7 significant digits, so its R is orthonormal to ~1e-7 only; COLMAP
        // stores the nearest rotation (a unit quaternion).
        let dr = (v.camera.r - r).abs().max();
        assert!(dr < 1e-5, "{}: {dr}", v.name);
        assert!((v.camera.t - t).abs().max() < 1e-9, "{}", v.name);
        assert_eq!((v.camera.width, v.camera.height), (540, 360));
    }
}

fn numbers(p: &Path) -> Vec<f64> {
    std::fs::read_to_string(p)
        .unwrap()
        .split_whitespace()
        .map(|t| t.parse().unwrap())
        .collect()
}

#[test]
fn binary_model_is_preferred_when_both_exist() {
    // As COLMAP's Reconstruction::Read: the three .bin files win over the .txt ones (here the
    // text model is broken, and the folder still loads).
    let t = workspace(&["text", "bin"]);
    std::fs::write(t.path().join("sparse/cameras.txt"), "1 PINHOLE 1 1 nan\n").unwrap();
    assert_eq!(load_scene(t.path(), None).unwrap().views.len(), 5);
    // Without one of the .bin files, the text model is read.
    std::fs::remove_file(t.path().join("sparse/points3D.bin")).unwrap();
    let e = load_err(t.path());
    assert!(e.contains("cameras.txt:1") && e.contains("non-finite"), "{e}");
    // Neither complete: the message names the missing files of both.
    std::fs::remove_file(t.path().join("sparse/images.txt")).unwrap();
    let e = load_err(t.path());
    assert!(
        e.contains("images.txt") && e.contains("missing") && e.contains("no points3D.bin"),
        "{e}"
    );
}

/// `path`'s bytes with `f` applied.
fn edit(path: &Path, f: impl FnOnce(&mut Vec<u8>)) {
    let mut b = std::fs::read(path).unwrap();
    f(&mut b);
    std::fs::write(path, b).unwrap();
}

#[test]
fn every_truncation_of_a_binary_model_file_is_a_named_error() {
    let t = workspace(&["bin"]);
    for f in ["cameras.bin", "images.bin", "points3D.bin"] {
        let p = t.path().join("sparse").join(f);
        let good = std::fs::read(&p).unwrap();
        for len in 0..good.len() {
            std::fs::write(&p, &good[..len]).unwrap();
            let e = load_err(t.path());
            assert!(
                e.contains(f) && e.contains("byte ") && (e.contains("truncated") || e.contains("bytes left hold")),
                "{f} cut to {len} bytes: {e}"
            );
        }
        std::fs::write(&p, &good).unwrap();
    }
    assert!(load_scene(t.path(), None).is_ok());
}

#[test]
fn bad_binary_records_name_file_record_and_offset() {
    let t = workspace(&["bin"]);
    let sp = t.path().join("sparse");
    let (cams, imgs, pts) = (sp.join("cameras.bin"), sp.join("images.bin"), sp.join("points3D.bin"));
    let (good_cams, good_imgs, good_pts) = (
        std::fs::read(&cams).unwrap(),
        std::fs::read(&imgs).unwrap(),
        std::fs::read(&pts).unwrap(),
    );
    let restore = || {
        std::fs::write(&cams, &good_cams).unwrap();
        std::fs::write(&imgs, &good_imgs).unwrap();
        std::fs::write(&pts, &good_pts).unwrap();
    };
    let set = |b: &mut Vec<u8>, at: usize, bytes: &[u8]| b[at..at + bytes.len()].copy_from_slice(bytes);

    // Counts larger than the file: refused before anything is reserved.
    for (path, what) in [
        (&cams, "camera count"),
        (&imgs, "image count"),
        (&pts, "3D point count"),
    ] {
        for n in [1u64 << 40, u64::MAX] {
            edit(path, |b| set(b, 0, &n.to_le_bytes()));
            let e = load_err(t.path());
            assert!(
                e.contains(&format!("byte 0: the {what} is {n}, but the")) && e.contains("hold at most"),
                "{e}"
            );
            restore();
        }
    }
    // cameras.bin: count (8 bytes); record 0 = PINHOLE at 8..64 (id, model id at 12, width at
    // 16, height, 4 params); record 1 = OPENCV at 64..152 (model id at 68, k1 at 120).
    edit(&cams, |b| set(b, 68, &99i32.to_le_bytes()));
    let e = load_err(t.path());
    assert!(
        e.contains("cameras.bin: record 1 at byte 68: unknown camera model id 99"),
        "{e}"
    );
    restore();
    edit(&cams, |b| set(b, 68, &5i32.to_le_bytes()));
    let e = load_err(t.path());
    assert!(
        e.contains("record 1 at byte 68") && e.contains("fisheye camera model OPENCV_FISHEYE"),
        "{e}"
    );
    restore();
    edit(&cams, |b| set(b, 120, &0.01f64.to_le_bytes()));
    let e = load_err(t.path());
    assert!(
        e.contains("cameras.bin: record 1 at byte 64") && e.contains("undistort first: colmap image_undistorter"),
        "{e}"
    );
    restore();
    // PINHOLE → SIMPLE_PINHOLE: three parameters, the fourth is then read as the next record.
    edit(&cams, |b| set(b, 12, &0i32.to_le_bytes()));
    assert!(load_err(t.path()).contains("cameras.bin: record 1"));
    restore();
    edit(&cams, |b| set(b, 16, &0u64.to_le_bytes()));
    let e = load_err(t.path());
    assert!(e.contains("record 0 at byte 16: image size 0×360"), "{e}");
    restore();
    edit(&cams, |b| set(b, 32, &f64::NAN.to_le_bytes()));
    let e = load_err(t.path());
    assert!(
        e.contains("record 0 at byte 32") && e.contains("not a finite number"),
        "{e}"
    );
    restore();
    edit(&cams, |b| b.extend_from_slice(b"junk"));
    let e = load_err(t.path());
    assert!(e.contains("cameras.bin: byte 152: 4 bytes after the last"), "{e}");
    restore();

    // images.bin: count; record 0 at 8: id, QW at 12, ..., camera id at 68, name at 72.
    edit(&imgs, |b| set(b, 12, &0.5f64.to_le_bytes()));
    let e = load_err(t.path());
    assert!(
        e.contains("images.bin: record 0 at byte 12") && e.contains("quaternion"),
        "{e}"
    );
    restore();
    edit(&imgs, |b| set(b, 68, &9u32.to_le_bytes()));
    let e = load_err(t.path());
    assert!(
        e.contains("images.bin: record 0 at byte 8") && e.contains("camera 9 is not in"),
        "{e}"
    );
    restore();
    edit(&imgs, |b| b[72] = b'x');
    let e = load_err(t.path());
    assert!(
        e.contains("images.bin: record 0 at byte 8") && e.contains("x0003.png does not exist"),
        "{e}"
    );
    restore();
    // The 2D point count of record 0 (after "00003.png\0" at 72..82).
    edit(&imgs, |b| set(b, 82, &(u64::MAX / 2).to_le_bytes()));
    let e = load_err(t.path());
    assert!(e.contains("record 0 at byte 82: the 2D point count"), "{e}");
    restore();
    // Record 1 with record 0's id.
    let second = 82 + 8 + 24 * u64::from_le_bytes(good_imgs[82..90].try_into().unwrap()) as usize;
    edit(&imgs, |b| set(b, second, &10u32.to_le_bytes()));
    let e = load_err(t.path());
    assert!(
        e.contains(&format!("record 1 at byte {second}: image id 10 appears twice")),
        "{e}"
    );
    restore();

    // points3D.bin: count; record 0 at 8: id, xyz at 16..40, rgb, error, track length at 51,
    // then (image id, point2D idx) pairs from 59.
    edit(&pts, |b| set(b, 59, &77u32.to_le_bytes()));
    let e = load_err(t.path());
    assert!(
        e.contains("points3D.bin: record 0 at byte 59: track refers to image 77"),
        "{e}"
    );
    restore();
    edit(&pts, |b| set(b, 51, &u64::MAX.to_le_bytes()));
    let e = load_err(t.path());
    assert!(
        e.contains("record 0 at byte 51: the track length is 18446744073709551615"),
        "{e}"
    );
    restore();
    assert!(load_scene(t.path(), None).is_ok());
}

#[test]
fn dense_arrays_round_trip_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("a.bin");
    let mut x = 0x1234_5678u32;
    let mut next = || {
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        f32::from_bits(x)
    };
    // Arbitrary bit patterns (NaNs compared by bits), several shapes and channel counts.
    for (w, h, c) in [(1, 1, 1), (7, 5, 1), (4, 3, 3), (33, 2, 2)] {
        let a = ColmapArray {
            width: w,
            height: h,
            channels: c,
            data: (0..w * h * c).map(|_| next()).collect(),
        };
        write_colmap_array(&p, &a).unwrap();
        let b = read_colmap_array(&p).unwrap();
        assert_eq!((b.width, b.height, b.channels), (w, h, c));
        let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a.data), bits(&b.data));
        assert!(!dir.path().join("a.bin.tmp").exists());
    }
    let d = DepthMap::from_vec(3, 2, vec![1.0, 2.5, 0.0, f32::NAN, -1.0, 1e-30]);
    write_colmap_depth(&p, &d).unwrap();
    assert_eq!(read_colmap_depth(&p).unwrap().data, [1.0, 2.5, 0.0, 0.0, 0.0, 1e-30]);
    assert_eq!(&std::fs::read(&p).unwrap()[..6], b"3&2&1&");
}

#[test]
fn dense_arrays_written_by_colmap_and_numpy_read_to_their_values() {
    let want: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fixtures().join("arrays.json")).unwrap()).unwrap();
    // pycolmap.DepthMap.write (COLMAP's Mat<float>::Write): 7×5, one channel.
    let spec = &want["depth_pycolmap.bin"];
    let d = read_colmap_depth(&fixtures().join("depth_pycolmap.bin")).unwrap();
    assert_eq!((d.width, d.height), (7, 5));
    for (y, row) in spec["rows"].as_array().unwrap().iter().enumerate() {
        for (x, v) in row.as_array().unwrap().iter().enumerate() {
            assert_eq!(d.get(x, y), v.as_f64().unwrap() as f32, "({x}, {y})");
        }
    }
    assert_eq!((d.get(0, 0), d.get(2, 4)), (0.0, 123.456));
    // numpy in read_array's layout, three channels: pixels[y][x][c] = data[c·W·H + y·W + x].
    let a = read_colmap_array(&fixtures().join("normals_numpy.bin")).unwrap();
    assert_eq!((a.width, a.height, a.channels), (4, 3, 3));
    for (y, row) in want["normals_numpy.bin"]["pixels"]
        .as_array()
        .unwrap()
        .iter()
        .enumerate()
    {
        for (x, px) in row.as_array().unwrap().iter().enumerate() {
            for (c, v) in px.as_array().unwrap().iter().enumerate() {
                assert_eq!(
                    a.data[c * 12 + y * 4 + x],
                    v.as_f64().unwrap() as f32,
                    "({x}, {y}, {c})"
                );
            }
        }
    }
    // What mpsim writes is byte for byte what COLMAP wrote.
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("d.bin");
    write_colmap_depth(&p, &d).unwrap();
    assert_eq!(
        std::fs::read(&p).unwrap(),
        std::fs::read(fixtures().join("depth_pycolmap.bin")).unwrap()
    );
}

#[test]
fn bad_dense_arrays_are_named_errors() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.photometric.bin");
    let mut ok = b"2&1&1&".to_vec();
    ok.extend_from_slice(&1.5f32.to_le_bytes());
    ok.extend_from_slice(&2.5f32.to_le_bytes());
    let cases: Vec<(Vec<u8>, &str)> = vec![
        (b"".to_vec(), "byte 0: not a COLMAP dense array: expected the width"),
        (
            b"2&1&".to_vec(),
            "byte 4: not a COLMAP dense array: expected the channels",
        ),
        (b"2,1,1,".to_vec(), "byte 1: not a COLMAP dense array"),
        (b"Pf\n2 1\n".to_vec(), "byte 0: not a COLMAP dense array"),
        (b"0&1&1&".to_vec(), "byte 0: the width 0 is not a positive size"),
        (
            b"2&99999999999999999999&1&".to_vec(),
            "the height 99999999999999999999 is not a positive size",
        ),
        (
            b"2&1&123456789012345678901&".to_vec(),
            "byte 24: not a COLMAP dense array",
        ),
        (
            b"4294967296&4294967296&4294967296&".to_vec(),
            "more bytes than any file holds",
        ),
        (
            ok[..ok.len() - 1].to_vec(),
            "2×1×1 float32 values (8 bytes), the file has 7 data bytes",
        ),
        ([&ok[..], b"x"].concat(), "the file has 9 data bytes"),
    ];
    for (bytes, want) in cases {
        std::fs::write(&p, &bytes).unwrap();
        let e = read_colmap_array(&p).unwrap_err().to_string();
        assert!(e.contains("bad.photometric.bin") && e.contains(want), "{want}: {e}");
    }
    std::fs::write(&p, &ok).unwrap();
    assert_eq!(read_colmap_depth(&p).unwrap().data, [1.5, 2.5]);
    let e = read_colmap_depth(&fixtures().join("normals_numpy.bin"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("normals_numpy.bin") && e.contains("has 3"), "{e}");
}

fn run(args: &[&std::ffi::OsStr]) -> String {
    let o = Command::new(common::mpsim_bin()).args(args).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout).unwrap()
}

#[test]
fn infer_writes_colmap_depth_and_eval_reads_it() {
    let tmp = tempfile::tempdir().unwrap();
    // On the binary model: the depth map is named after the image, as COLMAP names it.
    let ws = workspace(&["bin"]);
    let out = tmp.path().join("holo");
    let sweep = [
        "--similarity",
        "sad",
        "--window",
        "5",
        "--planes",
        "16",
        "--scale",
        "0.25",
    ];
    let mut args: Vec<&std::ffi::OsStr> = ["infer", "--ref", "00009", "--views", "3", "--scene"]
        .iter()
        .map(|s| s.as_ref())
        .collect();
    args.push(ws.path().as_os_str());
    args.extend(["--out".as_ref(), out.as_os_str()]);
    args.extend(sweep.iter().map(std::ffi::OsStr::new));
    run(&args);
    let bin = out.join("colmap/stereo/depth_maps/00009.png.photometric.bin");
    let pfm = read_pfm(&out.join("depth.pfm")).unwrap();
    let colmap = read_colmap_depth(&bin).unwrap();
    let zeroed: Vec<f32> = pfm
        .data
        .iter()
        .map(|v| if DepthMap::is_valid(*v) { *v } else { 0.0 })
        .collect();
    assert_eq!((colmap.width, colmap.height), (pfm.width, pfm.height));
    assert_eq!(colmap.data, zeroed);
    assert!(colmap.valid_count() > 0);
    // A rerun replaces the folder, colmap/ included (it is infer's own).
    run(&args);
    assert!(bin.is_file());

    // On Art (GT depth): eval of the COLMAP copy gives the table of the PFM, and finds the
    // sweep.json of OUT from colmap/stereo/depth_maps/.
    let out = tmp.path().join("art");
    let art = common::shared_data().join("middlebury2005/Art");
    let mut args: Vec<&std::ffi::OsStr> = vec!["infer".as_ref(), "--ref".as_ref(), "1".as_ref(), "--scene".as_ref()];
    args.push(art.as_os_str());
    args.extend(["--out".as_ref(), out.as_os_str()]);
    args.extend(sweep.iter().map(std::ffi::OsStr::new));
    run(&args);
    let bin = out.join("colmap/stereo/depth_maps/view1.png.photometric.bin");
    let eval = |depth: &Path| {
        run(&[
            "eval".as_ref(),
            "--depth".as_ref(),
            depth.as_os_str(),
            "--scene".as_ref(),
            art.as_os_str(),
            "--label".as_ref(),
            "x".as_ref(),
        ])
    };
    let from_pfm = eval(&out.join("depth.pfm"));
    let from_bin = eval(&bin);
    assert!(from_pfm.contains("| x"), "{from_pfm}");
    assert_eq!(from_pfm, from_bin);
}
