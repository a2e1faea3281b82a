#!/usr/bin/env python3
"""Classic plane-sweep peer in numpy: the job of `mpsim infer --similarity zncc|sad` on a
rectified Middlebury 2005 set, written independently, for side-by-side throughput runs
(scripts/bench_classic_vs_numpy.sh).

What it does, as mpsim does (src/sweep/, src/readers/middlebury2005.rs):
  * grey = Rec. 601 luma of the RGB PNGs (decoded here with zlib + numpy), area-averaged to
    --scale; cameras K = [f 0 cx; 0 f cy; 0 0 1], f = 3740 px, view k centred at 40·(k−1) mm
    along x, cx shifted by dmin·(k−1)/4 (the crop), scaled as mpsim scales them;
  * P fronto-parallel planes uniform in inverse depth over mpsim's depth range
    (full-size disparity 255 … 0); for rectified views the plane homography is a horizontal
    shift, so each source is warped by bilinear sampling along x; samples outside the source
    are invalid and a window holding one has no score for that pair;
  * per (reference, source) pair the windowed SAD (mean |r − s|) or 1 − ZNCC (grey values
    centred on 128; a window with variance ≤ 1e-2 in either image has no score) from separable
    box sums (windows clipped to the image; even windows put the pixel right-below the centre;
    see BoxSums), mean over the scored pairs, then a running winner-take-all over the planes
    with mpsim's parabola refinement and peak-ratio confidence.

Arithmetic is float32 throughout (mpsim keeps f32 channels but accumulates box sums in f64),
so costs differ in the last bits and near-ties may pick another plane. The reference rows are
cut into blocks of --block-rows (each with the rows its windows read), swept over all planes
one block at a time by --threads threads (numpy releases the GIL inside array operations).

Counting as `mpsim bench --suite classic`: width × height × planes × sources evaluations per
second of one whole depth map (reference statistics, every plane, consensus, winner and the
final maps; not loading or scaling the images), fastest of --repeats.

Prints one JSON line. With --compare-depth DEPTH.pfm (mpsim infer's depth map on the same
settings, written with --no-subpixel) it adds the agreement of the integer winners: the share of
pixels with the same winning plane, within one plane, and bad-2 (share of ground-truth pixels
more than 2 planes off, as `infer` prints it) of both.

  python3 scripts/zncc_numpy_peer.py --similarity zncc --window 32 [--scene DIR] [--ref 1]
      [--sources 0,2,3,4] [--scale 0.5] [--planes 256] [--repeats 1] [--threads N]
      [--block-rows 128] [--no-subpixel] [--compare-depth out/x/depth.pfm]
"""
import argparse
import json
import os
import struct
import sys
import threading
import time
import zlib

import numpy as np

F32 = np.float32
FOCAL_PX = 3740.0
VIEW_SPACING_MM = 40.0
GT_BASELINE_MM = 160.0
MAX_FULL_SIZE_DISPARITY = 255.0
MIN_VARIANCE = 1e-2
CENTRE = F32(128.0)


# ---------------------------------------------------------------- images

def read_png(path):
    """8-bit greyscale/RGB/RGBA, non-interlaced PNG → uint8 array (H, W, C)."""
    with open(path, "rb") as f:
        data = f.read()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        sys.exit(f"{path}: not a PNG")
    pos, idat, header = 8, [], None
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos:pos + 4])
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]
        pos += 12 + n
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            break
    w, h, depth, colour, _, _, interlace = header
    channels = {0: 1, 2: 3, 4: 2, 6: 4}.get(colour)
    if depth != 8 or channels is None or interlace != 0:
        sys.exit(f"{path}: only 8-bit non-interlaced grey/RGB(A) PNGs are supported")
    raw = np.frombuffer(zlib.decompress(b"".join(idat)), np.uint8).reshape(h, 1 + w * channels)
    filters = raw[:, 0].astype(np.int16)
    filtered = raw[:, 1:].reshape(h, w, channels).astype(np.int16)
    # Sub/Average/Paeth rows depend on the pixel to the left and the row above: decode along
    # anti-diagonals y + x = s, every pixel of a diagonal at once. Padded by one row and column
    # of zeros (PNG's "outside" bytes).
    out = np.zeros((h + 1, w + 1, channels), np.int16)
    for s in range(h + w - 1):
        ys = np.arange(max(0, s - w + 1), min(h - 1, s) + 1)
        xs = s - ys
        a = out[ys + 1, xs]       # left
        b = out[ys, xs + 1]       # up
        c = out[ys, xs]           # up-left
        f = filters[ys][:, None]
        pa, pb, pc = np.abs(b - c), np.abs(a - c), np.abs(a + b - 2 * c)
        paeth = np.where((pa <= pb) & (pa <= pc), a, np.where(pb <= pc, b, c))
        pred = np.select([f == 1, f == 2, f == 3, f == 4], [a, b, (a + b) >> 1, paeth], 0)
        out[ys + 1, xs + 1] = (filtered[ys, xs] + pred) & 255
    return out[1:, 1:].astype(np.uint8)


