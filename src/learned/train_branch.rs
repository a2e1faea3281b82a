//! The shared branch's training pass on the host: forward and backward of conv → (max-pool) →
//! tanh → conv → (max-pool) → tanh over a batch of single-channel patches, with the model's own
//! parameters, as single-threaded GEMMs on channels-last maps, one chunk of patches per rayon
//! task. [`MultiPatchNet::forward_train`](crate::learned::model::MultiPatchNet::forward_train)
//! feeds its output to the head as a leaf of burn's graph and, after burn's backward, turns the
//! leaf's gradient into the four branch parameters' gradients here.
//!
//! Why not burn's autodiff for the branch: burn-autodiff runs the backward one graph node at a
//! time, and burn-flex parallelises an op only above ~256k elements, so the branch (four fifths
//! of the paper net's FLOPs) ran in cache-sized chunks whose convolution backward, pooling
//! scatter and copies each ran on one thread: the step kept 1.25 of 2 cores busy. Here each
//! chunk's whole forward and backward runs on one core, the chunks on both, and nothing waits.
//! The backward recomputes the im2col columns from the stored activations instead of keeping
//! them (they are k·k times the maps: ~100 MB per paper batch), so every chunk stays in cache.
//!
//! Values and gradients equal burn's convolutional forward up to float rounding (tanh is the
//! rational approximation [`fast_tanh`](crate::learned::model) shares with the sweep; tests in
//! `model.rs`). Partial gradients are summed in chunk order, so a step is deterministic.

use crate::learned::host_net::{bias_tanh_dispatch, burn_layout, gemm_layout, im2col, matmul_strided};
use rayon::prelude::*;

/// The branch's geometry and parameters in GEMM layout, for one patch size.
#[derive(Clone, Debug)]
pub(crate) struct TrainBranch {
    k: usize,
    c1: usize,
    c2: usize,
    pool: bool,
    /// Patch side S, conv 1's output side, its pooled side, conv 2's output side, its pooled side.
    s: usize,
    o1: usize,
    p1: usize,
    o2: usize,
    p2: usize,
    w1: Vec<f32>, // [k·k, c1]
    b1: Vec<f32>, // [c1]
    w2: Vec<f32>, // [k·k·c1, c2], rows in (ky, kx, c) order
    b2: Vec<f32>, // [c2]
    /// Every output position of conv 1 and conv 2 (y·o + x), the im2col row list of a map.
    pos1: Vec<u32>,
    pos2: Vec<u32>,
}

/// The branch parameters' gradients in burn's layouts.
pub(crate) struct BranchGrads {
    pub w1: Vec<f32>, // [c1, 1, k, k]
    pub b1: Vec<f32>, // [c1]
    pub w2: Vec<f32>, // [c2, c1, k, k]
    pub b2: Vec<f32>, // [c2]
}

/// What the backward needs of a forward: the patches and per chunk the activations after each
/// tanh and the pooling argmaxes (0..4 in (dy, dx) order).
pub(crate) struct BranchTape {
    patches: Vec<f32>, // [N, S, S]
    chunk: usize,
    chunks: Vec<ChunkTape>,
}

struct ChunkTape {
    h1: Vec<f32>,  // [n·p1·p1, c1]
    arg1: Vec<u8>, // [n·p1·p1, c1] (pooling only)
    h2: Vec<f32>,  // [n·p2·p2, c2]
    arg2: Vec<u8>, // [n·p2·p2, c2] (pooling only)
}

/// Per-chunk partial gradients in GEMM layout.
struct ChunkGrads {
    w1: Vec<f32>, // [k·k, c1]
    b1: Vec<f32>,
    w2: Vec<f32>, // [k·k·c1, c2]
    b2: Vec<f32>,
}

