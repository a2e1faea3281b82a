//! The head's first convolution by Winograd's minimal filtering (Lavin & Gray, "Fast
//! Algorithms for Convolutional Neural Networks", CVPR 2016), beyond the paper: F(4×4, 3×3)
//! for a 3×3 head (the shipped dense nets), F(2×2, 5×5) for a 5×5 one (the paper's net on its
//! pooled features).
//!
//! Why: with feature warping the sweep's time is the head, and 82 % of the shipped head's
//! multiply-adds are its first layer, a 3×3 convolution over the fused map (576 → 128); in the
//! paper's net the 5×5 layer (1600 → 2048) is 44 % of a tile's. F(m×m, k×k) computes each m×m
//! block of outputs from its 6×6 input window: the window is transformed (`Bᵀ d B`), each of
//! the 36 transformed positions is one GEMM `[T, C_in] · [C_in, C_out]` against the transformed
//! kernel (`G g Gᵀ`, once per model), and the 36 products are transformed back (`Aᵀ m A`). The
//! GEMMs do 36/16 multiply-adds per (input, output) channel pair and output instead of 9
//! (2.25× fewer) for F(4×4, 3×3), 36/4 instead of 25 (2.78× fewer) for F(2×2, 5×5); the
//! transforms are a few adds per value. Both use the points 0, ±1, ±2, ∞, so Bᵀ is the same.
//!
//! Rounding: the transforms cancel the terms of inputs outside an output's window only in
//! exact arithmetic, so an output differs from the direct sum by a few ulps of its window's
//! neighbours too. The cascade's plans therefore compute a block's whole input window
//! ([`crate::learned::host_net::HostNet::plan`]), so a score does not depend on what the plan
//! leaves out. Measured on real Art tiles with the shipped model, every score is within
//! 4.6e-5 of im2col's (tests/learned_engine.rs).

use crate::learned::host_net::matmul_strided;

/// Floats of one channel group in the transforms: a 256-bit vector.
const LANES: usize = 8;

/// Side of a block's input window (α = m + r − 1 = 6 for both F(4×4, 3×3) and F(2×2, 5×5))
/// and its transformed positions (α²).
const WINDOW: usize = 6;
const POINTS: usize = WINDOW * WINDOW;

/// Output blocks per call (T) when the transformed kernel is small. Measured on the 2-core VM,
/// the shipped head on a 128² tile against im2col (`host_engine_rates`), 5 interleaved
/// rounds: T = 16, 32 and 64 were 1.4–2.7× faster alike, the VM's noise larger than their
/// differences; 32 keeps a call's 36·T·C_out products (576 KB for 128 output channels) near a
/// core's L2.
const BLOCKS_PER_CALL: usize = 32;

/// Output blocks per call when the transformed kernel outgrows [`SMALL_KERNEL`] floats (the
/// paper's 64 → 2048 head: 36 · 64 · 2048 floats, 19 MB): every call streams the whole kernel
/// through the GEMMs' packing, so a call takes as many blocks as one tile has (169 for the
/// paper's 25×25 scores).
const BLOCKS_PER_CALL_LARGE: usize = 256;
const SMALL_KERNEL: usize = 1 << 20;

/// Output channels per GEMM and output transform in one call: bounds the products buffer
/// (36 · T · 256 floats) for the wide heads.
const OUTPUT_SLICE: usize = 256;

/// A k×k convolution's kernel transformed for F(m×m, k×k): F(4×4, 3×3) for k = 3,
/// F(2×2, 5×5) for k = 5.
#[derive(Clone, Debug)]
pub struct Winograd {
    /// Outputs per block side (m).
    block: usize,
    cin: usize,
    cout: usize,
    /// `G g Gᵀ` per transformed position ξ = 6·i + j, as GEMM operands.  // [36, C_in, C_out]
    kernel: Vec<f32>,
}

/// Reusable buffers of [`Winograd::conv_blocks`].
#[derive(Default)]
pub struct WinogradScratch {
    inputs: Vec<f32>,   // transformed input windows          [36, T, C_in]
    products: Vec<f32>, // their products with the kernel     [36, T, slice of C_out]
}

