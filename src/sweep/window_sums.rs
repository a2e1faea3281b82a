//! Box sums of N per-pixel channels over a S×S window clipped to the image, from
//! running sums: a vertical running sum per column over a ring buffer of channel rows, then a
//! horizontal running sum along each row. The work per pixel is O(N) whatever the window size,
//! and only S+1 rows of channels are ever held, so a whole-image cost never materialises
//! its per-pixel products.
//!
//! Window convention (shared with the learned patches, `learned::data`): the window of pixel x
//! covers x − S/2 ..= x − S/2 + S − 1, i.e. centred for odd S and with the pixel right-below
//! the centre for even S (32×32: x − 16 ..= x + 15).
//!
//! Channels are stored in f32 (what the producer computes) and accumulated in f64: a value
//! that enters a running sum leaves it exactly as it entered, so the sums do not drift along
//! a 1390-pixel row and the variance terms of ZNCC keep their precision.

/// Reusable buffers for one image size and window radius.
pub struct WindowSums<const N: usize> {
    width: usize,
    height: usize,
    /// Window pixels before (S/2) and after (S − 1 − S/2) the centre pixel.
    before: usize,
    after: usize,
    /// Channel rows, row y at slot y mod (S+1).  // [S+1, W, N]
    ring: Vec<[f32; N]>,
    /// Per-column sums over the current window rows.  // [W, N]
    column: Vec<[f64; N]>,
    /// Window sums of the current output row.  // [W, N]
    row: Vec<[f64; N]>,
}

impl<const N: usize> WindowSums<N> {
    /// Window side `size` ≥ 1.
    pub fn new(width: usize, height: usize, size: usize) -> Self {
        let size = size.max(1);
        let (before, after) = (size / 2, size - 1 - size / 2);
        let slots = size + 1;
        WindowSums {
            width,
            height,
            before,
            after,
            ring: vec![[0.0; N]; slots.min(height.max(1) + 1) * width],
            column: vec![[0.0; N]; width],
            row: vec![[0.0; N]; width],
        }
    }

    pub fn width(&self) -> usize {
        self.width
    }

    /// Number of window columns inside the image for output column `x`.
    #[inline]
    pub fn window_cols(&self, x: usize) -> usize {
        window_extent(x, self.before, self.after, self.width)
    }

    /// Streams the image once: `kernel.fill(y, row)` writes the N channels of image row y (each
    /// row is requested exactly once, top to bottom); `kernel.emit(y, sums, rows)` receives the
    /// window sums of output row y (`sums[x]`, the window clipped to the image) and the number
    /// of window rows inside the image (multiply by [`Self::window_cols`] for the pixel count).
    #[inline(always)]
    pub fn run<K: RowKernel<N>>(&mut self, kernel: &mut K) {
        let (w, h, rb, ra) = (self.width, self.height, self.before, self.after);
        if w == 0 || h == 0 {
            return;
        }
        let slots = self.ring.len() / w;
        for c in self.column.iter_mut() {
            *c = [0.0; N];
        }
        // Prime the window of row 0: rows 0..=after.
        for y in 0..=ra.min(h - 1) {
            let slot = &mut self.ring[(y % slots) * w..(y % slots + 1) * w];
            kernel.fill(y, slot);
            add_row(&mut self.column, slot);
        }
        for y in 0..h {
            if y > 0 {
                let add = y + ra;
                if add < h {
                    let slot = &mut self.ring[(add % slots) * w..(add % slots + 1) * w];
                    kernel.fill(add, slot);
                    add_row(&mut self.column, slot);
                }
                if y > rb {
                    let sub = y - rb - 1;
                    let slot = &self.ring[(sub % slots) * w..(sub % slots + 1) * w];
                    sub_row(&mut self.column, slot);
                }
            }
            horizontal_sums(&self.column, &mut self.row, rb, ra);
            let rows = window_extent(y, rb, ra, h);
            kernel.emit(y, &self.row, rows);
        }
    }
}

/// The two ends of a [`WindowSums::run`]: what goes into the sums and what comes out of them.
/// (A trait rather than closures so that `#[inline(always)]` carries the kernel into the
/// AVX2 copies of [`super::simd`].)
pub trait RowKernel<const N: usize> {
    /// Writes the channels of image row `y`.
    fn fill(&mut self, y: usize, row: &mut [[f32; N]]);
    /// Receives the window sums of output row `y` and the number of window rows in the image.
    fn emit(&mut self, y: usize, sums: &[[f64; N]], rows: usize);
}

