//! Upper bounds on sizes that come from the user (configs, options, model files), checked before
//! any work starts: a value past one of them is a typo or a misunderstanding, and taken at face
//! value it would abort on an allocation, spawn threads without end or run for days. Each limit
//! sits far above what a real run uses (stated beside it), and every message names the option
//! or key and its limit.

/// Depth planes of a sweep (`mpsim infer --planes`, `[data] planes`). The paper sweeps 256;
/// Middlebury's full-size disparities span < 300 pixels, so 8192 planes are > 25 per pixel.
pub const MAX_PLANES: usize = 8192;

/// Worker threads (`--threads`): rayon starts them all up front, and the sweep keeps a cost
/// slice per thread, so an absurd count means memory and start-up time without any speed-up.
pub const MAX_THREADS: usize = 1024;

/// Widths of the branch convolutions (`[model] channels1`, `channels2`; paper: 32, 64).
pub const MAX_BRANCH_CHANNELS: usize = 4096;

/// Width of the hidden head layers (`[model] head_channels`; paper: 2048). The second head
/// layer is a head_channels² matrix: 16384² floats are already 1 GiB.
pub const MAX_HEAD_CHANNELS: usize = 16384;

/// Kernel sides of the branch and the first head convolution (paper: 5 and 5).
pub const MAX_KERNEL: usize = 63;

/// Side of the input's local contrast normalisation (`[model] normalization_window`).
pub const MAX_NORMALIZATION_WINDOW: usize = 63;

/// Trainable parameters of the whole network (paper: ~5.9 M).
pub const MAX_PARAMETERS: u64 = 1 << 30;

/// Tuples per training batch (`[train] batch_size`; paper: 1024).
pub const MAX_BATCH: usize = 1 << 20;

/// Views of a synthetic scan (`[cameras] views`; DTU: 49).
pub const MAX_SYNTH_VIEWS: usize = 1000;

/// Memory the machine has (`MemTotal` of /proc/meminfo), when it can be read.
pub fn total_memory_bytes() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kib.checked_mul(1024)
}

/// `bytes` as a short human-readable size ("3.2 GiB").
pub fn format_bytes(bytes: f64) -> String {
    const UNITS: [&str; 6] = ["B", "KiB", "MiB", "GiB", "TiB", "PiB"];
    let mut v = bytes;
    let mut unit = 0;
    while v >= 1024.0 && unit + 1 < UNITS.len() {
        v /= 1024.0;
        unit += 1;
    }
    if unit + 1 == UNITS.len() && v >= 1024.0 {
        return format!("{bytes:.1e} B");
    }
    format!("{v:.1} {}", UNITS[unit])
}

/// A number for a message: plain for ordinary magnitudes, in exponent form otherwise, so a value
/// like 1e300 or 6e-298 prints as a few characters rather than hundreds of digits.
pub fn format_number(v: f64) -> String {
    let a = v.abs();
    if v == 0.0 || !v.is_finite() || (1e-4..1e9).contains(&a) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_and_sizes_stay_short() {
        assert_eq!(format_number(1e300), "1e300");
        assert_eq!(format_number(-6.25e-298), "-6.25e-298");
        assert_eq!(format_number(1315.25), "1315.25");
        assert_eq!(format_number(f64::NAN), "NaN");
        assert_eq!(format_bytes(3.5 * 1024.0 * 1024.0 * 1024.0), "3.5 GiB");
        assert_eq!(format_bytes(512.0), "512.0 B");
        assert!(format_bytes(1e30).len() < 12, "{}", format_bytes(1e30));
    }
}
