//! Colour maps for visualisations: `jet` (the paper's error figures: dark blue → dark red)
//! and `turbo` (depth maps; perceptually smoother than jet).

/// Jet, t ∈ [0, 1]: dark blue (0, 0, 0.5) → blue → cyan → yellow → red → dark red (0.5, 0, 0).
pub fn jet(t: f32) -> [u8; 3] {
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 1.0 };
    let ramp = |x: f32| (1.5 - (4.0 * t - x).abs()).clamp(0.0, 1.0);
    [ramp(3.0), ramp(2.0), ramp(1.0)].map(|v| (v * 255.0).round() as u8)
}

/// Google's Turbo colour map (Mikhailov 2019, polynomial approximation), t ∈ [0, 1]:
/// dark blue → cyan → green → yellow → red → dark red.
pub fn turbo(t: f32) -> [u8; 3] {
    let x = if t.is_finite() { t.clamp(0.0, 1.0) as f64 } else { 1.0 };
    let poly = |c: [f64; 6]| c[0] + x * (c[1] + x * (c[2] + x * (c[3] + x * (c[4] + x * c[5]))));
    let r = poly([
        0.13572138,
        4.61539260,
        -42.66032258,
        132.13108234,
        -152.94239396,
        59.28637943,
    ]);
    let g = poly([0.09140261, 2.19418839, 4.84296658, -14.18503333, 4.27729857, 2.82956604]);
    let b = poly([
        0.10667330,
        12.64194608,
        -60.58204836,
        110.36276771,
        -89.90310912,
        27.34824973,
    ]);
    [r, g, b].map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jet_ends_are_dark_blue_and_dark_red() {
        assert_eq!(jet(0.0), [0, 0, 128]);
        assert_eq!(jet(1.0), [128, 0, 0]);
        let mid = jet(0.5);
        assert!(mid[1] == 255 && mid[0] > 100 && mid[2] > 100, "{mid:?}");
        let (a, b) = (turbo(0.1), turbo(1.0));
        assert!(a[2] > a[0] && b[0] > b[2], "{a:?} {b:?}");
    }
}
