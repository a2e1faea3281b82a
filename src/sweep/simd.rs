//! Runtime CPU-feature dispatch for the hot loops. The build targets baseline x86-64 (SSE2) so
//! one binary runs everywhere; the costs compile a second copy of their inner loops with AVX2
//! and FMA (4-wide f64 running sums) and pick it when the CPU has them.

/// Whether the AVX2 + FMA copies may run on this CPU (checked once).
#[inline]
pub fn has_avx2_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        static DETECTED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
        *DETECTED.get_or_init(|| std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma"))
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Defines `$fast`, an AVX2+FMA copy of the `#[inline(always)]` function `$generic`, and
/// `$dispatch`, which calls the fast copy when the CPU allows and the generic one otherwise.
macro_rules! multiversion {
    ($vis:vis fn $dispatch:ident / $fast:ident = $generic:ident ( $($arg:ident : $ty:ty),* $(,)? )) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2,fma")]
        fn $fast($($arg: $ty),*) {
            $generic($($arg),*)
        }

        $vis fn $dispatch($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            if $crate::sweep::simd::has_avx2_fma() {
                // SAFETY: the CPU has AVX2 and FMA (checked at run time just above).
                return unsafe { $fast($($arg),*) };
            }
            $generic($($arg),*)
        }
    };
}
pub(crate) use multiversion;