/// G of F(4, 3), the kernel transform (6 × 3), points 0, ±1, ±2, ∞ (Lavin & Gray's).
const G3: [[f64; 3]; WINDOW] = [
    [1.0 / 4.0, 0.0, 0.0],
    [-1.0 / 6.0, -1.0 / 6.0, -1.0 / 6.0],
    [-1.0 / 6.0, 1.0 / 6.0, -1.0 / 6.0],
    [1.0 / 24.0, 1.0 / 12.0, 1.0 / 6.0],
    [1.0 / 24.0, -1.0 / 12.0, 1.0 / 6.0],
    [0.0, 0.0, 1.0],
];

/// G of F(2, 5) (6 × 5), the same points (so the same input transform Bᵀ).
const G5: [[f64; 5]; WINDOW] = [
    [1.0 / 4.0, 0.0, 0.0, 0.0, 0.0],
    [-1.0 / 6.0, -1.0 / 6.0, -1.0 / 6.0, -1.0 / 6.0, -1.0 / 6.0],
    [-1.0 / 6.0, 1.0 / 6.0, -1.0 / 6.0, 1.0 / 6.0, -1.0 / 6.0],
    [1.0 / 24.0, 1.0 / 12.0, 1.0 / 6.0, 1.0 / 3.0, 2.0 / 3.0],
    [1.0 / 24.0, -1.0 / 12.0, 1.0 / 6.0, -1.0 / 3.0, 2.0 / 3.0],
    [0.0, 0.0, 0.0, 0.0, 1.0],
];

impl Winograd {
    /// From a k×k convolution's GEMM layout `[k·k·cin, cout]`, rows in (ky, kx, c) order.
    /// None for other kernels than 3×3 and 5×5, or channel counts that are not multiples of
    /// the vector width (the transforms are written for whole vectors; the caller keeps
    /// im2col then).
    pub fn new(weight: &[f32], k: usize, cin: usize, cout: usize) -> Option<Self> {
        let block = block_side(k, cin, cout)?;
        let g: Vec<&[f64]> = match k {
            3 => G3.iter().map(|r| r.as_slice()).collect(),
            _ => G5.iter().map(|r| r.as_slice()).collect(),
        };
        if weight.len() != k * k * cin * cout {
            return None;
        }
        let mut kernel = vec![0f32; POINTS * cin * cout];
        for c in 0..cin {
            for o in 0..cout {
                let w = |ky: usize, kx: usize| weight[((ky * k + kx) * cin + c) * cout + o] as f64;
                for (i, gi) in g.iter().enumerate() {
                    for (j, gj) in g.iter().enumerate() {
                        let mut v = 0.0;
                        for (ky, a) in gi.iter().enumerate() {
                            for (kx, b) in gj.iter().enumerate() {
                                v += a * b * w(ky, kx);
                            }
                        }
                        kernel[((i * WINDOW + j) * cin + c) * cout + o] = v as f32;
                    }
                }
            }
        }
        Some(Winograd {
            block,
            cin,
            cout,
            kernel,
        })
    }

    /// Outputs per block side (m).
    pub fn block(&self) -> usize {
        self.block
    }

    /// Blocks per call of [`Self::conv_blocks`] (more are split): a caller passing this many
    /// at a time wastes no pass over the kernel.
    pub fn blocks_per_call(&self) -> usize {
        if self.kernel.len() > SMALL_KERNEL {
            BLOCKS_PER_CALL_LARGE
        } else {
            BLOCKS_PER_CALL
        }
    }

