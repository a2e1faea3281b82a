#!/usr/bin/env python3
"""mpsim's depth maps fused by the real COLMAP (pycolmap's StereoFusion), against mpsim's fusion.

    python3 -m venv .venv-colmap && .venv-colmap/bin/pip install pycolmap numpy scipy pillow
    cargo build --release
    .venv-colmap/bin/python scripts/colmap_fusion.py [--out out/colmap_fusion]

1. `mpsim reconstruct --similarity zncc` on DTU scan 24 (../shared/data/dtu, the real
   calibrated scene; views 9-15 at quarter size by default, see --refs/--scale/--scene): its
   depth maps, its own fused cloud OUT/fused.ply, and OUT/colmap/, the same depth maps as a
   COLMAP dense workspace (images, sparse/ text model, stereo/depth_maps and normal_maps,
   stereo/fusion.cfg; src/io/colmap_workspace.rs).
2. Checks every OUT/colmap depth map with COLMAP's readers against mpsim's PFM
   (colmap_roundtrip.check_array) and that the normal maps are unit vectors facing the camera.
3. Fuses OUT/colmap with pycolmap.stereo_fusion (CPU, input_type="photometric"): with COLMAP's
   default options; with mpsim's thresholds (1 px, 1 %, no normal check, the pixel + 2 others);
   and with COLMAP's defaults on a copy whose principal points are shifted by -0.5 (COLMAP's
   dense code takes pixel (col, row) at K's coordinates as they are, mpsim's model keeps the
   SfM convention, so this row shows what the half-pixel offset accounts for).
4. Prints one Markdown table (also OUT/table.md): points, seconds, and the distance from each
   cloud to the nearest point of mpsim's fused cloud and back (mean, median; scene unit, mm).
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pycolmap
from scipy.spatial import cKDTree

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from colmap_roundtrip import ROOT, check_array, read_array  # noqa: E402

PLY_TYPES = {"float": "<f4", "double": "<f8", "uchar": "u1", "uint8": "u1", "int": "<i4", "uint": "<u4"}


def read_ply_xyz(path):
    """The vertices (N×3) of a binary little-endian PLY (mpsim's and COLMAP's layout)."""
    with open(path, "rb") as f:
        assert f.readline().strip() == b"ply", f"{path}: not a PLY"
        count, props = None, []
        while True:
            line = f.readline().decode().strip()
            if line == "end_header":
                break
            t = line.split()
            if t[:1] == ["format"]:
                assert t[1] == "binary_little_endian", f"{path}: {line}"
            elif t[:2] == ["element", "vertex"]:
                count = int(t[2])
            elif t[:1] == ["property"] and count is not None:
                props.append((t[2], PLY_TYPES[t[1]]))
        data = np.fromfile(f, dtype=np.dtype(props), count=count)
    return np.stack([data["x"], data["y"], data["z"]], axis=1).astype(np.float64)


def distances(a, b):
    """Distance from every point of a to its nearest neighbour in b."""
    return cKDTree(b).query(a, k=1, workers=-1)[0]


def check_workspace(ws, depth_dir, names):
    """Depth maps equal mpsim's PFMs (invalid → 0); normals unit, facing the camera."""
    rec = pycolmap.Reconstruction()
    rec.read_text(os.path.join(ws, "sparse"))
    for stem, name in names.items():
        depth = os.path.join(ws, "stereo", "depth_maps", f"{name}.photometric.bin")
        check_array(depth, os.path.join(depth_dir, f"{stem}.pfm"))
        d = read_array(depth)
        n = read_array(os.path.join(ws, "stereo", "normal_maps", f"{name}.photometric.bin"))
        assert n.shape == d.shape + (3,), f"{name}: normal map {n.shape}, depth {d.shape}"
        valid = d > 0
        length = np.linalg.norm(n[valid], axis=1)
        assert np.allclose(length, 1, atol=1e-5), f"{name}: normals not unit length"
        image = next(im for im in rec.images.values() if im.name == name)
        cam = rec.cameras[image.camera_id]
        fx, fy, cx, cy = cam.params
        h, w = d.shape
        x, y = np.meshgrid(np.arange(w), np.arange(h))
        ray = np.stack([(x - cx + 0.5) / fx, (y - cy + 0.5) / fy, np.ones_like(d)], axis=-1)
        assert ((n * ray).sum(-1)[valid] <= 1e-6).all(), f"{name}: a normal faces away from the camera"
    print(f"workspace: {len(rec.images)} images, {len(rec.points3D)} sparse points; depth maps equal the PFMs, "
          "normals unit and facing the camera", file=sys.stderr)