/// Size of [i − before, i + after] ∩ [0, n).
#[inline]
pub fn window_extent(i: usize, before: usize, after: usize, n: usize) -> usize {
    (i + after).min(n - 1) + 1 - i.saturating_sub(before)
}

#[inline(always)]
fn add_row<const N: usize>(column: &mut [[f64; N]], row: &[[f32; N]]) {
    for (c, v) in column.iter_mut().zip(row) {
        for k in 0..N {
            c[k] += v[k] as f64;
        }
    }
}

#[inline(always)]
fn sub_row<const N: usize>(column: &mut [[f64; N]], row: &[[f32; N]]) {
    for (c, v) in column.iter_mut().zip(row) {
        for k in 0..N {
            c[k] -= v[k] as f64;
        }
    }
}

/// out[x] = Σ column[x'] over x' ∈ [x − rb, x + ra] ∩ [0, W).
#[inline(always)]
fn horizontal_sums<const N: usize>(column: &[[f64; N]], out: &mut [[f64; N]], rb: usize, ra: usize) {
    let w = column.len();
    let mut acc = [0.0f64; N];
    for c in &column[..=ra.min(w - 1)] {
        for k in 0..N {
            acc[k] += c[k];
        }
    }
    out[0] = acc;
    // Interior columns (x − rb − 1 ≥ 0 and x + ra < W) without branches; one dependent add
    // per channel and pixel.
    let lo = rb + 1;
    let hi = w.saturating_sub(ra);
    let mut x = 1;
    while x < w {
        if x >= lo && x < hi {
            for ((o, add), sub) in out[x..hi].iter_mut().zip(&column[x + ra..]).zip(&column[x - rb - 1..]) {
                for k in 0..N {
                    acc[k] += add[k] - sub[k];
                }
                *o = acc;
            }
            x = hi;
            continue;
        }
        if x + ra < w {
            let c = &column[x + ra];
            for k in 0..N {
                acc[k] += c[k];
            }
        }
        if x > rb {
            let c = &column[x - rb - 1];
            for k in 0..N {
                acc[k] -= c[k];
            }
        }
        out[x] = acc;
        x += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn running_sums_equal_brute_force_on_clipped_windows() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for &(w, h, size) in &[
            (17usize, 11usize, 5usize),
            (5, 9, 9),
            (8, 3, 13),
            (1, 1, 1),
            (6, 7, 1),
            (19, 12, 4),
            (9, 8, 32),
        ] {
            let (rb, ra) = (size / 2, size - 1 - size / 2);
            let img: Vec<f32> = (0..w * h).map(|_| rng.random_range(0.0..255.0)).collect();
            let mut sums = WindowSums::<2>::new(w, h, size);
            let mut seen = vec![0usize; h];
            let mut got = vec![[0.0f64; 2]; w * h];
            let mut counts = vec![0usize; w * h];
            let cols: Vec<usize> = (0..w).map(|x| sums.window_cols(x)).collect();
            struct Probe<'a> {
                img: &'a [f32],
                w: usize,
                seen: &'a mut [usize],
                got: &'a mut [[f64; 2]],
                counts: &'a mut [usize],
                cols: &'a [usize],
            }
            #[allow(clippy::needless_range_loop)]
            impl RowKernel<2> for Probe<'_> {
                fn fill(&mut self, y: usize, row: &mut [[f32; 2]]) {
                    self.seen[y] += 1;
                    for x in 0..self.w {
                        row[x] = [self.img[y * self.w + x], 1.0];
                    }
                }
                fn emit(&mut self, y: usize, s: &[[f64; 2]], rows: usize) {
                    for x in 0..self.w {
                        self.got[y * self.w + x] = s[x];
                        self.counts[y * self.w + x] = rows * self.cols[x];
                    }
                }
            }
            sums.run(&mut Probe {
                img: &img,
                w,
                seen: &mut seen,
                got: &mut got,
                counts: &mut counts,
                cols: &cols,
            });
            assert!(seen.iter().all(|&n| n == 1), "each row filled once: {seen:?}");
            for y in 0..h {
                for x in 0..w {
                    let (mut s, mut n) = (0.0f64, 0usize);
                    for yy in y.saturating_sub(rb)..=(y + ra).min(h - 1) {
                        for xx in x.saturating_sub(rb)..=(x + ra).min(w - 1) {
                            s += img[yy * w + xx] as f64;
                            n += 1;
                        }
                    }
                    let g = got[y * w + x];
                    assert!((g[0] - s).abs() < 1e-6, "{w}×{h} S={size} ({x},{y}): {} vs {s}", g[0]);
                    assert_eq!(g[1] as usize, n);
                    assert_eq!(counts[y * w + x], n);
                }
            }
        }
    }
}