    /// The convolution (no bias) of the channels-last map `input` `[·, iw, C_in]` at the m×m
    /// output blocks whose top-left outputs are `blocks` (output coordinates (x, y); the block
    /// reads input rows y..y + 6, columns x..x + 6) → `out` `[m²·blocks, C_out]`, block by
    /// block, each block's outputs row-major ((x, y), (x + 1, y), …, (x + m − 1, y + m − 1)).
    pub fn conv_blocks(
        &self,
        input: &[f32],
        iw: usize,
        blocks: &[(u32, u32)],
        out: &mut [f32],
        s: &mut WinogradScratch,
    ) {
        let (cin, cout) = (self.cin, self.cout);
        let outputs = self.block * self.block;
        debug_assert_eq!(out.len(), outputs * blocks.len() * cout);
        let per_call = self.blocks_per_call();
        let slice = cout.min(OUTPUT_SLICE);
        for (chunk, out) in blocks.chunks(per_call).zip(out.chunks_mut(outputs * per_call * cout)) {
            let t = chunk.len();
            // Each transformed position's matrix one cache line past a multiple of its size:
            // at T·C floats apart (a multiple of 4 KB) a block's 36 values would share one L1 set.
            let (pin, pout) = (padded(t * cin), padded(t * slice));
            s.inputs.resize(POINTS * pin, 0.0);
            s.products.resize(POINTS * pout, 0.0);
            transform_inputs_dispatch(input, iw, cin, chunk, pin, &mut s.inputs[..POINTS * pin]); // [36, T, C_in]
            for o in (0..cout).step_by(slice) {
                let n = slice.min(cout - o);
                for xi in 0..POINTS {
                    let kernel = &self.kernel[xi * cin * cout + o..(xi + 1) * cin * cout];
                    matmul_strided(
                        &mut s.products[xi * pout..xi * pout + t * n],
                        &s.inputs[xi * pin..xi * pin + t * cin],
                        (cin, 1),
                        kernel,
                        (cout, 1),
                        t,
                        cin,
                        n,
                    ); // [T, n]
                }
                let products = &s.products[..POINTS * pout];
                match self.block {
                    4 => transform_outputs4_dispatch(products, t, n, pout, cout, o, out),
                    _ => transform_outputs2_dispatch(products, t, n, pout, cout, o, out),
                } // [m²·T, C_out], channels o..o + n
            }
        }
    }

    /// Multiply-adds per output position in the GEMMs (the transforms' adds not counted).
    pub fn macs_per_output(&self) -> f64 {
        (POINTS * self.cin * self.cout) as f64 / (self.block * self.block) as f64
    }
}

/// The block side m of the Winograd algorithm the host engine uses for a k×k convolution of
/// `cin` → `cout` channels: 4 for 3×3, 2 for 5×5; None (im2col) for other kernels or channel
/// counts that are not multiples of the vector width.
pub fn block_side(k: usize, cin: usize, cout: usize) -> Option<usize> {
    if !cin.is_multiple_of(LANES) || !cout.is_multiple_of(LANES) {
        return None;
    }
    match k {
        3 => Some(4),
        5 => Some(2),
        _ => None,
    }
}

/// Multiply-adds of a k×k convolution of `cin` → `cout` channels at every output of a w×h map
/// as the host engine runs it: [`BlockGrid`]'s blocks by Winograd where it applies, one im2col
/// row per output otherwise.
pub fn conv_macs(k: usize, cin: usize, cout: usize, w: usize, h: usize) -> f64 {
    match block_side(k, cin, cout) {
        Some(m) if w >= m && h >= m => (w.div_ceil(m) * h.div_ceil(m) * POINTS * cin * cout) as f64,
        _ => (w * h * k * k * cin * cout) as f64,
    }
}

/// How m×m blocks tile a w×h map of outputs: at 0, m, 2m, … along each axis and, where m does
/// not divide the side, one more block ending at the last output, overlapping its neighbour.
/// Every output belongs to one block (its aligned one, or the last for the outputs past the
/// aligned ones), so no output is left to a slower path.
#[derive(Clone, Copy, Debug)]
pub struct BlockGrid {
    m: usize,
    w: usize,
    h: usize,
}

impl BlockGrid {
    /// None when a side is shorter than a block.
    pub fn new(m: usize, w: usize, h: usize) -> Option<Self> {
        (m > 0 && w >= m && h >= m).then_some(BlockGrid { m, w, h })
    }

    /// Block origins along an axis of `n` outputs.
    fn origins(n: usize, m: usize) -> impl Iterator<Item = usize> {
        let aligned = (0..n / m).map(move |i| i * m);
        aligned.chain((!n.is_multiple_of(m)).then_some(n - m))
    }