def shifted_workspace(ws, out):
    """A copy of the workspace whose cameras' principal points are shifted by -0.5."""
    if os.path.exists(out):
        shutil.rmtree(out)
    os.makedirs(os.path.join(out, "sparse"))
    for d in ("images", "stereo"):
        os.symlink(os.path.abspath(os.path.join(ws, d)), os.path.join(out, d))
    rec = pycolmap.Reconstruction()
    rec.read_text(os.path.join(ws, "sparse"))
    for cam in rec.cameras.values():
        p = np.array(cam.params)
        p[2:4] -= 0.5
        cam.params = p
    rec.write_text(os.path.join(out, "sparse"))
    return out


def fuse(ws, ply, **options):
    opts = pycolmap.StereoFusionOptions()
    for k, v in options.items():
        setattr(opts, k, v)
    t = time.time()
    pycolmap.stereo_fusion(ply, ws, workspace_format="COLMAP", input_type="photometric", options=opts,
                           output_type="PLY")
    return time.time() - t


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=os.path.join(ROOT, "out", "colmap_fusion"))
    ap.add_argument("--scene", default=os.path.join(ROOT, "..", "shared", "data", "dtu"))
    ap.add_argument("--refs", default="9,10,11,12,13,14,15")
    ap.add_argument("--scale", default="0.25")
    ap.add_argument("--mpsim", default=os.path.join(ROOT, "target", "release", "mpsim"))
    ap.add_argument("--skip-reconstruct", action="store_true", help="reuse OUT's depth maps and workspace")
    args = ap.parse_args()
    pycolmap.logging.minloglevel = 2  # COLMAP's per-image INFO lines off

    out = args.out
    if not args.skip_reconstruct:
        t = time.time()
        subprocess.run([args.mpsim, "reconstruct", "--scene", args.scene, "--refs", args.refs, "--similarity", "zncc",
                        "--scale", args.scale, "--out", out], check=True)
        print(f"mpsim reconstruct: {time.time() - t:.1f} s", file=sys.stderr)
    record = json.load(open(os.path.join(out, "reconstruct.json")))
    ws = os.path.join(out, record["colmap_workspace"]["path"])
    rec = pycolmap.Reconstruction()
    rec.read_text(os.path.join(ws, "sparse"))
    # fusion.cfg lists the images in the order of the record's views (depth/<stem>.pfm).
    cfg = [line.strip() for line in open(os.path.join(ws, "stereo", "fusion.cfg")) if line.strip()]
    assert len(cfg) == len(record["views"]), f"fusion.cfg has {len(cfg)} images, {len(record['views'])} views"
    names = dict(zip([v.replace("/", "__").replace("\\", "__") for v in record["views"]], cfg))
    check_workspace(ws, os.path.join(out, "depth"), names)

    mpsim_ply = os.path.join(out, "fused.ply")
    ref = read_ply_xyz(mpsim_ply)
    rows = [("mpsim fusion (≥ 2 other views, 1 px, 1 %)", mpsim_ply, record["fusion"]["seconds"])]
    runs = [
        ("COLMAP stereo_fusion, defaults (≥ 5 px, 2 px, 1 %, 10°)", ws, {}),
        ("COLMAP, mpsim's thresholds (≥ 3 px, 1 px, 1 %, no normal check)", ws,
         dict(min_num_pixels=3, max_reproj_error=1.0, max_depth_error=0.01, max_normal_error=180.0)),
        ("COLMAP defaults, principal point − 0.5 px", shifted_workspace(ws, os.path.join(out, "colmap_shifted")), {}),
    ]
    for i, (label, w, opts) in enumerate(runs):
        ply = os.path.join(out, f"colmap_fused_{i}.ply")
        rows.append((label, ply, fuse(w, ply, **opts)))

    unit = "mm" if "dtu" in os.path.abspath(args.scene).lower() else "scene unit"
    lines = [
        f"| cloud | points | seconds | to mpsim's: mean / median [{unit}] | mpsim's to it: mean / median [{unit}] |",
        "|---|---|---|---|---|",
    ]
    for label, ply, seconds in rows:
        pts = read_ply_xyz(ply)
        if ply == mpsim_ply:
            lines.append(f"| {label} | {len(pts)} | {seconds:.1f} | – | – |")
            continue
        a, b = distances(pts, ref), distances(ref, pts)
        lines.append(f"| {label} | {len(pts)} | {seconds:.1f} | {a.mean():.3f} / {np.median(a):.3f} "
                     f"| {b.mean():.3f} / {np.median(b):.3f} |")
    # The scale of those distances: one depth-map pixel at the median depth.
    cam = next(iter(rec.cameras.values()))
    depths = np.concatenate([read_array(os.path.join(ws, "stereo", "depth_maps", f"{n}.photometric.bin")).ravel()
                             for n in cfg])
    z = np.median(depths[depths > 0])
    table = "\n".join(lines)
    note = (f"{len(cfg)} views, {cam.width}×{cam.height}; one pixel at the median depth {z:.0f} {unit} is "
            f"{z / cam.params[0]:.3f} {unit}")
    print(table)
    print(note)
    with open(os.path.join(out, "table.md"), "w") as f:
        f.write(table + "\n\n" + note + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
