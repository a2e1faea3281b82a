//! The head's 3×3 convolution by Winograd's minimal filtering F(2×2, 3×3) (Lavin & Gray, "Fast
//! Algorithms for Convolutional Neural Networks", CVPR 2016), beyond the paper.
//!
//! Why: with feature warping the sweep's time is the head, and 82 % of the head's multiply-adds
//! are its first layer, a 3×3 convolution over the fused map (576 → 128 for the shipped net).
//! F(2×2, 3×3) computes each 2×2 block of outputs from its 4×4 input window with 16 products
//! per (input, output) channel pair instead of 36: the input window is transformed (`Bᵀ d B`),
//! each of the 16 transformed positions is one GEMM `[T, C_in] · [C_in, C_out]` against the
//! transformed kernel (`G g Gᵀ`, once per model), and the 16 products are transformed back
//! (`Aᵀ m A`). The GEMMs do 2.25× fewer multiply-adds than im2col's; the transforms are adds.
//!
//! F(2, 3)'s transforms keep each output's support: output 0 of a block reads only inputs 0–2
//! and output 1 only inputs 1–3, exactly (no term of a value outside the window is formed and
//! cancelled). So a block whose other outputs are not wanted may read unset inputs there: the
//! cascade's plans compute only the fused positions their scores read. Rounding differs from
//! the direct sum by a few ulps of the inputs' magnitude (the test bounds it on real weights).

use crate::learned::host_net::matmul;

/// Floats of one channel group in the transforms: a 256-bit vector.
const LANES: usize = 8;

/// Outputs per block side (m of F(m×m, 3×3)).
pub const BLOCK: usize = 4;

/// Side of a block's input window (m + 2) and its transformed positions (α²).
const WINDOW: usize = BLOCK + 2;
const POINTS: usize = WINDOW * WINDOW;

/// Output blocks per GEMM call (T). Measured on the 2-core VM, the shipped head on a 128² tile,
/// 4 interleaved rounds: T = 32, 64 and 128 were 1.6–1.8× faster than im2col alike (the VM's
/// noise is larger than their differences) and T = 16 less; 32 keeps a call's 36·T·C_out
/// products (576 KB for 128 output channels) nearest to a core's L2.
pub const BLOCKS_PER_CALL: usize = 32;

/// A 3×3 convolution's kernel transformed for F(4×4, 3×3).
#[derive(Clone, Debug)]
pub struct Winograd3x3 {
    cin: usize,
    cout: usize,
    /// `G g Gᵀ` per transformed position ξ = 6·i + j, as GEMM operands.  // [36, C_in, C_out]
    kernel: Vec<f32>,
}

/// Reusable buffers of [`Winograd3x3::conv_blocks`].
#[derive(Default)]
pub struct WinogradScratch {
    inputs: Vec<f32>,   // transformed input windows          [36, T, C_in]
    products: Vec<f32>, // their products with the kernel     [36, T, C_out]
}

/// G of F(4, 3), the kernel transform (6 × 3).
const G: [[f64; 3]; WINDOW] = [
    [1.0 / 4.0, 0.0, 0.0],
    [-1.0 / 6.0, -1.0 / 6.0, -1.0 / 6.0],
    [-1.0 / 6.0, 1.0 / 6.0, -1.0 / 6.0],
    [1.0 / 24.0, 1.0 / 12.0, 1.0 / 6.0],
    [1.0 / 24.0, -1.0 / 12.0, 1.0 / 6.0],
    [0.0, 0.0, 1.0],
];