    /// The origin of the block that owns output `p` of an axis of `n`.
    fn owner(n: usize, m: usize, p: usize) -> usize {
        if p / m < n / m { m * (p / m) } else { n - m }
    }

    /// Every block's top-left output (x, y), row-major.
    pub fn blocks(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        Self::origins(self.h, self.m).flat_map(move |y| Self::origins(self.w, self.m).map(move |x| (x, y)))
    }

    /// Whether the block at `origin` owns output (x, y).
    pub fn owns(&self, origin: (usize, usize), (x, y): (usize, usize)) -> bool {
        Self::owner(self.w, self.m, x) == origin.0 && Self::owner(self.h, self.m, y) == origin.1
    }

    /// Outputs per block side.
    pub fn m(&self) -> usize {
        self.m
    }
}

crate::sweep::simd::multiversion!(fn transform_inputs_dispatch / transform_inputs_avx2 = transform_inputs(input: &[f32], iw: usize, cin: usize, blocks: &[(u32, u32)], point: usize, dst: &mut [f32]));
crate::sweep::simd::multiversion!(fn transform_outputs4_dispatch / transform_outputs4_avx2 = transform_outputs4(products: &[f32], t: usize, n: usize, point: usize, cout: usize, o0: usize, out: &mut [f32]));
crate::sweep::simd::multiversion!(fn transform_outputs2_dispatch / transform_outputs2_avx2 = transform_outputs2(products: &[f32], t: usize, n: usize, point: usize, cout: usize, o0: usize, out: &mut [f32]));

type Lanes = [f32; LANES];

/// Floats of one transformed position's matrix of `n` floats in the scratch buffers: `n` plus
/// one cache line, rounded to a cache line, so the 36 matrices start in different L1 sets.
fn padded(n: usize) -> usize {
    const LINE: usize = 16; // floats per 64-byte cache line
    n.div_ceil(LINE) * LINE + LINE
}

/// Bᵀ d of one column of six channel vectors (F(4, 3)'s input transform).
#[inline(always)]
fn input_1d([d0, d1, d2, d3, d4, d5]: [Lanes; WINDOW]) -> [Lanes; WINDOW] {
    let mut v = [[0f32; LANES]; WINDOW];
    for l in 0..LANES {
        v[0][l] = 4.0 * d0[l] - 5.0 * d2[l] + d4[l];
        v[1][l] = -4.0 * (d1[l] + d2[l]) + d3[l] + d4[l];
        v[2][l] = 4.0 * (d1[l] - d2[l]) - d3[l] + d4[l];
        v[3][l] = 2.0 * (d3[l] - d1[l]) - d2[l] + d4[l];
        v[4][l] = 2.0 * (d1[l] - d3[l]) - d2[l] + d4[l];
        v[5][l] = 4.0 * d1[l] - 5.0 * d3[l] + d5[l];
    }
    v
}

/// Aᵀ m of six product vectors for F(4, 3).
#[inline(always)]
fn output_1d4([m0, m1, m2, m3, m4, m5]: [Lanes; WINDOW]) -> [Lanes; 4] {
    let mut y = [[0f32; LANES]; 4];
    for l in 0..LANES {
        let (a, b) = (m1[l] + m2[l], m3[l] + m4[l]); // even parts
        let (c, d) = (m1[l] - m2[l], m3[l] - m4[l]); // odd parts
        y[0][l] = m0[l] + a + b;
        y[1][l] = c + 2.0 * d;
        y[2][l] = a + 4.0 * b;
        y[3][l] = c + 8.0 * d + m5[l];
    }
    y
}

/// Aᵀ m of six product vectors for F(2, 5): Aᵀ = [[1, 1, 1, 1, 1, 0], [0, 1, −1, 2, −2, 1]].
#[inline(always)]
fn output_1d2([m0, m1, m2, m3, m4, m5]: [Lanes; WINDOW]) -> [Lanes; 2] {
    let mut y = [[0f32; LANES]; 2];
    for l in 0..LANES {
        y[0][l] = m0[l] + (m1[l] + m2[l]) + (m3[l] + m4[l]);
        y[1][l] = (m1[l] - m2[l]) + 2.0 * (m3[l] - m4[l]) + m5[l];
    }
    y
}