def grey(rgb):
    """Rec. 601 luma in f32, the products summed left to right as mpsim does."""
    r, g, b = (rgb[..., i].astype(F32) for i in range(3))
    return F32(0.299) * r + F32(0.587) * g + F32(0.114) * b


def area_weights(n_in, n_out, s):
    """(n_out, n_in) overlap of output pixel footprints [x/s, (x+1)/s) with input pixels."""
    edges = np.arange(n_out + 1) / s
    lo, hi = edges[:-1, None], edges[1:, None]
    px = np.arange(n_in)[None, :]
    return np.clip(np.minimum(hi, px + 1.0) - np.maximum(lo, px), 0.0, None)


def scaled(img, s):
    """Area-mean downsampling (s ≤ 1) with mpsim's output size round(W·s) × round(H·s)."""
    if abs(s - 1.0) < 1e-12:
        return img
    if s > 1.0:
        sys.exit("--scale above 1 is not supported by the peer")
    h, w = img.shape
    ax = area_weights(w, max(1, round(w * s)), s)
    ay = area_weights(h, max(1, round(h * s)), s)
    out = ay @ img.astype(np.float64) @ ax.T
    return (out / np.outer(ay.sum(1), ax.sum(1))).astype(F32)


def read_pfm(path):
    with open(path, "rb") as f:
        data = f.read()
    tokens, pos = [], 0
    while len(tokens) < 4:
        while data[pos:pos + 1].isspace():
            pos += 1
        start = pos
        while not data[pos:pos + 1].isspace():
            pos += 1
        tokens.append(data[start:pos].decode())
    pos += 1
    w, h, scale = int(tokens[1]), int(tokens[2]), float(tokens[3])
    arr = np.frombuffer(data[pos:pos + 4 * w * h], "<f4" if scale < 0 else ">f4").reshape(h, w)
    return arr[::-1].astype(F32)


# ---------------------------------------------------------------- scene

