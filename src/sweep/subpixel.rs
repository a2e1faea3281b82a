//! Sub-plane refinement: fit a parabola through the costs of the winning plane and its two
//! neighbours. Planes are uniform in inverse depth, so the fractional plane index it returns is
//! an inverse-depth interpolation (`DepthPlanes::depth_at`).

/// Offset in (−0.5, 0.5) of the parabola's minimum through (−1, before), (0, best), (1, after),
/// or 0 when the neighbours do not bracket a minimum (non-finite, or not convex).
#[inline]
pub fn parabola_offset(before: f32, best: f32, after: f32) -> f32 {
    parabola_offset_f64(before as f64, best as f64, after as f64) as f32
}

/// [`parabola_offset`] on f64 values, for errors that are f64 means (`source_scale`'s fits).
#[inline]
pub fn parabola_offset_f64(a: f64, b: f64, c: f64) -> f64 {
    let curvature = a - 2.0 * b + c;
    if !(a.is_finite() && b.is_finite() && c.is_finite()) || curvature <= 0.0 {
        return 0.0;
    }
    (0.5 * (a - c) / curvature).clamp(-0.5, 0.5)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_on_a_sampled_parabola() {
        for &(vertex, k, c0) in &[
            (0.3f64, 2.0f64, 0.1f64),
            (-0.45, 0.7, 1.2),
            (0.0, 5.0, 0.0),
            (0.49, 1.0, -0.3),
        ] {
            let f = |x: f64| (k * (x - vertex) * (x - vertex) + c0) as f32;
            let o = parabola_offset(f(-1.0), f(0.0), f(1.0)) as f64;
            assert!((o - vertex).abs() < 1e-5, "vertex {vertex}: got {o}");
        }
    }

    #[test]
    fn degenerate_neighbourhoods_give_zero() {
        assert_eq!(parabola_offset(f32::INFINITY, 0.1, 0.5), 0.0);
        assert_eq!(parabola_offset(0.2, 0.2, 0.2), 0.0);
        assert_eq!(parabola_offset(0.1, 0.5, 0.1), 0.0); // a maximum, not a minimum
    }
}