impl TrainBranch {
    /// From burn's parameters: `w1` [c1, 1, k, k], `w2` [c2, c1, k, k], biases (zeros when the
    /// convolution has none), for patches of side `s`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        k: usize,
        c1: usize,
        c2: usize,
        pool: bool,
        s: usize,
        w1: &[f32],
        b1: Vec<f32>,
        w2: &[f32],
        b2: Vec<f32>,
    ) -> Self {
        assert_eq!(w1.len(), c1 * k * k, "conv 1 weight");
        assert_eq!(w2.len(), c2 * c1 * k * k, "conv 2 weight");
        assert!(b1.len() == c1 && b2.len() == c2, "biases");
        let o1 = s + 1 - k;
        let p1 = if pool { o1 / 2 } else { o1 };
        let o2 = p1 + 1 - k;
        let p2 = if pool { o2 / 2 } else { o2 };
        TrainBranch {
            k,
            c1,
            c2,
            pool,
            s,
            o1,
            p1,
            o2,
            p2,
            w1: gemm_layout(w1, c1, 1, k * k),
            b1,
            w2: gemm_layout(w2, c2, c1, k * k),
            b2,
            pos1: (0..(o1 * o1) as u32).collect(),
            pos2: (0..(o2 * o2) as u32).collect(),
        }
    }

    /// Features per patch: c2·p2·p2 values in (c, y, x) order.
    pub fn features(&self) -> usize {
        self.c2 * self.p2 * self.p2
    }

    /// Patches per chunk: the largest per-chunk buffer (the im2col columns) within
    /// `chunk_bytes`, and at least four chunks per thread so both cores stay busy to the end.
    fn chunk_size(&self, count: usize, chunk_bytes: usize) -> usize {
        let per_patch = 4 * (self.o1 * self.o1 * self.k * self.k).max(self.o2 * self.o2 * self.k * self.k * self.c1);
        let tasks = 4 * rayon::current_num_threads().max(1);
        (chunk_bytes / per_patch).clamp(1, count.div_ceil(tasks).max(1))
    }

    /// The branch on `count` patches S×S (flat, `[N, S, S]`) → features `[N, c2·p2·p2]` and the
    /// tape for [`backward`](Self::backward).
    pub fn forward(&self, patches: Vec<f32>, count: usize, chunk_bytes: usize) -> (Vec<f32>, BranchTape) {
        let ss = self.s * self.s;
        assert_eq!(patches.len(), count * ss, "patches");
        let d = self.features();
        let chunk = self.chunk_size(count, chunk_bytes);
        let mut out = vec![0f32; count * d];
        let chunks: Vec<ChunkTape> = patches
            .par_chunks(chunk * ss)
            .zip(out.par_chunks_mut(chunk * d))
            .map(|(x, f)| self.forward_chunk(x, x.len() / ss, f))
            .collect();
        (out, BranchTape { patches, chunk, chunks })
    }

    /// Gradients of the branch parameters given the features' gradient `df` `[N, c2·p2·p2]`.
    pub fn backward(&self, tape: &BranchTape, df: &[f32]) -> BranchGrads {
        let (ss, d) = (self.s * self.s, self.features());
        assert_eq!(df.len() * ss, tape.patches.len() * d, "feature gradient");
        let parts: Vec<ChunkGrads> = tape
            .patches
            .par_chunks(tape.chunk * ss)
            .zip(df.par_chunks(tape.chunk * d))
            .zip(&tape.chunks)
            .map(|((x, g), t)| self.backward_chunk(x, x.len() / ss, t, g))
            .collect();
        // Summed in chunk order: the same result whatever thread ran which chunk.
        let mut sum = ChunkGrads {
            w1: vec![0.0; self.w1.len()],
            b1: vec![0.0; self.c1],
            w2: vec![0.0; self.w2.len()],
            b2: vec![0.0; self.c2],
        };
        for p in &parts {
            for (acc, part) in [
                (&mut sum.w1, &p.w1),
                (&mut sum.b1, &p.b1),
                (&mut sum.w2, &p.w2),
                (&mut sum.b2, &p.b2),
            ] {
                acc.iter_mut().zip(part.iter()).for_each(|(a, &v)| *a += v);
            }
        }
        let kk = self.k * self.k;
        BranchGrads {
            w1: burn_layout(&sum.w1, self.c1, 1, kk),
            b1: sum.b1,
            w2: burn_layout(&sum.w2, self.c2, self.c1, kk),
            b2: sum.b2,
        }
    }

    /// Forward of `n` patches into `out` `[n, c2·p2·p2]`.
    fn forward_chunk(&self, x: &[f32], n: usize, out: &mut [f32]) -> ChunkTape {
        let (k, c1, c2) = (self.k, self.c1, self.c2);
        let (m1, m2, r2) = (n * self.o1 * self.o1, n * self.o2 * self.o2, k * k * c1);
        let mut cols = vec![0f32; (m1 * k * k).max(m2 * r2)];
        self.cols1(x, n, &mut cols[..m1 * k * k]); // [m1, k·k]
        let mut y1 = vec![0f32; m1 * c1];
        matmul_strided(&mut y1, &cols, (k * k, 1), &self.w1, (c1, 1), m1, k * k, c1); // [m1, c1]
        let (h1, arg1) = self.activate(&y1, n, self.o1, c1, &self.b1); // [n·p1·p1, c1]
        self.cols2(&h1, n, &mut cols[..m2 * r2]); // [m2, k·k·c1]
        let mut y2 = vec![0f32; m2 * c2];
        matmul_strided(&mut y2, &cols, (r2, 1), &self.w2, (c2, 1), m2, r2, c2); // [m2, c2]
        let (h2, arg2) = self.activate(&y2, n, self.o2, c2, &self.b2); // [n·p2·p2, c2]
        let plane = self.p2 * self.p2;
        for (f, h) in out.chunks_exact_mut(c2 * plane).zip(h2.chunks_exact(plane * c2)) {
            for (pos, row) in h.chunks_exact(c2).enumerate() {
                for (c, &v) in row.iter().enumerate() {
                    f[c * plane + pos] = v; // (c, y, x) order, as burn's flattened NCHW
                }
            }
        }
        ChunkTape { h1, arg1, h2, arg2 }
    }

    /// Backward of one chunk: its share of the parameter gradients.
    fn backward_chunk(&self, x: &[f32], n: usize, t: &ChunkTape, df: &[f32]) -> ChunkGrads {
        let (k, c1, c2) = (self.k, self.c1, self.c2);
        let (m1, m2, r2) = (n * self.o1 * self.o1, n * self.o2 * self.o2, k * k * c1);
        let plane = self.p2 * self.p2;
        // Through tanh: dz = df · (1 − tanh²), back to channels-last.
        let mut dz2 = vec![0f32; n * plane * c2]; // [n·p2·p2, c2]
        for ((dz, g), h) in dz2
            .chunks_exact_mut(plane * c2)
            .zip(df.chunks_exact(c2 * plane))
            .zip(t.h2.chunks_exact(plane * c2))
        {
            for (pos, (row, hr)) in dz.chunks_exact_mut(c2).zip(h.chunks_exact(c2)).enumerate() {
                for (c, (v, &hv)) in row.iter_mut().zip(hr).enumerate() {
                    *v = g[c * plane + pos] * (1.0 - hv * hv);
                }
            }
        }
        let b2 = column_sums(&dz2, c2);
        let dy2 = self.unpool(dz2, &t.arg2, n, self.o2, c2); // [m2, c2]
        let mut cols = vec![0f32; (m1 * k * k).max(m2 * r2)];
        self.cols2(&t.h1, n, &mut cols[..m2 * r2]); // [m2, k·k·c1]
        let mut w2 = vec![0f32; r2 * c2];
        matmul_strided(&mut w2, &cols, (1, r2), &dy2, (c2, 1), r2, m2, c2); // colsᵀ·dy [k·k·c1, c2]
        matmul_strided(&mut cols, &dy2, (c2, 1), &self.w2, (1, c2), m2, c2, r2); // dy·W₂ᵀ [m2, k·k·c1]
        let mut dz1 = self.col2im(&cols[..m2 * r2], n); // [n·p1·p1, c1]
        for (v, &hv) in dz1.iter_mut().zip(&t.h1) {
            *v *= 1.0 - hv * hv;
        }
        let b1 = column_sums(&dz1, c1);
        let dy1 = self.unpool(dz1, &t.arg1, n, self.o1, c1); // [m1, c1]
        self.cols1(x, n, &mut cols[..m1 * k * k]); // [m1, k·k]
        let mut w1 = vec![0f32; k * k * c1];
        matmul_strided(&mut w1, &cols, (1, k * k), &dy1, (c1, 1), k * k, m1, c1); // colsᵀ·dy [k·k, c1]
        ChunkGrads { w1, b1, w2, b2 }
    }

    /// im2col of the patches for conv 1: `[n·o1·o1, k·k]`.
    fn cols1(&self, x: &[f32], n: usize, cols: &mut [f32]) {
        let (o, kk) = (self.o1, self.k * self.k);
        for (patch, rows) in x
            .chunks_exact(self.s * self.s)
            .zip(cols.chunks_exact_mut(o * o * kk))
            .take(n)
        {
            im2col(patch, self.s, 1, self.k, o, &self.pos1, rows);
        }
    }

    /// im2col of conv 1's activations for conv 2: `[n·o2·o2, k·k·c1]`.
    fn cols2(&self, h1: &[f32], n: usize, cols: &mut [f32]) {
        let (o, r) = (self.o2, self.k * self.k * self.c1);
        let map = self.p1 * self.p1 * self.c1;
        for (m, rows) in h1.chunks_exact(map).zip(cols.chunks_exact_mut(o * o * r)).take(n) {
            im2col(m, self.p1, self.c1, self.k, o, &self.pos2, rows);
        }
    }

    /// The adjoint of [`cols2`](Self::cols2): column gradients `[n·o2·o2, k·k·c1]` summed back
    /// onto the maps `[n·p1·p1, c1]`.
    fn col2im(&self, dcols: &[f32], n: usize) -> Vec<f32> {
        let (o, p, c1, k) = (self.o2, self.p1, self.c1, self.k);
        let run = k * c1;
        let mut out = vec![0f32; n * p * p * c1];
        for (map, rows) in out
            .chunks_exact_mut(p * p * c1)
            .zip(dcols.chunks_exact(o * o * k * run))
        {
            for (j, row) in rows.chunks_exact(k * run).enumerate() {
                let (y, x) = (j / o, j % o);
                for (ky, src) in row.chunks_exact(run).enumerate() {
                    let start = ((y + ky) * p + x) * c1;
                    map[start..start + run].iter_mut().zip(src).for_each(|(a, &v)| *a += v);
                }
            }
        }
        out
    }

    /// tanh(max-pool(y) + bias) of `n` channels-last maps h×h×c (`y` without the bias) →
    /// (maps p×p×c, argmax codes); without pooling tanh(y + bias) and no codes.
    fn activate(&self, y: &[f32], n: usize, h: usize, c: usize, bias: &[f32]) -> (Vec<f32>, Vec<u8>) {
        if !self.pool {
            let mut out = y.to_vec();
            bias_tanh_dispatch(&mut out, bias);
            return (out, Vec::new());
        }
        let p = h / 2;
        let mut out = vec![0f32; n * p * p * c];
        let mut arg = vec![0u8; n * p * p * c];
        for i in 0..n {
            for py in 0..p {
                for px in 0..p {
                    let at = |dy: usize, dx: usize| ((i * h + 2 * py + dy) * h + 2 * px + dx) * c;
                    let (a, b, cc, d) = (at(0, 0), at(0, 1), at(1, 0), at(1, 1));
                    let o = ((i * p + py) * p + px) * c;
                    for ch in 0..c {
                        // The first maximum in (dy, dx) order, as burn's max-pool takes it.
                        let (mut v, mut w) = (y[a + ch], 0u8);
                        for (code, at) in [(1u8, b), (2, cc), (3, d)] {
                            if y[at + ch] > v {
                                (v, w) = (y[at + ch], code);
                            }
                        }
                        out[o + ch] = v;
                        arg[o + ch] = w;
                    }
                }
            }
        }
        bias_tanh_dispatch(&mut out, bias);
        (out, arg)
    }

    /// The adjoint of the pooling: gradients of the pooled maps `[n·p·p, c]` routed to their
    /// argmax in maps h×h (zero elsewhere); without pooling the gradient itself.
    fn unpool(&self, dz: Vec<f32>, arg: &[u8], n: usize, h: usize, c: usize) -> Vec<f32> {
        if !self.pool {
            return dz;
        }
        let p = h / 2;
        let mut out = vec![0f32; n * h * h * c];
        for i in 0..n {
            for py in 0..p {
                for px in 0..p {
                    let o = ((i * p + py) * p + px) * c;
                    for ch in 0..c {
                        let w = arg[o + ch] as usize;
                        let (dy, dx) = (w >> 1, w & 1);
                        out[((i * h + 2 * py + dy) * h + 2 * px + dx) * c + ch] = dz[o + ch];
                    }
                }
            }
        }
        out
    }
}

/// Sums of the rows `[·, c]` per column.
fn column_sums(x: &[f32], c: usize) -> Vec<f32> {
    let mut s = vec![0f32; c];
    for row in x.chunks_exact(c) {
        s.iter_mut().zip(row).for_each(|(a, &v)| *a += v);
    }
    s
}
