//! Seed derivation: every random choice of a synthetic scene comes from a stream derived from
//! (config seed, scan number, purpose), so scans are independent of each other, of the thread
//! count and of the order in which views are rendered.

/// SplitMix64 finaliser: a bijective 64-bit mix with good avalanche.
#[inline]
pub fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of stream `stream` under `parent`.
pub fn derive(parent: u64, stream: u64) -> u64 {
    splitmix64(parent ^ splitmix64(stream.wrapping_add(0x5851_F42D_4C95_7F2D)))
}

/// A deterministic uniform value in [0, 1) for an integer lattice point, for procedural noise.
#[inline]
pub fn lattice_unit(i: i64, j: i64, k: i64, seed: u64) -> f64 {
    let h = splitmix64(
        (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
            ^ (k as u64).wrapping_mul(0x1656_67B1_9E37_79F9)
            ^ seed,
    );
    (h >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}
