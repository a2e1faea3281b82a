#!/usr/bin/env python3
"""COLMAP interoperability fixtures and checks, made with the real COLMAP (pycolmap).

    python3 -m venv /tmp/pcvenv && /tmp/pcvenv/bin/pip install pycolmap numpy pillow

    # The fixtures of tests/colmap_binary.rs (tests/data/colmap/):
    /tmp/pcvenv/bin/python scripts/colmap_roundtrip.py fixtures
    # Read a dense array (e.g. mpsim infer's OUT/colmap/stereo/depth_maps/*.photometric.bin)
    # with COLMAP's reader and with read_array, optionally comparing it with infer's depth.pfm:
    /tmp/pcvenv/bin/python scripts/colmap_roundtrip.py check-array FILE.bin [--pfm depth.pfm]

`fixtures` builds a 5-view model of ../shared/data/hololens/000 (its K.txt and camera-to-world
poses.txt; frames 0, 3, 6, 9, 12 in sorted file-name order; 3D points unprojected from the
first frame's GT depth and tracked in every frame they project into; camera 1 PINHOLE, camera 2
OPENCV with zero distortion), writes it with pycolmap as text (`hololens5/text/`) and as binary
(`hololens5/bin/`), reads both back with pycolmap and checks they agree. It also writes dense
arrays: `depth_pycolmap.bin` with pycolmap.DepthMap.write (COLMAP's own Mat<float>::Write),
`normals_numpy.bin` (3 channels) with numpy in COLMAP's layout (write_array of COLMAP's former
scripts/python/read_write_dense.py), both read back with pycolmap and with read_array, and
`arrays.json` with the values (so the Rust test needs no Python).

The pixel convention: mpsim's K (video reader) has the top-left pixel centre at (0, 0), COLMAP
at (0.5, 0.5), so the model's principal point is K's + 0.5.
"""

import argparse
import json
import os
import sys

import numpy as np
import pycolmap

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENE = os.path.join(ROOT, "..", "shared", "data", "hololens", "000")
FRAMES = [0, 3, 6, 9, 12]
STRIDE = 60  # pixel step of the sampled GT depth (keeps the fixture a few KB)


def read_array(path):
    """COLMAP's read_array (scripts/python/read_write_dense.py), unchanged in behaviour."""
    with open(path, "rb") as fid:
        width, height, channels = np.genfromtxt(
            fid, delimiter="&", max_rows=1, usecols=(0, 1, 2), dtype=int
        )
        fid.seek(0)
        num_delimiter = 0
        byte = fid.read(1)
        while True:
            if byte == b"&":
                num_delimiter += 1
                if num_delimiter >= 3:
                    break
            byte = fid.read(1)
        array = np.fromfile(fid, np.float32)
    array = array.reshape((width, height, channels), order="F")
    return np.transpose(array, (1, 0, 2)).squeeze()


def write_array(array, path):
    """COLMAP's write_array (same layout as Mat<float>::Write)."""
    assert array.dtype == np.float32
    if array.ndim == 2:
        array = array[:, :, None]
    height, width, channels = array.shape
    with open(path, "wb") as fid:
        fid.write(f"{width}&{height}&{channels}&".encode())
        np.transpose(array, (1, 0, 2)).reshape(-1, order="F").astype("<f4").tofile(fid)


def load_png16(path):
    """A uint16 PNG (pycolmap.Bitmap reads 8 bits only)."""
    from PIL import Image

    return np.array(Image.open(path), dtype=np.float64)


