//! Procedural solid textures: the albedo is a function of the 3-D surface point, so it is
//! the same from every view (only shading and exposure differ), and it is band-limited by
//! the pixel footprint so that fine patterns fade to their mean instead of aliasing.

use super::seed::lattice_unit;
use nalgebra::{Point3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

/// Pattern families. `Plain` is the textureless hard case.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Pattern {
    /// Fractal value noise (fBm), like stone, paper, fabric.
    Noise,
    /// 3-D checkerboard.
    Checker,
    /// Parallel stripes (texture along one direction only: ambiguous along the other).
    Stripes,
    /// Uniform colour, no texture at all.
    Plain,
}

#[derive(Clone, Debug)]
pub struct Texture {
    pub pattern: Pattern,
    /// Period of the coarsest pattern component (mm).
    pub wavelength: f64,
    /// Albedo (linear RGB, 0–1) where the pattern is 1 and where it is 0.
    pub light: [f64; 3],
    pub dark: [f64; 3],
    /// Orientation and offset of the pattern in the world.
    pub frame: Rotation3<f64>,
    pub offset: Vector3<f64>,
    pub seed: u64,
}

/// fBm octaves at most (each half the wavelength of the previous).
const OCTAVES: usize = 6;

impl Texture {
    /// Albedo at `p` seen through a pixel footprint of `footprint` mm.
    #[inline]
    pub fn albedo(&self, p: &Point3<f64>, footprint: f64) -> [f64; 3] {
        let s = self.value(p, footprint);
        [0, 1, 2].map(|c| self.dark[c] + (self.light[c] - self.dark[c]) * s)
    }

    /// Pattern value in [0, 1].
    pub fn value(&self, p: &Point3<f64>, footprint: f64) -> f64 {
        let q = self.frame * p.coords + self.offset;
        let fp = footprint.max(1e-6);
        match self.pattern {
            Pattern::Plain => 1.0,
            Pattern::Stripes => 0.5 + 0.5 * filtered_square(q.x, self.wavelength, fp),
            Pattern::Checker => {
                let v = filtered_square(q.x, self.wavelength, fp)
                    * filtered_square(q.y, self.wavelength, fp)
                    * filtered_square(q.z, self.wavelength, fp);
                0.5 + 0.5 * v
            }
            Pattern::Noise => {
                let (mut sum, mut norm, mut weight, mut lambda) = (0.0, 0.0, 1.0, self.wavelength);
                for octave in 0..OCTAVES {
                    // Fade an octave out between 4 and 2 footprints per period (Nyquist).
                    let keep = (lambda / fp * 0.5 - 1.0).clamp(0.0, 1.0);
                    if keep > 0.0 {
                        let n = value_noise(&(q / lambda), self.seed.wrapping_add(octave as u64));
                        sum += weight * (keep * n + (1.0 - keep) * 0.5);
                    } else {
                        sum += weight * 0.5;
                    }
                    norm += weight;
                    weight *= 0.6;
                    lambda *= 0.5;
                }
                // fBm clusters around 0.5: stretch it so that the contrast setting means
                // roughly the full light–dark swing.
                let v = sum / norm - 0.5;
                0.5 + 0.5 * (5.0 * v).tanh()
            }
        }
    }
}

/// Square wave of period `lambda` (±1) averaged over a box of width `w` centred at `x`: the
/// exact box-filtered value, from the wave's integral (a triangle wave).
#[inline]
fn filtered_square(x: f64, lambda: f64, w: f64) -> f64 {
    let integral = |x: f64| {
        let f = (x / lambda).rem_euclid(1.0);
        lambda * if f < 0.5 { f } else { 1.0 - f }
    };
    if w < 1e-9 * lambda {
        return if (x / lambda).rem_euclid(1.0) < 0.5 { 1.0 } else { -1.0 };
    }
    (integral(x + 0.5 * w) - integral(x - 0.5 * w)) / w
}

/// Trilinear value noise on the unit lattice with quintic fade, in [0, 1].
#[inline]
fn value_noise(q: &Vector3<f64>, seed: u64) -> f64 {
    let (fx, fy, fz) = (q.x.floor(), q.y.floor(), q.z.floor());
    let (i, j, k) = (fx as i64, fy as i64, fz as i64);
    let fade = |t: f64| t * t * t * (t * (t * 6.0 - 15.0) + 10.0);
    let (u, v, w) = (fade(q.x - fx), fade(q.y - fy), fade(q.z - fz));
    let c = |a: i64, b: i64, d: i64| lattice_unit(i + a, j + b, k + d, seed);
    let lerp = |a: f64, b: f64, t: f64| a + (b - a) * t;
    let x00 = lerp(c(0, 0, 0), c(1, 0, 0), u);
    let x10 = lerp(c(0, 1, 0), c(1, 1, 0), u);
    let x01 = lerp(c(0, 0, 1), c(1, 0, 1), u);
    let x11 = lerp(c(0, 1, 1), c(1, 1, 1), u);
    lerp(lerp(x00, x10, v), lerp(x01, x11, v), w)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn texture(pattern: Pattern) -> Texture {
        Texture {
            pattern,
            wavelength: 4.0,
            light: [0.9, 0.8, 0.7],
            dark: [0.1, 0.1, 0.1],
            frame: Rotation3::identity(),
            offset: Vector3::zeros(),
            seed: 7,
        }
    }

    #[test]
    fn box_filtered_square_wave_is_exact() {
        assert_eq!(filtered_square(1.0, 4.0, 0.0), 1.0);
        assert_eq!(filtered_square(3.0, 4.0, 0.0), -1.0);
        // A box of width 1 centred on the edge at x = 2 straddles it half and half.
        assert!(filtered_square(2.0, 4.0, 1.0).abs() < 1e-12);
        // A box of width 1 centred at 1.25 lies fully in the +1 half.
        assert!((filtered_square(1.25, 4.0, 1.0) - 1.0).abs() < 1e-12);
        // A box as wide as the period averages to zero.
        assert!(filtered_square(0.7, 4.0, 4.0).abs() < 1e-12);
    }

    #[test]
    fn fine_patterns_fade_to_their_mean_under_a_large_footprint() {
        for pattern in [Pattern::Noise, Pattern::Checker, Pattern::Stripes] {
            let t = texture(pattern);
            let (mut lo, mut hi) = (1.0f64, 0.0f64);
            for i in 0..200 {
                let p = Point3::new(i as f64 * 0.37, i as f64 * 0.11, 0.3);
                let sharp = t.value(&p, 0.05);
                lo = lo.min(sharp);
                hi = hi.max(sharp);
                let blurred = t.value(&p, 40.0);
                assert!((blurred - 0.5).abs() < 0.1, "{pattern:?}: {blurred}");
            }
            assert!(hi - lo > 0.5, "{pattern:?} lacks contrast: {lo}..{hi}");
        }
        assert_eq!(texture(Pattern::Plain).albedo(&Point3::origin(), 1.0), [0.9, 0.8, 0.7]);
    }
}