/// Loads `LANES` floats at `at`.
#[inline(always)]
fn load(v: &[f32], at: usize) -> Lanes {
    v[at..at + LANES].try_into().expect("lanes")
}

/// Six channel vectors `stride` apart from `at`: a column of a window. A function, not a
/// closure: closures are not inlined into the AVX2 copies of the transforms.
#[inline(always)]
fn column(v: &[f32], at: usize, stride: usize) -> [Lanes; WINDOW] {
    [
        load(v, at),
        load(v, at + stride),
        load(v, at + 2 * stride),
        load(v, at + 3 * stride),
        load(v, at + 4 * stride),
        load(v, at + 5 * stride),
    ]
}

/// The 1-D transform `f` of a window's six columns (column j from `at + j·step`, its six
/// vectors `stride` apart). `f` is a function item, inlined: no closure.
#[inline(always)]
fn transform_columns<const R: usize>(
    v: &[f32],
    at: usize,
    step: usize,
    stride: usize,
    f: impl Fn([Lanes; WINDOW]) -> [Lanes; R],
) -> [[Lanes; R]; WINDOW] {
    [
        f(column(v, at, stride)),
        f(column(v, at + step, stride)),
        f(column(v, at + 2 * step, stride)),
        f(column(v, at + 3 * step, stride)),
        f(column(v, at + 4 * step, stride)),
        f(column(v, at + 5 * step, stride)),
    ]
}

/// `Bᵀ d B` of each block's 6×6 input window, channel vector by channel vector → `dst`
/// `[36, T, C_in]`, the matrices `point` floats apart. Arrays are built from their values,
/// never zeroed first, and there are no closures (nor `std::array::from_fn`'s): they are not
/// inlined into the AVX2 copy.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // i indexes the inner arrays of u: a transpose
fn transform_inputs(input: &[f32], iw: usize, cin: usize, blocks: &[(u32, u32)], point: usize, dst: &mut [f32]) {
    for (b, &(x, y)) in blocks.iter().enumerate() {
        let (x, y) = (x as usize, y as usize);
        for c in (0..cin).step_by(LANES) {
            // Columns first: u[j] = Bᵀ (column j), then each row of the result.
            let u = transform_columns(input, (y * iw + x) * cin + c, cin, iw * cin, input_1d);
            for i in 0..WINDOW {
                let v = input_1d([u[0][i], u[1][i], u[2][i], u[3][i], u[4][i], u[5][i]]);
                for (j, v) in v.iter().enumerate() {
                    let at = (i * WINDOW + j) * point + b * cin + c;
                    dst[at..at + LANES].copy_from_slice(v);
                }
            }
        }
    }
}

/// F(4, 3)'s output transform ([`transform_outputs`]).
#[inline(always)]
fn transform_outputs4(products: &[f32], t: usize, n: usize, point: usize, cout: usize, o0: usize, out: &mut [f32]) {
    transform_outputs::<4>(products, t, n, point, cout, o0, out, output_1d4);
}

/// F(2, 5)'s output transform ([`transform_outputs`]).
#[inline(always)]
fn transform_outputs2(products: &[f32], t: usize, n: usize, point: usize, cout: usize, o0: usize, out: &mut [f32]) {
    transform_outputs::<2>(products, t, n, point, cout, o0, out, output_1d2);
}