def build_model():
    names = sorted(os.listdir(os.path.join(SCENE, "images")))
    k = np.loadtxt(os.path.join(SCENE, "K.txt"))
    poses = np.loadtxt(os.path.join(SCENE, "poses.txt")).reshape(-1, 4, 4)
    assert len(poses) == len(names)
    w, h = 540, 360
    fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2] + 0.5, k[1, 2] + 0.5
    rec = pycolmap.Reconstruction()
    cam1 = pycolmap.Camera(model="PINHOLE", width=w, height=h, params=[fx, fy, cx, cy], camera_id=1)
    cam2 = pycolmap.Camera(
        model="OPENCV", width=w, height=h, params=[fx, fy, cx, cy, 0, 0, 0, 0], camera_id=2
    )
    rec.add_camera_with_trivial_rig(cam1)
    rec.add_camera_with_trivial_rig(cam2)
    world_to_cam = []
    for i in FRAMES:
        c2w = poses[i]
        r = c2w[:3, :3].T
        t = -r @ c2w[:3, 3]
        world_to_cam.append((r, t))

    def project(j, p):
        r, t = world_to_cam[j]
        q = r @ p + t
        if q[2] <= 0:
            return None
        x, y = fx * q[0] / q[2] + cx, fy * q[1] / q[2] + cy
        return (x, y) if 0 <= x < w and 0 <= y < h else None

    # 3D points from the first frame's GT depth (millimetres → metres).
    depth = load_png16(os.path.join(SCENE, "depth", names[FRAMES[0]])) / 1000.0
    r0, t0 = world_to_cam[0]
    points = []
    for y in range(STRIDE // 2, h, STRIDE):
        for x in range(STRIDE // 2, w, STRIDE):
            z = depth[y, x]
            if z <= 0:
                continue
            pc = z * np.array([(x - k[0, 2]) / fx, (y - k[1, 2]) / fy, 1.0])
            points.append(r0.T @ (pc - t0))
    keypoints = [[] for _ in FRAMES]
    tracks = []
    for p in points:
        track = []
        for j in range(len(FRAMES)):
            xy = project(j, p)
            if xy is not None:
                track.append((j, len(keypoints[j])))
                keypoints[j].append(xy)
        tracks.append(track)
    for j, i in enumerate(FRAMES):
        image_id = 10 + j
        image = pycolmap.Image(
            name=names[i],
            keypoints=np.array(keypoints[j], dtype=np.float64).reshape(-1, 2),
            camera_id=1 if j < 3 else 2,
            image_id=image_id,
        )
        r, t = world_to_cam[j]
        rec.add_image_with_trivial_frame(image, pycolmap.Rigid3d(np.hstack([r, t[:, None]])))
    for p, track in zip(points, tracks):
        tr = pycolmap.Track()
        for j, idx in track:
            tr.add_element(10 + j, idx)
        rec.add_point3D(p, tr, np.array([128, 64, 32], dtype=np.uint8))
    return rec


def same_model(a, b):
    assert a.num_cameras() == b.num_cameras() and a.num_reg_images() == b.num_reg_images()
    assert a.num_points3D() == b.num_points3D()
    for cid, c in a.cameras.items():
        d = b.cameras[cid]
        assert (c.model, c.width, c.height) == (d.model, d.width, d.height)
        assert np.array_equal(c.params, d.params)
    for iid, im in a.images.items():
        jm = b.images[iid]
        assert im.name == jm.name and im.camera_id == jm.camera_id
        assert np.array_equal(im.cam_from_world().matrix(), jm.cam_from_world().matrix())
    for pid, p in a.points3D.items():
        assert np.array_equal(p.xyz, b.points3D[pid].xyz)


def fixtures(out):
    rec = build_model()
    text_dir = os.path.join(out, "hololens5", "text")
    bin_dir = os.path.join(out, "hololens5", "bin")
    for d in (text_dir, bin_dir):
        os.makedirs(d, exist_ok=True)
        for f in os.listdir(d):
            os.remove(os.path.join(d, f))
    rec.write_text(text_dir)
    rec.write_binary(bin_dir)
    # The text files print doubles with 17 significant digits, so both read back identically.
    t, b = pycolmap.Reconstruction(), pycolmap.Reconstruction()
    t.read_text(text_dir)
    b.read_binary(bin_dir)
    same_model(t, b)
    same_model(rec, b)
    print(f"model: {rec.num_reg_images()} images, {rec.num_points3D()} points -> {text_dir}, {bin_dir}")

    # Dense arrays: a depth map written by COLMAP itself, a 3-channel array written by numpy.
    h, w = 5, 7
    depth = (np.arange(h * w, dtype=np.float32).reshape(h, w) * 0.25 + 1.0).astype(np.float32)
    depth[0, 0] = 0.0  # unknown, as COLMAP stores it
    depth[h - 1, 2] = 123.456
    dm = pycolmap.DepthMap.from_array(depth, 0.0, float(depth.max()))
    depth_path = os.path.join(out, "depth_pycolmap.bin")
    dm.write(depth_path)
    normals = np.stack(
        [np.full((3, 4), 0.1, np.float32) * np.arange(1, 13, dtype=np.float32).reshape(3, 4) * (c + 1) for c in range(3)],
        axis=2,
    ).astype(np.float32)
    normals_path = os.path.join(out, "normals_numpy.bin")
    write_array(normals, normals_path)
    # Both read back by COLMAP's readers exactly.
    back = pycolmap.DepthMap()
    back.read(depth_path)
    assert np.array_equal(back.to_array(), depth) and np.array_equal(read_array(depth_path), depth)
    assert np.array_equal(read_array(normals_path), normals)
    nm = pycolmap.NormalMap()
    nm.read(normals_path)
    # COLMAP's Mat<float> keeps the channels planar (Get(row, col, slice) = data[slice·W·H +
    # row·W + col]), which read_array follows; pycolmap's NormalMap.to_array copies that buffer
    # as is into an H×W×3 array, so compare buffers, channel by channel.
    assert np.array_equal(nm.to_array().reshape(-1), np.transpose(normals, (2, 0, 1)).reshape(-1))
    with open(os.path.join(out, "arrays.json"), "w") as f:
        json.dump(
            {
                "depth_pycolmap.bin": {"height": h, "width": w, "channels": 1, "rows": depth.tolist()},
                "normals_numpy.bin": {
                    "height": 3,
                    "width": 4,
                    "channels": 3,
                    # [y][x][c], as read_array returns it
                    "pixels": normals.tolist(),
                },
            },
            f,
            indent=1,
        )
    print(f"arrays: {depth_path}, {normals_path}, arrays.json")


def read_pfm(path):
    with open(path, "rb") as f:
        assert f.readline().strip() == b"Pf"
        w, h = map(int, f.readline().split())
        scale = float(f.readline())
        data = np.fromfile(f, "<f4" if scale < 0 else ">f4").reshape(h, w)
    return np.flipud(data)


def check_array(path, pfm):
    a = read_array(path)
    m = pycolmap.DepthMap()
    m.read(path)
    b = m.to_array()
    assert np.array_equal(a, b), "read_array and pycolmap.DepthMap.read disagree"
    print(f"{path}: {a.shape[1]}×{a.shape[0]}, {np.count_nonzero(a)} non-zero, "
          f"range {a[a > 0].min() if a.any() else 0}..{a.max()} (read_array == pycolmap.DepthMap.read)")
    if pfm:
        d = read_pfm(pfm)
        d = np.where(np.isfinite(d) & (d > 0), d, 0).astype(np.float32)
        assert d.shape == a.shape, f"{pfm} is {d.shape}, {path} is {a.shape}"
        assert np.array_equal(d, a), f"{np.count_nonzero(d != a)} pixels differ from {pfm}"
        print(f"identical to {pfm} (invalid → 0)")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    f = sub.add_parser("fixtures")
    f.add_argument("--out", default=os.path.join(ROOT, "tests", "data", "colmap"))
    c = sub.add_parser("check-array")
    c.add_argument("file")
    c.add_argument("--pfm")
    args = ap.parse_args()
    if args.cmd == "fixtures":
        fixtures(args.out)
    else:
        check_array(args.file, args.pfm)
    return 0


if __name__ == "__main__":
    sys.exit(main())
