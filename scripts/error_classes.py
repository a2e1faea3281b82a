#!/usr/bin/env python3
"""Where depth maps of a Middlebury view go wrong: bad-2 per pixel class, one column per run.

    scripts/error_classes.py SCENE_DIR RUN_DIR [RUN_DIR ...]

SCENE_DIR is a Middlebury 2005/2006 folder with full-size disparity values (disp1.png, dmin.txt,
view0..6.png; ../shared/data/README.md: the 2006 ThirdSize copies store 3 × their pixel
disparity, recognised by "middlebury2006" in the path), RUN_DIR an `mpsim infer --ref 1` output (depth.pfm,
sweep.json with its scale). The GT is sampled at the run's scale (nearest); a pixel is bad when
its disparity is more than 2 full-size pixels off, as in `mpsim eval`'s bad-2 (to within the
sampling: the Art numbers come out 0.2–0.6 above eval's). Classes (a pixel can be in several):

- disc: the GT disparity spans more than 8 full-size pixels within 7×7 (depth edges);
- flat: reference grey-level std below 4 in 9×9, not disc (weak texture);
- occL / occR: hidden (z-buffer of the GT disparity) in view 0 / in view 2, 3 or 4;
- rest: none of these (textured, visible, away from edges).

Needs numpy and pillow (pip install numpy pillow).
"""
import json
import os
import sys

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from PIL import Image

FOCAL_MM_BASE = 3740 * 160  # focal length [px] × baseline [mm] of views 1–5 (README)


def read_pfm(path):
    with open(path, "rb") as f:
        f.readline()
        w, h = map(int, f.readline().split())
        scale = float(f.readline())
        data = np.frombuffer(f.read(), dtype="<f4" if scale < 0 else ">f4").reshape(h, w)
    return np.flipud(data).astype(np.float64)


def hidden_in(disp, k, half):
    """Pixels of view 1 hidden in view k: a nearer pixel lands on the same column
    (`half`: run pixels per stored disparity unit)."""
    h, w = disp.shape
    out = np.zeros((h, w), bool)
    for y in range(h):
        d = disp[y]
        column = np.arange(w) - (d * half) * (k - 1) / 4
        nearest = np.full(2 * w + 10, -1.0)
        for i in np.argsort(-d):
            if d[i] <= 0:
                continue
            b = int(round(column[i])) + 5
            if 0 <= b < len(nearest):
                if nearest[b] >= 0 and nearest[b] > d[i] + 1:
                    out[y, i] = True
                else:
                    nearest[b] = max(nearest[b], d[i])
    return out


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    scene, runs = sys.argv[1], sys.argv[2:]
    dmin = float(open(os.path.join(scene, "dmin.txt")).read().split()[0])
    gt_full = np.array(Image.open(os.path.join(scene, "disp1.png"))).astype(np.float64)
    grey_full = np.array(Image.open(os.path.join(scene, "view1.png")).convert("L")).astype(np.float64)
    estimates = []
    shape = None
    scale = None
    for run in runs:
        meta = json.load(open(os.path.join(run, "sweep.json")))
        z = read_pfm(os.path.join(run, "depth.pfm"))
        if shape is not None and z.shape != shape:
            sys.exit(f"{run}: {z.shape} differs from the first run's {shape}")
        shape, scale = z.shape, meta["scale"]
        with np.errstate(divide="ignore", invalid="ignore"):
            d = FOCAL_MM_BASE / z - dmin
        d[~(z > 0)] = np.nan
        estimates.append(d)
    h, w = shape
    ys = np.minimum((np.arange(h) / scale).round().astype(int), gt_full.shape[0] - 1)
    xs = np.minimum((np.arange(w) / scale).round().astype(int), gt_full.shape[1] - 1)
    gt, grey = gt_full[np.ix_(ys, xs)], grey_full[np.ix_(ys, xs)]
    valid = gt > 0
    padded = np.pad(np.where(valid, gt, np.nan), 3, mode="edge")
    windows = sliding_window_view(padded, (7, 7))
    with np.errstate(all="ignore"):
        disc = (np.nanmax(windows, axis=(2, 3)) - np.nanmin(windows, axis=(2, 3))) > 8
    flat = sliding_window_view(np.pad(grey, 4, mode="edge"), (9, 9)).std(axis=(2, 3)) < 4
    per_unit = scale / (3.0 if "middlebury2006" in os.path.abspath(scene) else 1.0)
    occ_left = hidden_in(gt, 0, per_unit)
    occ_right = hidden_in(gt, 2, per_unit) | hidden_in(gt, 3, per_unit) | hidden_in(gt, 4, per_unit)
    classes = {
        "all": valid,
        "disc": valid & disc,
        "flat": valid & flat & ~disc,
        "occL": valid & occ_left,
        "occR": valid & occ_right,
        "rest": valid & ~disc & ~flat & ~occ_left & ~occ_right,
    }
    names = [os.path.basename(os.path.normpath(r)) for r in runs]
    print("| class | share of GT px % | " + " | ".join(names) + " |")
    print("|---|---|" + "---|" * len(names))
    for name, mask in classes.items():
        cells = []
        for d in estimates:
            bad = ~(np.abs(d - gt) <= 2)
            cells.append("%.2f" % (100 * bad[mask].mean()) if mask.any() else "–")
        print("| %s | %.1f | %s |" % (name, 100 * mask.sum() / max(valid.sum(), 1), " | ".join(cells)))


if __name__ == "__main__":
    main()