impl Winograd3x3 {
    /// From a 3×3 convolution's GEMM layout `[9·cin, cout]`, rows in (ky, kx, c) order.
    /// None when the channel counts are not multiples of the vector width (the transforms
    /// are written for whole vectors; the caller keeps im2col then).
    pub fn new(weight: &[f32], cin: usize, cout: usize) -> Option<Self> {
        if !cin.is_multiple_of(LANES) || !cout.is_multiple_of(LANES) || weight.len() != 9 * cin * cout {
            return None;
        }
        let mut kernel = vec![0f32; POINTS * cin * cout];
        for c in 0..cin {
            for o in 0..cout {
                let g = |ky: usize, kx: usize| weight[((ky * 3 + kx) * cin + c) * cout + o] as f64;
                for (i, gi) in G.iter().enumerate() {
                    for (j, gj) in G.iter().enumerate() {
                        let mut v = 0.0;
                        for (ky, a) in gi.iter().enumerate() {
                            for (kx, b) in gj.iter().enumerate() {
                                v += a * b * g(ky, kx);
                            }
                        }
                        kernel[((i * WINDOW + j) * cin + c) * cout + o] = v as f32;
                    }
                }
            }
        }
        Some(Winograd3x3 { cin, cout, kernel })
    }

    /// The convolution (no bias) of the channels-last map `input` `[·, iw, C_in]` at the 4×4
    /// output blocks whose top-left outputs are `blocks` (output coordinates (x, y); the block
    /// reads input rows y..y + 6, columns x..x + 6) → `out` `[16·blocks, C_out]`, block by
    /// block, each block's outputs row-major ((x, y), (x + 1, y), …, (x + 3, y + 3)).
    pub fn conv_blocks(
        &self,
        input: &[f32],
        iw: usize,
        blocks: &[(u32, u32)],
        out: &mut [f32],
        s: &mut WinogradScratch,
    ) {
        let (cin, cout) = (self.cin, self.cout);
        let outputs = BLOCK * BLOCK;
        debug_assert_eq!(out.len(), outputs * blocks.len() * cout);
        for (chunk, out) in blocks
            .chunks(BLOCKS_PER_CALL)
            .zip(out.chunks_mut(outputs * BLOCKS_PER_CALL * cout))
        {
            let t = chunk.len();
            // Each transformed position's matrix one cache line past a multiple of its size:
            // at T·C floats apart (a multiple of 4 KB) a block's 36 values would share one L1 set.
            let (pin, pout) = (padded(t * cin), padded(t * cout));
            s.inputs.resize(POINTS * pin, 0.0);
            s.products.resize(POINTS * pout, 0.0);
            transform_inputs_dispatch(input, iw, cin, chunk, pin, &mut s.inputs[..POINTS * pin]); // [36, T, C_in]
            for xi in 0..POINTS {
                matmul(
                    &mut s.products[xi * pout..xi * pout + t * cout],
                    &s.inputs[xi * pin..xi * pin + t * cin],
                    &self.kernel[xi * cin * cout..(xi + 1) * cin * cout],
                    t,
                    cin,
                    cout,
                ); // [T, C_out]
            }
            transform_outputs_dispatch(&s.products[..POINTS * pout], t, cout, pout, out); // [16·T, C_out]
        }
    }

    /// Multiply-adds per output position in the GEMMs (the transforms' adds not counted).
    pub fn macs_per_output(&self) -> f64 {
        (POINTS * self.cin * self.cout) as f64 / (BLOCK * BLOCK) as f64
    }
}

crate::sweep::simd::multiversion!(fn transform_inputs_dispatch / transform_inputs_avx2 = transform_inputs(input: &[f32], iw: usize, cin: usize, blocks: &[(u32, u32)], point: usize, dst: &mut [f32]));
crate::sweep::simd::multiversion!(fn transform_outputs_dispatch / transform_outputs_avx2 = transform_outputs(products: &[f32], t: usize, cout: usize, point: usize, out: &mut [f32]));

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