class Scene:
    """Reference, sources and per-plane x shifts of a Middlebury 2005 set at a scale."""

    def __init__(self, root, ref, sources, scale, planes):
        self.root, self.ref_name = root, ref
        with open(os.path.join(root, "dmin.txt")) as f:
            dmin = float(f.read().split()[0])
        names = [ref] + sources
        full = {k: grey(read_png(os.path.join(root, f"view{k}.png"))) for k in names}
        fh, fw = full[ref].shape
        size_class = 1.0 if fw > 1100 else 0.5 if fw > 600 else 1.0 / 3.0
        # Disparities in the images' pixels (the official 2005 releases).
        focal = FOCAL_PX * size_class
        self.images = {k: scaled(full[k], scale) for k in names}
        self.ref = self.images[ref]
        self.sources = [self.images[k] for k in sources]
        h, w = self.ref.shape
        self.width, self.height = w, h
        # Depth range: full-size disparity 255 (near) … 0 (far), planes uniform in 1/Z.
        near = focal * GT_BASELINE_MM / (MAX_FULL_SIZE_DISPARITY * size_class + dmin)
        far = focal * GT_BASELINE_MM / dmin
        self.inv_near, self.inv_far = 1.0 / near, 1.0 / far
        self.step = (self.inv_near - self.inv_far) / (planes - 1)
        inv_depth = self.inv_near - np.arange(planes) * self.step
        # Camera k: R = I, t = (−40·(k−1), 0, 0) mm, cx = (W−1)/2 + dmin·(k−1)/4, then scaled
        # by s (f·s, (cx + 0.5)·s − 0.5). A reference pixel x on the plane at depth Z lands at
        # u = x + (cx_k − cx_ref) + f·(t_k − t_ref)/Z in source k: a pure shift along x.
        fs = focal * scale
        cx = lambda k: ((fw - 1) / 2.0 + dmin * (k - 1) / 4.0 + 0.5) * scale - 0.5
        r = int(ref)
        self.shifts = np.array(
            [[cx(int(k)) - cx(r) + fs * (-VIEW_SPACING_MM * (int(k) - r)) * d for k in sources] for d in inv_depth]
        )  # [planes, sources]
        self.size_class, self.dmin, self.scale = size_class, dmin, scale

    def gt_planes(self):
        """Ground-truth plane index of disp{ref}.png, sampled as mpsim's DepthMap::scaled."""
        path = os.path.join(self.root, f"disp{self.ref_name}.png")
        disp = read_png(path)[..., 0].astype(np.float64)
        fh, fw = disp.shape
        s = self.scale
        sx = np.minimum(np.maximum(np.floor((np.arange(self.width) + 0.5) / s - 0.5 + 0.5), 0), fw - 1).astype(int)
        sy = np.minimum(np.maximum(np.floor((np.arange(self.height) + 0.5) / s - 0.5 + 0.5), 0), fh - 1).astype(int)
        d = disp[np.ix_(sy, sx)]
        depth = (FOCAL_PX * self.size_class * GT_BASELINE_MM / (d * 1.0 + self.dmin)).astype(F32)
        return np.where(d > 0, self.index_of(depth), np.nan)

    def index_of(self, depth):
        depth = depth.astype(np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(np.isfinite(depth) & (depth > 0), (self.inv_near - 1.0 / depth) / self.step, np.nan)


# ---------------------------------------------------------------- box sums

class BoxSums:
    """Sums over window×window boxes clipped to the image (zeros outside), one axis at a time by
    doubling: S₁ = x, S₂ₖ[i] = Sₖ[i] + Sₖ[i + k], and a window of S = Σ 2ʲ values is the sum of
    the Sₖ of its binary digits at increasing offsets: ⌊log₂ S⌋ + popcount(S) − 1 whole-array
    additions per axis (4 for 7, 5 for 32). Every sum is a short tree of additions, so float32
    keeps it to a few ulp of the window sum (an integral image's differences in float32 lose
    an ulp of the whole row's or column's running total instead). numpy's cumulative sums run
    one element at a time; these additions are vectorised.
    """

    def __init__(self, window):
        self.win = window
        self.before, self.after = window // 2, window - 1 - window // 2

    def _axis(self, x, axis, keep):
        axis %= x.ndim
        n, win, lo, hi = x.shape[axis], self.win, keep[0], keep[1]
        at = lambda s: (slice(None),) * axis + (s,)
        start, stop = lo - self.before, hi + self.after  # inputs the outputs lo..hi read
        if start >= 0 and stop <= n:
            xp = x[at(slice(start, stop))]
        else:
            shape = list(x.shape)
            shape[axis] = stop - start
            xp = np.zeros(shape, F32)
            s0, s1 = max(start, 0), min(stop, n)
            xp[at(slice(s0 - start, s1 - start))] = x[at(slice(s0, s1))]
        m, acc, offset, k, part = hi - lo, None, 0, 1, xp
        while True:
            if win & k:
                piece = part[at(slice(offset, offset + m))]
                acc = piece.copy() if acc is None else np.add(acc, piece, out=acc)
                offset += k
            if 2 * k > win:
                return acc
            size = part.shape[axis]
            part = part[at(slice(0, size - k))] + part[at(slice(k, size))]
            k *= 2

    def __call__(self, x, rows, cols):
        """x: (..., H, W) → window sums of output rows rows[0]:rows[1] and columns cols[0]:cols[1]."""
        return self._axis(self._axis(x, -1, cols), -2, rows)


def extents(n, before, after):
    """Window pixels inside [0, n) per position (float64)."""
    i = np.arange(n)
    return (np.minimum(i + after, n - 1) + 1 - np.maximum(i - before, 0)).astype(np.float64)


# ---------------------------------------------------------------- sweep

def warp(src, shift, width, out):
    """Source `src` shifted by `shift` (u = x + shift) with bilinear sampling along x, as mpsim's
    translation path: returns the valid columns [first, last] and writes their values to
    out[:, :last + 1 − first] (nothing when first > last)."""
    base = np.floor(shift)
    fx = shift - base
    if fx < 1e-9:
        fx = 0.0
    elif fx > 1.0 - 1e-9:
        base, fx = base + 1.0, 0.0
    base = int(base)
    sw = src.shape[1]
    first = max(-base, 0)
    last = min(sw - (2 if fx > 0 else 1) - base, width - 1)
    if first > last:
        return first, last
    n = last + 1 - first
    a = src[:, base + first:base + last + 1]
    o = out[:, :n]
    if fx == 0.0:
        o[...] = a
    else:
        np.subtract(src[:, base + first + 1:base + last + 2], a, out=o)
        o *= F32(fx)
        o += a
    return first, last


def scored_columns(first, last, width, before, after):
    """Output columns whose whole (clipped) window lies in the valid columns [first, last]."""
    lo = 0 if first == 0 else first + before
    hi = width - 1 if last == width - 1 else last - after
    return lo, hi


class Strip:
    """Output rows y0:y1 of the reference and the rows e0:e1 their windows read."""

    def __init__(self, scene, y0, y1, window, similarity, subpixel):
        self.scene, self.sim, self.subpixel = scene, similarity, subpixel
        self.box = BoxSums(window)
        b, a = self.box.before, self.box.after
        h, w = scene.height, scene.width
        self.y0, self.y1 = y0, y1
        self.e0, self.e1 = max(0, y0 - b), min(h, y1 + a)
        self.rows = (y0 - self.e0, y1 - self.e0)  # output rows inside the read rows
        n = np.outer(extents(h, b, a)[y0:y1], extents(w, b, a))
        self.inv_n = (1.0 / n).astype(F32)

    def run(self):
        sc, box = self.scene, self.box
        b, a = box.before, box.after
        w = sc.width
        e0, e1, rows = self.e0, self.e1, self.rows
        ho = self.y1 - self.y0
        ref = sc.ref[e0:e1]
        sources = [s[e0:e1] for s in sc.sources]
        if self.sim == "zncc":
            rc = ref - CENTRE
            sums = box(np.stack([rc, rc * rc]), rows, (0, w))
            mean_r = sums[0] * self.inv_n
            var_r = sums[1] * self.inv_n - mean_r * mean_r
            ref_ok = var_r > MIN_VARIANCE
            inv_std_r = np.where(ref_ok, 1.0 / np.sqrt(np.maximum(var_r, MIN_VARIANCE)), 0).astype(F32)
            sources = [s - CENTRE for s in sources]
            ref_cut = rc
        else:
            ref_cut = ref
        inf = F32(np.inf)
        best = np.full((ho, w), inf, F32)
        best_plane = np.full((ho, w), -10, np.int32)  # −10: none (p == none + 1 never holds)
        before_c = np.full((ho, w), inf, F32)
        after_c = np.full((ho, w), inf, F32)
        second = np.full((ho, w), inf, F32)
        lagged = np.full((ho, w), inf, F32)
        prev1 = np.full((ho, w), inf, F32)
        prev2 = np.full((ho, w), inf, F32)
        he = e1 - e0
        chan = np.empty((3 if self.sim == "zncc" else 1, he, w), F32)  # per-pair channels
        total = np.empty((ho, w), F32)
        count = np.empty((ho, w), F32)
        for p, shifts in enumerate(sc.shifts):
            total.fill(0)
            count.fill(0)
            for src, shift in zip(sources, shifts):
                # Valid columns [first, last] of the warped source, written into chan[0].
                first, last = warp(src, shift, w, chan[0])
                lo, hi = scored_columns(first, last, w, b, a)
                if first > last or lo > hi:
                    continue
                # Box sums over the valid columns only: the scored outputs never read beyond.
                x = chan[:, :, : last + 1 - first]
                r = ref_cut[:, first:last + 1]
                cols = (lo - first, hi + 1 - first)
                out = (slice(None), slice(lo, hi + 1))
                inv_n = self.inv_n[out]
                if self.sim == "sad":
                    np.subtract(x[0], r, out=x[0])
                    np.abs(x[0], out=x[0])
                    sums = box(x[0], rows, cols)
                    total[out] += np.multiply(sums, inv_n, out=sums)
                    count[out] += 1
                else:
                    np.multiply(x[0], x[0], out=x[1])
                    np.multiply(x[0], r, out=x[2])
                    sums = box(x, rows, cols)
                    m_s, s2, sr = np.multiply(sums, inv_n, out=sums)
                    var_s = s2 - m_s * m_s
                    ok = var_s > MIN_VARIANCE
                    ok &= ref_ok[out]
                    np.multiply(m_s, mean_r[out], out=m_s)
                    cov = np.subtract(sr, m_s, out=sr)
                    cov *= inv_std_r[out]
                    np.maximum(var_s, MIN_VARIANCE, out=var_s)
                    cov /= np.sqrt(var_s, out=var_s)
                    np.clip(cov, -1, 1, out=cov)
                    cost = np.subtract(1, cov, out=cov)  # 1 − ZNCC
                    cost *= ok
                    total[out] += cost
                    count[out] += ok
            # Mean over the scored pairs, then mpsim's running winner (src/sweep/winner.rs).
            if p >= 2:
                np.minimum(lagged, prev2, out=lagged)
            c = prev2  # plane p − 2's costs are no longer needed: reuse the buffer
            c.fill(inf)
            np.divide(total, count, out=c, where=count > 0)
            np.copyto(after_c, c, where=best_plane == p - 1)
            better = c < best
            far = best_plane < p - 1
            far &= ~better
            np.minimum(second, c, out=second, where=far)
            np.copyto(second, lagged, where=better)
            np.copyto(best, c, where=better)
            np.copyto(best_plane, p, where=better)
            np.copyto(before_c, prev1, where=better)
            np.copyto(after_c, inf, where=better)
            prev2, prev1 = prev1, c
        return self.finish(best, best_plane, before_c, after_c, second, len(sc.shifts))

    def finish(self, best, best_plane, before_c, after_c, second, planes):
        found = best_plane >= 0
        plane = np.where(found, best_plane, np.nan).astype(np.float64)
        if self.subpixel:
            a, b, c = before_c.astype(np.float64), best.astype(np.float64), after_c.astype(np.float64)
            with np.errstate(invalid="ignore"):
                curv = a - 2 * b + c
                good = np.isfinite(a) & np.isfinite(b) & np.isfinite(c) & (curv > 0)
                good &= (best_plane > 0) & (best_plane < planes - 1)
                offset = np.where(good, np.clip(0.5 * (a - c) / np.where(good, curv, 1), -0.5, 0.5), 0)
            plane = plane + offset.astype(F32)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.clip(1 - best / second, 0, 1)
            conf = np.where(~np.isfinite(second), 1, np.where(second <= 0, (best < second) * 1.0, ratio))
        return best_plane, plane.astype(F32), np.where(found, conf, 0).astype(F32)


def sweep(scene, window, similarity, threads, subpixel=True, block_rows=0):
    """One depth map: (integer winner or −10, fractional plane or NaN, confidence, depth).

    The reference rows are cut into blocks of `block_rows` (0: one block per thread), each swept
    over every plane on its own (with the rows its windows read); `threads` threads take blocks
    in turn. Small blocks keep a plane's arrays in the caches at the price of the halo rows.
    """
    h = scene.height
    blocks = threads if block_rows <= 0 else max(1, round(h / block_rows))
    bounds = np.linspace(0, h, blocks + 1).round().astype(int)
    strips = [Strip(scene, bounds[i], bounds[i + 1], window, similarity, subpixel) for i in range(blocks)]
    results = [None] * blocks
    todo = list(range(blocks))
    lock = threading.Lock()

    def work():
        while True:
            with lock:
                if not todo:
                    return
                i = todo.pop(0)
            results[i] = strips[i].run()

    pool = [threading.Thread(target=work) for _ in range(1, threads)]
    for t in pool:
        t.start()
    work()
    for t in pool:
        t.join()
    if any(r is None for r in results):
        sys.exit("a sweep thread failed")
    winner, plane, conf = (np.concatenate([r[k] for r in results]) for k in range(3))
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = np.where(np.isfinite(plane), 1.0 / (scene.inv_near - plane * scene.step), 0).astype(F32)
    return winner, plane, conf, depth


def bad(planes, gt, limit=2.0):
    """Share of GT pixels more than `limit` planes off (no estimate counts as off)."""
    valid = np.isfinite(gt)
    err = np.abs(planes - gt)
    return float(np.mean(~(err[valid] <= limit)))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default=os.path.join(os.environ.get("MPSIM_SHARED_DATA", "../shared/data"), "middlebury2005/Art"))
    ap.add_argument("--ref", default="1")
    ap.add_argument("--sources", default="0,2,3,4")
    ap.add_argument("--scale", type=float, default=0.5)
    ap.add_argument("--planes", type=int, default=256)
    ap.add_argument("--similarity", choices=["zncc", "sad"], default="zncc")
    ap.add_argument("--window", type=int, default=32)
    ap.add_argument("--repeats", type=int, default=1, help="timed runs; the fastest is reported")
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 1, help="row strips swept in parallel (default: all cores)")
    ap.add_argument("--block-rows", type=int, default=128, help="reference rows swept per block (0: one block per thread)")
    ap.add_argument("--no-subpixel", action="store_true")
    ap.add_argument("--compare-depth", help="mpsim infer's depth.pfm on the same settings")
    args = ap.parse_args()
    if args.planes < 2 or args.window < 1 or args.repeats < 1 or args.threads < 1:
        sys.exit("--planes ≥ 2, --window ≥ 1, --repeats ≥ 1 and --threads ≥ 1")
    sources = [s for s in args.sources.split(",") if s]
    scene = Scene(args.scene, args.ref, sources, args.scale, args.planes)
    threads = min(args.threads, scene.height)
    seconds = float("inf")
    for _ in range(args.repeats):
        t = time.perf_counter()
        winner, plane, conf, depth = sweep(scene, args.window, args.similarity, threads, not args.no_subpixel, args.block_rows)
        seconds = min(seconds, time.perf_counter() - t)
    evals = scene.width * scene.height * args.planes * len(sources)
    out = {
        "peer": "numpy",
        "numpy": np.__version__,
        "similarity": args.similarity,
        "window": args.window,
        "width": scene.width,
        "height": scene.height,
        "planes": args.planes,
        "sources": len(sources),
        "threads": threads,
        "seconds": seconds,
        "throughput": evals / seconds / 1e6,
        "unit": "M pixel·plane·view/s",
        "no_estimate": float(np.mean(winner < 0)),
    }
    gt = None
    if os.path.exists(os.path.join(args.scene, f"disp{args.ref}.png")):
        gt = scene.gt_planes()
        # Through the f32 depth map, as `infer` computes it (a winner exactly 2 planes off
        # counts as off or not by its rounding).
        out["bad2"] = bad(scene.index_of(depth), gt)
    if args.compare_depth:
        # Integer winners: compare with `mpsim infer --no-subpixel` on the same settings.
        theirs = read_pfm(args.compare_depth)
        if theirs.shape != plane.shape:
            sys.exit(f"{args.compare_depth}: {theirs.shape[1]}×{theirs.shape[0]}, the peer's map is {scene.width}×{scene.height}")
        their_plane = scene.index_of(theirs)
        mine = np.where(winner >= 0, winner, np.nan).astype(np.float64)
        both = np.isfinite(their_plane) & np.isfinite(mine)
        diff = np.abs(their_plane - mine)[both]
        out["compare"] = args.compare_depth
        out["both_estimated"] = float(both.mean())
        out["same_plane"] = float(np.sum(diff < 0.01) / both.size)
        out["within_1_plane"] = float(np.sum(diff < 1.01) / both.size)
        if gt is not None:
            with np.errstate(divide="ignore"):
                winner_depth = np.where(winner >= 0, 1.0 / (scene.inv_near - winner * scene.step), 0).astype(F32)
            out["bad2_winner"] = bad(scene.index_of(winner_depth), gt)
            out["mpsim_bad2"] = bad(their_plane, gt)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