/// `Aᵀ m A` of each block's 36 products (`[36, T, n]`, the matrices `point` floats apart) →
/// output channels o0..o0 + n of its m×m outputs in `out` `[m²·T, C_out]` (built as
/// [`transform_inputs`]; `output_1d` is Aᵀ on one column, an `inline(always)` function).
#[inline(always)]
#[allow(clippy::needless_range_loop, clippy::too_many_arguments)] // a indexes r's inner arrays: a transpose
fn transform_outputs<const M: usize>(
    products: &[f32],
    t: usize,
    n: usize,
    point: usize,
    cout: usize,
    o0: usize,
    out: &mut [f32],
    output_1d: impl Fn([Lanes; WINDOW]) -> [Lanes; M],
) {
    for b in 0..t {
        for o in (0..n).step_by(LANES) {
            // Rows first: r[j] = Aᵀ (column j of m), then each output row.
            let r = transform_columns(products, b * n + o, point, WINDOW * point, &output_1d);
            for a in 0..M {
                let y = output_1d([r[0][a], r[1][a], r[2][a], r[3][a], r[4][a], r[5][a]]);
                for (bx, y) in y.iter().enumerate() {
                    let at = (M * M * b + M * a + bx) * cout + o0 + o;
                    out[at..at + LANES].copy_from_slice(y);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The blocks' outputs equal the direct k×k convolution (a sum in f64) to float rounding,
    /// on random weights and inputs of tanh-like magnitude, for F(4×4, 3×3) and F(2×2, 5×5),
    /// with more output channels than one slice of the GEMMs.
    #[test]
    fn winograd_equals_direct_convolution() {
        let mut seed = 12345u64;
        let mut rand = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 33) as f32 / (1u64 << 31) as f32) * 2.0 - 1.0
        };
        for (k, cin, cout) in [(3, 16, 24), (5, 8, 264)] {
            let (iw, ih) = (10, 8);
            let weight: Vec<f32> = (0..k * k * cin * cout).map(|_| rand() * 0.2).collect();
            let input: Vec<f32> = (0..iw * ih * cin).map(|_| rand()).collect();
            let direct = |x: usize, y: usize, o: usize| -> f64 {
                let mut s = 0f64;
                for ky in 0..k {
                    for kx in 0..k {
                        for c in 0..cin {
                            s += weight[((ky * k + kx) * cin + c) * cout + o] as f64
                                * input[((y + ky) * iw + x + kx) * cin + c] as f64;
                        }
                    }
                }
                s
            };
            let wino = Winograd::new(&weight, k, cin, cout).unwrap();
            let m = wino.block();
            assert_eq!(m + k - 1, WINDOW);
            let blocks: Vec<(u32, u32)> = [(0, 0), (4, 0), (2, 1), (0, 1), (3, 2)].to_vec();
            let mut out = vec![0f32; m * m * blocks.len() * cout];
            let mut s = WinogradScratch::default();
            wino.conv_blocks(&input, iw, &blocks, &mut out, &mut s);
            for (b, &(x, y)) in blocks.iter().enumerate() {
                for q in 0..m * m {
                    let (dx, dy) = (q % m, q / m);
                    for o in 0..cout {
                        let (got, want) = (
                            out[(m * m * b + q) * cout + o],
                            direct(x as usize + dx, y as usize + dy, o),
                        );
                        assert!(
                            (got as f64 - want).abs() < 1e-5,
                            "F({m}, {k}) block ({x}, {y}) output {q} channel {o}: {got} vs {want}"
                        );
                    }
                }
            }
            assert!(Winograd::new(&vec![0.0; k * k * 12 * cout], k, 12, cout).is_none());
        }
        assert!(Winograd::new(&[0.0; 49 * 8 * 8], 7, 8, 8).is_none());
    }

    /// Each output of a map belongs to exactly one block, and that block covers it.
    #[test]
    fn block_grid_owns_every_output_once() {
        for (m, w, h) in [(4, 8, 4), (4, 11, 6), (2, 25, 25), (2, 3, 2)] {
            let grid = BlockGrid::new(m, w, h).unwrap();
            for y in 0..h {
                for x in 0..w {
                    let owners: Vec<_> = grid.blocks().filter(|&b| grid.owns(b, (x, y))).collect();
                    assert_eq!(owners.len(), 1, "m {m}, {w}×{h}: ({x}, {y}) owned by {owners:?}");
                    let (ox, oy) = owners[0];
                    assert!((ox..ox + m).contains(&x) && (oy..oy + m).contains(&y) && ox + m <= w && oy + m <= h);
                }
            }
        }
        assert!(BlockGrid::new(4, 3, 9).is_none());
    }
}