/// Aᵀ m of six product vectors (F(4, 3)'s output transform).
#[inline(always)]
fn output_1d([m0, m1, m2, m3, m4, m5]: [Lanes; WINDOW]) -> [Lanes; BLOCK] {
    let mut y = [[0f32; LANES]; BLOCK];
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
            let at = (y * iw + x) * cin + c;
            let row = iw * cin;
            let u = [
                input_1d(column(input, at, row)),
                input_1d(column(input, at + cin, row)),
                input_1d(column(input, at + 2 * cin, row)),
                input_1d(column(input, at + 3 * cin, row)),
                input_1d(column(input, at + 4 * cin, row)),
                input_1d(column(input, at + 5 * cin, row)),
            ];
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

/// `Aᵀ m A` of each block's 36 products (`[36, T, C_out]`, the matrices `point` floats apart)
/// → its 4×4 outputs in `out` `[16·T, C_out]` (built as [`transform_inputs`]).
#[inline(always)]
#[allow(clippy::needless_range_loop)] // a indexes the inner arrays of r: a transpose
fn transform_outputs(products: &[f32], t: usize, cout: usize, point: usize, out: &mut [f32]) {
    for b in 0..t {
        for o in (0..cout).step_by(LANES) {
            // Rows first: r[j] = Aᵀ (column j of m), then each output row.
            let at = b * cout + o;
            let row = WINDOW * point;
            let r = [
                output_1d(column(products, at, row)),
                output_1d(column(products, at + point, row)),
                output_1d(column(products, at + 2 * point, row)),
                output_1d(column(products, at + 3 * point, row)),
                output_1d(column(products, at + 4 * point, row)),
                output_1d(column(products, at + 5 * point, row)),
            ];
            for a in 0..BLOCK {
                let y = output_1d([r[0][a], r[1][a], r[2][a], r[3][a], r[4][a], r[5][a]]);
                for (bx, y) in y.iter().enumerate() {
                    let at = (BLOCK * BLOCK * b + BLOCK * a + bx) * cout + o;
                    out[at..at + LANES].copy_from_slice(y);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The blocks' outputs equal the direct 3×3 convolution (a sum in f64) to float rounding,
    /// on random weights and inputs of tanh-like magnitude.
    #[test]
    fn winograd_equals_direct_convolution() {
        let (cin, cout, iw, ih) = (16, 24, 10, 8);
        let mut seed = 12345u64;
        let mut rand = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 33) as f32 / (1u64 << 31) as f32) * 2.0 - 1.0
        };
        let weight: Vec<f32> = (0..9 * cin * cout).map(|_| rand() * 0.2).collect();
        let input: Vec<f32> = (0..iw * ih * cin).map(|_| rand()).collect();
        let direct = |x: usize, y: usize, o: usize| -> f64 {
            let mut s = 0f64;
            for ky in 0..3 {
                for kx in 0..3 {
                    for c in 0..cin {
                        s += weight[((ky * 3 + kx) * cin + c) * cout + o] as f64
                            * input[((y + ky) * iw + x + kx) * cin + c] as f64;
                    }
                }
            }
            s
        };
        let wino = Winograd3x3::new(&weight, cin, cout).unwrap();
        let blocks: Vec<(u32, u32)> = [(0, 0), (4, 0), (2, 1), (0, 1)].to_vec();
        let mut out = vec![0f32; 16 * blocks.len() * cout];
        let mut s = WinogradScratch::default();
        wino.conv_blocks(&input, iw, &blocks, &mut out, &mut s);
        for (b, &(x, y)) in blocks.iter().enumerate() {
            for q in 0..16 {
                let (dx, dy) = (q % 4, q / 4);
                for o in 0..cout {
                    let (got, want) = (
                        out[(16 * b + q) * cout + o],
                        direct(x as usize + dx, y as usize + dy, o),
                    );
                    assert!(
                        (got as f64 - want).abs() < 1e-5,
                        "block ({x}, {y}) output {q} channel {o}: {got} vs {want}"
                    );
                }
            }
        }
        assert!(Winograd3x3::new(&weight[..9 * 12 * cout], 12, cout).is_none());
    }
}
