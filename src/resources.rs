//! What one depth map will cost, from its sizes alone, before any work starts: the peak memory
//! ([`estimate_memory`], refused by [`MemoryEstimate::check`] when it exceeds the machine's) and
//! the sweep's duration ([`estimate_time`], printed for long jobs). Pure functions of
//! [`JobSizes`] — image sizes, views, planes, threads, the cost's shape — so they are unit-tested
//! on the arithmetic; [`crate::depth_job`] fills the sizes from a job and calls them.
//!
//! # Memory
//!
//! The estimate follows what the code allocates (bytes per reference pixel unless stated):
//! - the views at the chosen scale: grey f32 + RGB + GT depth = 11 per view (`--scale`,
//!   `--views`); while `--scale` ≠ 1 resamples them, the full-size views twice as well
//!   (`Scene::scaled` clones the scene);
//! - the streaming winner-take-all (48) and the result maps (20); with
//!   `--textured-scene-filter` a second winner, its maps and a second chunk of cost slices;
//! - the cost slices of one chunk of planes: 4 × planes per chunk (one plane per thread for the
//!   pairwise costs, `--planes-per-call` for the learned one);
//! - per worker thread (`--threads`): SAD/ZNCC a pair slice and the consensus (4 + 6, or
//!   4 + 4K for bestk:K) plus the window sums' ring ((window + 1) rows); SIFT the warped image,
//!   its 8 orientation-bin images and their validity integral (40); the learned engine one
//!   tile's buffers (input, layer-1 activations, branch features, fused features, pre-pooling
//!   map: tile² × (1 + c1 + c2 + C_f [+ c1]) floats) and its GEMM blocks (~1 MiB + the head's);
//! - the cost's per-depth-map state: ZNCC's reference window statistics (12); SIFT's reference
//!   descriptors (128 floats + a flag = 513, `src/sweep/sift.rs`); the learned engine's
//!   normalised views (4 per view), the reference branch per tile (c2 floats per feature
//!   position, tile overlap included), one call's tile scores (4 × planes per call × groups per
//!   score) and, with `--prune K`, the cascade's candidate lists (8K) and its per-anchor plane
//!   bits (planes / 8 per anchor);
//! - the outputs (the point cloud, up to 54 with its growth slack, and the PNGs);
//! - the process itself (the binary, allocator and thread stacks: [`BASE_BYTES`]) and the model's
//!   weights (three copies while the host engine lays them out).
//!
//! `reconstruct`'s fusion has its own estimate ([`estimate_fusion_memory`]): the loaded scene,
//! every depth map read back (16 per pixel) and the fused cloud (at most one point per
//! 1 + `--min-views` pixels, 55 bytes each). Measured: `mpsim reconstruct --fuse-only` of the
//! 49 SAD depth maps of a 320×256 synthetic scan (`mpsim synth --config
//! configs/synth_train.toml --first-scan 101 --scenes 1 --seed 8101`, then `reconstruct --refs
//! all --similarity sad --planes 64 --window 9`): estimate 189 MiB, peak RSS 217 MiB (0.87×;
//! 414 198 points, the bound allows 1.34 M).
//!
//! Phases that do not overlap (loading, scaling, sweeping, writing) count as a maximum, the
//! parts of one phase as a sum. Against the peak RSS of `/usr/bin/time -v mpsim infer …` on this
//! 2-core machine (2 threads unless stated; the test `estimates_are_within_2x_of_measured_peaks`
//! below holds these numbers) the estimate is 0.84–1.43× the real peak:
//!
//! | `mpsim infer` (Art = `--scene ../shared/data/middlebury2005/Art --ref 1`, sample = `--scene data/sample/Art-third --ref 1`) | estimate | peak RSS | ratio |
//! |---|---|---|---|
//! | Art `--similarity zncc` (1390×1110, 32×32, 256 planes) | 239 MB | 258 MB | 0.92 |
//! | Art `--similarity sad --window 7` | 219 MB | 261 MB | 0.84 |
//! | Art `--similarity zncc --window 9 --consensus bestk:2 --planes 64` | 244 MB | 274 MB | 0.89 |
//! | Art `--similarity zncc --scale 0.5 --threads 8` | 208 MB | 145 MB | 1.43 |
//! | Art `--similarity sift --window 32 --scale 0.5 --planes 8` | 311 MB | 288 MB | 1.08 |
//! | sample `--similarity zncc --window 9` (463×370) | 41 MB | 40 MB | 1.04 |
//! | sample `--similarity sift --planes 32` (64×64) | 148 MB | 128 MB | 1.15 |
//! | sample `--similarity learned --planes 16` (shipped dense_mv3) | 99 MB | 90 MB | 1.10 |
//! | sample `--similarity learned --planes 64 --prune 4` | 113 MB | 97 MB | 1.16 |
//! | sample `--similarity learned-stereo --planes 8` | 116 MB | 107 MB | 1.08 |
//! | `--scene ../shared/data/dtu --ref 1 --similarity zncc --window 9 --scale 0.25 --planes 32` (10 views of 1600×1200 loaded) | 235 MB | 173 MB | 1.35 |
//!
//! # Time
//!
//! pixel · plane · source evaluations at a conservative per-thread rate ([`rates`]: the lowest
//! measured here with other jobs running, rounded down) × the threads that have a core; the learned cost counts its
//! FLOPs instead (the host engine's exact count: [`learned_sweep_flops`], equal to
//! `LearnedCost::sweep_flops`), and with `--prune K` adds the ZNCC 9×9 pass and scores at most
//! the share 3K / planes of the planes (each pixel's K nominations ±1).

use crate::learned::host_net::{BLOCK_FLOATS, head_block_rows};
use crate::limits::format_bytes;

/// The process before any image: binary, allocator arenas, thread stacks (measured: 21 MB peak
/// RSS for a 46×37 depth map, 7 views loaded).
pub const BASE_BYTES: f64 = 16.0 * 1024.0 * 1024.0;

/// Bytes per pixel of one loaded view: grey f32, RGB, GT depth f32.
pub const VIEW_BYTES_PER_PIXEL: f64 = 4.0 + 3.0 + 4.0;

/// Floats of one im2col block of the host engine.
const HOST_BLOCK_FLOATS: f64 = BLOCK_FLOATS as f64;

/// Conservative throughputs per worker thread: the lowest rates measured on this 2-core machine
/// with a training and builds running beside it, rounded down (`mpsim infer` on Art, 2 threads:
/// SAD 7×7 137 M/s; ZNCC 32×32 77 M/s idle-ish, 31 M/s on 8 threads and 25 M/s for 9×9
/// bestk:2 when loaded; SIFT 2.3 M/s at 64×64 and 1.2 M/s at 32×32 at half size; the learned
/// host engine 36–69 GFLOP/s). Absolute speeds on these machines swing 3× between runs, so an
/// estimate is an order of magnitude with a safety margin, not a prediction.
pub mod rates {
    /// SAD, pixel·plane·source evaluations per second per thread (any window: box sums).
    pub const SAD: f64 = 20e6;
    /// ZNCC, per second per thread (any window).
    pub const ZNCC: f64 = 12e6;
    /// SIFT, per second per thread (the per-plane gradient and bin images cost as much as the
    /// window's filter taps: no clear trend with the window).
    pub const SIFT: f64 = 0.5e6;
    /// FLOPs per second per thread of the learned host engine.
    pub const LEARNED_FLOPS: f64 = 15e9;
}

/// The learned network's sizes ([`crate::learned::model::MultiPatchNetConfig`], flattened).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NetShape {
    pub kernel: usize,
    pub channels1: usize,
    pub channels2: usize,
    pub pool: bool,
    pub head_kernel: usize,
    pub head_channels: usize,
    /// Channels entering the head for the views of this job (c2, 2·c2 or views·c2).
    pub fused_channels: usize,
    /// Trainable parameters.
    pub parameters: u64,
}

impl NetShape {
    fn stride(&self) -> usize {
        if self.pool { 4 } else { 1 }
    }

    fn patch(&self) -> usize {
        let k = self.kernel - 1;
        if self.pool {
            ((self.head_kernel * 2 + k) * 2) + k
        } else {
            self.head_kernel + 2 * k
        }
    }

    /// Score side of a `input`-wide tile (`MultiPatchNetConfig::output_size`).
    fn output_size(&self, input: usize) -> usize {
        let k = self.kernel - 1;
        let pool = if self.pool { 2 } else { 1 };
        let a = input.saturating_sub(k) / pool;
        let b = a.saturating_sub(k) / pool;
        (b + 1).saturating_sub(self.head_kernel)
    }

    /// The balanced split of `g` anchors into tiles of at most `s_max` scores (`TileLayout`).
    fn split(g: usize, s_max: usize) -> Vec<usize> {
        let n = g.div_ceil(s_max.max(1)).max(1);
        (0..n).map(|i| g / n + usize::from(i < g % n)).collect()
    }

    /// Per tile axis: (scores, input side, branch output side) for a `len`-pixel axis.
    fn tiles(&self, len: usize, tile: usize) -> Vec<(usize, usize, usize)> {
        let stride = self.stride();
        let g = (len.max(1) - 1).div_ceil(stride) + 1;
        Self::split(g, self.output_size(tile))
            .into_iter()
            .map(|s| {
                let t = self.patch() + (s.max(1) - 1) * stride;
                (s, t, s + self.head_kernel - 1)
            })
            .collect()
    }

    /// Branch side of layer 1's output that conv 2 reads, for a branch output side `f`.
    fn act1_side(&self, f: usize) -> usize {
        (if self.pool { 2 * f } else { f }) + self.kernel - 1
    }
}

/// How the depth map is scored.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CostShape {
    Sad {
        window: usize,
    },
    Zncc {
        window: usize,
    },
    Sift {
        window: usize,
    },
    /// The learned 2-view descriptor: 128 floats per reference pixel as SIFT keeps, computed
    /// densely by a network of `macs_per_pixel` multiply-adds per pixel.
    Descriptor {
        window: usize,
        macs_per_pixel: u64,
    },
    Learned {
        net: NetShape,
        /// Largest tile side (`--tile`).
        tile: usize,
        planes_per_call: usize,
        /// `learned-stereo`: every (reference, source) pair scored on its own.
        pairs: bool,
        /// `--prune K`.
        prune: Option<usize>,
        /// `--feature-warp S`: each source's branch once per depth map (S² maps), sampled per plane.
        feature_warp: Option<usize>,
        /// Networks whose costs are averaged (`--ensemble-model` members × `--mirror-average`'s
        /// 2 or 4; else 1): each holds its own features and does the whole network's work.
        networks: usize,
    },
}

/// The sizes of one depth map.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JobSizes {
    /// The reference as loaded.
    pub full_width: usize,
    pub full_height: usize,
    /// The reference at the chosen scale (what the sweep runs on).
    pub width: usize,
    pub height: usize,
    /// Views of the loaded scene (all held while the job's views are picked).
    pub loaded_views: usize,
    /// Views of the sweep, reference included.
    pub views: usize,
    pub planes: usize,
    /// Worker threads (`--threads`) and the cores that run them.
    pub threads: usize,
    pub cores: usize,
    /// K of the bestk:K consensus (0: mean).
    pub best_k: usize,
    pub cost: CostShape,
    /// Bytes the caller holds through the whole job (a reconstruction's loaded scene).
    pub resident_bytes: f64,
    /// `--textured-scene-filter` and `--also-filters`: one more winner-take-all over one more
    /// chunk of slices each.
    pub side_winners: usize,
    /// `--sgm`: the whole cost volumes the sweep keeps (one per winner; 0 without SGM), and the
    /// aggregation's buffers beside them.
    pub sgm_volumes: usize,
    /// `--coarse-scale` of a `--coarse-weight` term (None: none): the cost once more on views
    /// resampled by it, its every plane held at once.
    pub coarse_scale: Option<f64>,
}

impl JobSizes {
    pub fn pixels(&self) -> f64 {
        self.width as f64 * self.height as f64
    }

    fn full_pixels(&self) -> f64 {
        self.full_width as f64 * self.full_height as f64
    }

    fn sources(&self) -> usize {
        self.views.saturating_sub(1).max(1)
    }

    /// pixel · plane · source evaluations of the sweep.
    pub fn evaluations(&self) -> f64 {
        self.pixels() * self.planes as f64 * self.sources() as f64
    }
}

/// One term of an estimate: what it is, its bytes, and the options that make it grow.
#[derive(Clone, Debug, PartialEq)]
pub struct Part {
    pub what: &'static str,
    pub bytes: f64,
    pub options: &'static [&'static str],
}

/// The peak memory of a job: the phase that needs most (its parts), and what is always there.
#[derive(Clone, Debug, PartialEq)]
pub struct MemoryEstimate {
    /// "loading", "scaling", "sweep" or "outputs".
    pub phase: &'static str,
    /// The peak phase's parts, largest first (the base and resident bytes included).
    pub parts: Vec<Part>,
}

impl MemoryEstimate {
    pub fn total(&self) -> f64 {
        self.parts.iter().map(|p| p.bytes).sum()
    }

    /// The options of the parts that make up most of the estimate (largest part first, until
    /// 80 % of the total is covered), each named once.
    pub fn drivers(&self) -> Vec<&'static str> {
        let total = self.total();
        let mut out: Vec<&'static str> = Vec::new();
        let mut covered = 0.0;
        for p in &self.parts {
            if covered >= 0.8 * total {
                break;
            }
            covered += p.bytes;
            for o in p.options {
                if !out.contains(o) {
                    out.push(o);
                }
            }
        }
        out
    }

    /// `Err` with a message naming the estimate, its largest parts and their options, the
    /// memory present and what to lower, when the estimate exceeds `memory` bytes (None:
    /// unknown, never refused).
    pub fn check(&self, memory: Option<u64>) -> Result<(), String> {
        let Some(have) = memory else { return Ok(()) };
        let need = self.total();
        if need <= have as f64 {
            return Ok(());
        }
        let parts: Vec<String> = self
            .parts
            .iter()
            .filter(|p| !p.options.is_empty())
            .take(3)
            .map(|p| format!("{} {} ({})", p.what, format_bytes(p.bytes), p.options.join(", ")))
            .collect();
        Err(format!(
            "needs about {} of memory (estimate, {} phase: {}), more than the {} this machine has; lower {}",
            format_bytes(need),
            self.phase,
            parts.join("; "),
            format_bytes(have as f64),
            self.drivers().join(" or ")
        ))
    }
}

/// What every phase holds: the process and, when there is one, the loaded scene.
fn push_resident(parts: &mut Vec<Part>, resident_bytes: f64) {
    parts.push(Part {
        what: "the process",
        bytes: BASE_BYTES,
        options: &[],
    });
    if resident_bytes > 0.0 {
        parts.push(Part {
            what: "the loaded scene",
            bytes: resident_bytes,
            options: &["--scene"],
        });
    }
}

/// The running winner (48 bytes: `src/sweep/winner.rs`) and the maps it finishes into (20).
const WINNER_BYTES_PER_PIXEL: f64 = 68.0;

/// The peak memory of the job `s` (see the module docs for each term).
pub fn estimate_memory(s: &JobSizes) -> MemoryEstimate {
    let px = s.pixels();
    let threads = s.threads.max(1) as f64;
    let f = 4.0; // bytes per f32
    let always = |parts: &mut Vec<Part>| push_resident(parts, s.resident_bytes);
    let scaled_views = Part {
        what: "views at the chosen scale",
        bytes: s.views as f64 * px * VIEW_BYTES_PER_PIXEL,
        options: &["--scale", "--views"],
    };

    let mut loading = Vec::new();
    always(&mut loading);
    loading.push(Part {
        what: "the loaded views",
        bytes: s.loaded_views as f64 * s.full_pixels() * VIEW_BYTES_PER_PIXEL,
        options: &[],
    });

    let mut scaling = Vec::new();
    if s.full_width != s.width || s.full_height != s.height {
        always(&mut scaling);
        scaling.push(Part {
            what: "full-size views while scaling",
            bytes: 2.0 * s.views as f64 * s.full_pixels() * VIEW_BYTES_PER_PIXEL,
            options: &["--views"],
        });
        scaling.push(scaled_views.clone());
    }

    let mut sweep = Vec::new();
    always(&mut sweep);
    sweep.push(scaled_views.clone());
    sweep.push(Part {
        what: "winner-take-all and result maps",
        bytes: px * WINNER_BYTES_PER_PIXEL,
        options: &["--scale"],
    });
    if s.side_winners > 0 {
        // One plane per thread for the pairwise costs, a call's planes for the learned one.
        let chunk_planes = match s.cost {
            CostShape::Learned { planes_per_call, .. } => planes_per_call.max(1) as f64,
            _ => threads,
        };
        sweep.push(Part {
            what: "the side filters' winners and cost slices (textured-scene, --also-filters)",
            bytes: s.side_winners as f64 * px * (WINNER_BYTES_PER_PIXEL + chunk_planes * f),
            options: &["--textured-scene-filter", "--also-filters", "--scale"],
        });
    }
    if s.sgm_volumes > 0 {
        let volume = px * s.planes as f64 * f;
        let working = crate::sweep::sgm::working_bytes(px as usize, s.planes, s.threads) as f64;
        sweep.push(Part {
            what: "--sgm: the kept cost volumes and the aggregation's buffers",
            bytes: s.sgm_volumes as f64 * volume + working,
            options: &["--sgm", "--planes", "--scale", "--threads"],
        });
    }
    if let Some(c) = s.coarse_scale {
        sweep.push(Part {
            what: "the --coarse-weight term's views and its costs of every plane",
            bytes: px * c * c * (s.views as f64 * VIEW_BYTES_PER_PIXEL + s.planes as f64 * f),
            options: &["--coarse-scale", "--planes", "--scale"],
        });
    }
    let acc = if s.best_k > 0 { f * s.best_k as f64 } else { 6.0 };
    match s.cost {
        CostShape::Sad { window } | CostShape::Zncc { window } => {
            let channels = if matches!(s.cost, CostShape::Zncc { .. }) {
                4.0
            } else {
                2.0
            };
            sweep.push(Part {
                what: "per-thread cost slices and pair buffers",
                bytes: threads * (px * (f + f + acc) + (window as f64 + 1.0) * s.width as f64 * channels * f),
                options: &["--threads", "--scale"],
            });
            if matches!(s.cost, CostShape::Zncc { .. }) {
                sweep.push(Part {
                    what: "reference window statistics",
                    bytes: px * 12.0,
                    options: &["--scale"],
                });
            }
        }
        CostShape::Sift { window } | CostShape::Descriptor { window, .. } => {
            sweep.push(Part {
                what: if matches!(s.cost, CostShape::Sift { .. }) {
                    "SIFT reference descriptors (128 floats per pixel)"
                } else {
                    "learned reference descriptors (128 floats per pixel)"
                },
                bytes: px * (128.0 * f + 1.0),
                options: &["--scale"],
            });
            sweep.push(Part {
                what: "per-thread cost slices and SIFT orientation planes",
                bytes: threads
                    * (px * (f + f + acc + 40.0)
                        + s.width as f64 * 128.0 * f
                        + 32.0 * (s.width + window + 128) as f64 * f)
                    + px * 36.0,
                options: &["--threads", "--scale"],
            });
        }
        CostShape::Learned {
            net,
            tile,
            planes_per_call,
            pairs,
            prune,
            feature_warp,
            networks,
        } => {
            let ppc = planes_per_call.max(1) as f64;
            let nets = networks.max(1) as f64;
            let groups = if pairs { s.sources() as f64 } else { 1.0 };
            let (xs, ys) = (net.tiles(s.width, tile), net.tiles(s.height, tile));
            // The reference branch per tile, overlap included.
            let ref_features: f64 = ys
                .iter()
                .flat_map(|&(_, _, fh)| xs.iter().map(move |&(_, _, fw)| (fw * fh) as f64))
                .sum::<f64>()
                * net.channels2 as f64
                * f
                * nets;
            let anchors: f64 =
                xs.iter().map(|t| t.0).sum::<usize>() as f64 * ys.iter().map(|t| t.0).sum::<usize>() as f64;
            let (tw, fw) = (
                xs.iter().map(|t| t.1).max().unwrap_or(0),
                xs.iter().map(|t| t.2).max().unwrap_or(0),
            );
            let (th, fh) = (
                ys.iter().map(|t| t.1).max().unwrap_or(0),
                ys.iter().map(|t| t.2).max().unwrap_or(0),
            );
            let (fpos, a1) = ((fw * fh) as f64, (net.act1_side(fw) * net.act1_side(fh)) as f64);
            let fused = if pairs {
                net.fused_channels.min(2 * net.channels2)
            } else {
                net.fused_channels
            } as f64;
            let pre_pool = if net.pool {
                ((tw * th) as f64 * net.channels1 as f64).max(4.0 * fpos * net.channels2 as f64)
            } else {
                0.0
            };
            let kk = (net.head_kernel * net.head_kernel) as f64 * fused;
            // One head GEMM's output and hidden layer, and its im2col rows beyond the block.
            let head_rows = head_block_rows(kk as usize, net.head_channels) as f64;
            let head_block = head_rows * net.head_channels as f64 * 2.0 + (head_rows * kk - HOST_BLOCK_FLOATS).max(0.0);
            let per_thread = f
                * ((tw * th) as f64
                    + a1 * net.channels1 as f64
                    + fpos * (net.channels2 as f64 + fused)
                    + pre_pool
                    + HOST_BLOCK_FLOATS
                    + head_block);
            sweep.push(Part {
                what: "per-thread learned tile buffers",
                bytes: threads * per_thread,
                options: &["--threads", "--tile"],
            });
            sweep.push(Part {
                what: "reference branch features per tile",
                bytes: ref_features,
                options: &["--scale"],
            });
            sweep.push(Part {
                what: "cost slices and tile scores of one call",
                // A mean of networks sums into one more slice of the call.
                bytes: ppc * (px * if nets > 1.0 { 2.0 } else { 1.0 } + groups * anchors) * f,
                options: &["--planes-per-call", "--scale"],
            });
            sweep.push(Part {
                what: "normalised views",
                bytes: s.views as f64 * px * f + threads.min(s.views as f64) * px * 16.0,
                options: &["--scale", "--views"],
            });
            sweep.push(Part {
                what: "model weights",
                bytes: 3.0 * net.parameters as f64 * f * nets,
                options: &[],
            });
            if let Some(sub) = feature_warp {
                let r = 2 * (net.kernel - 1); // the feature maps' margin, both sides
                sweep.push(Part {
                    what: "source branch features (--feature-warp)",
                    bytes: s.sources() as f64
                        * ((s.width + r) * (s.height + r) * sub * sub * net.channels2) as f64
                        * f
                        * nets,
                    options: &["--scale", "--views"],
                });
            }
            if let Some(k) = prune {
                sweep.push(Part {
                    what: "cascade candidate lists (K per pixel)",
                    bytes: px * 8.0 * k as f64
                        + threads * px * (f + f + 6.0)
                        + px * 12.0
                        + (anchors + px) * s.planes.div_ceil(64) as f64 * 8.0,
                    options: &["--prune", "--scale", "--planes"],
                });
            }
        }
    }

    let mut outputs = Vec::new();
    always(&mut outputs);
    outputs.push(scaled_views);
    outputs.push(Part {
        what: "result maps, point cloud and PNGs",
        bytes: px * (16.0 + 54.0 + 6.0),
        options: &["--scale"],
    });

    let total = |p: &[Part]| p.iter().map(|p| p.bytes).sum::<f64>();
    let (phase, mut parts) = [
        ("loading", loading),
        ("scaling", scaling),
        ("sweep", sweep),
        ("outputs", outputs),
    ]
    .into_iter()
    .max_by(|a, b| total(&a.1).total_cmp(&total(&b.1)))
    .expect("four phases");
    parts.sort_by(|a, b| b.bytes.total_cmp(&a.bytes));
    MemoryEstimate { phase, parts }
}

/// Bytes per depth-map pixel while fusing (`reconstruct`): depth and confidence f32 and RGB
/// as read back (11), the used-pixel flag (1), the masked depth of the COLMAP workspace (4).
pub const FUSION_BYTES_PER_PIXEL: f64 = 4.0 + 4.0 + 3.0 + 1.0 + 4.0;

/// Bytes per fused point: position f64 ×3, normal f32 ×3, RGB, ×1.4 for the vectors' growth.
pub const FUSED_POINT_BYTES: f64 = (24.0 + 12.0 + 3.0) * 1.4;

/// The peak memory of fusing `views` depth maps of `pixels` pixels each with `--min-views
/// min_views`, the loaded scene (`resident_bytes`) still held. Each fused point consumes its
/// own pixel and at least `min_views` of other views (they are marked used), so the cloud has
/// at most pixels · views / (1 + min_views) points.
pub fn estimate_fusion_memory(views: usize, pixels: f64, min_views: usize, resident_bytes: f64) -> MemoryEstimate {
    let all = views as f64 * pixels;
    let mut parts = Vec::new();
    push_resident(&mut parts, resident_bytes);
    parts.extend([
        Part {
            what: "the depth maps read back",
            bytes: all * FUSION_BYTES_PER_PIXEL,
            options: &["--refs", "--scale"],
        },
        Part {
            what: "the fused cloud",
            bytes: all / (1 + min_views) as f64 * FUSED_POINT_BYTES,
            options: &["--refs", "--scale", "--min-views"],
        },
    ]);
    parts.sort_by(|a, b| b.bytes.total_cmp(&a.bytes));
    MemoryEstimate { phase: "fusion", parts }
}

/// FLOPs the learned host engine executes for an exact sweep (`LearnedCost::sweep_flops`, from
/// the sizes alone): per tile the reference branch once, then per plane the sources' branch and
/// the head (per source in the 2-view mode), the head's first layer by Winograd where the host
/// engine runs it so ([`crate::learned::winograd::conv_macs`]).
///
/// With `feature_warp` the sources' branch runs once over each whole image (margin included)
/// and each plane pays a bilinear sample of C₂ channels per source and branch position.
pub fn learned_sweep_flops(net: &NetShape, tile: usize, s: &JobSizes, pairs: bool, feature_warp: Option<usize>) -> f64 {
    let (k, c1, c2) = (net.kernel, net.channels1 as f64, net.channels2 as f64);
    let m = s.sources() as f64;
    let fused = if pairs {
        net.fused_channels.min(2 * net.channels2)
    } else {
        net.fused_channels
    };
    let (hk, h) = (net.head_kernel, net.head_channels);
    let head_rest = (h * h + 2 * h) as f64; // head 2 and the logits, per score
    let (xs, ys) = (net.tiles(s.width, tile), net.tiles(s.height, tile));
    let mut flops = 0.0;
    for &(sh, th, fh) in &ys {
        for &(sw, tw, fw) in &xs {
            let (a1w, a1h) = (net.act1_side(fw), net.act1_side(fh));
            let (conv1, conv2) = if net.pool {
                let c1w = (2 * a1w).min(tw + 1 - k);
                let c1h = (2 * a1h).min(th + 1 - k);
                ((c1w * c1h) as f64, (4 * fw * fh) as f64)
            } else {
                ((a1w * a1h) as f64, (fw * fh) as f64)
            };
            let branch = 2.0 * (conv1 * (k * k) as f64 * c1 + conv2 * (k * k) as f64 * c1 * c2);
            // Head 1 as the engine runs it (Winograd's blocks where they apply).
            let head1 = crate::learned::winograd::conv_macs(hk, fused, h, sw, sh);
            let head = 2.0 * (head1 + (sw * sh) as f64 * head_rest);
            let groups = if pairs { m } else { 1.0 };
            let source = if feature_warp.is_some() {
                8.0 * conv2 * c2
            } else {
                branch
            };
            flops += branch + s.planes as f64 * (m * source + groups * head);
        }
    }
    if let Some(sub) = feature_warp {
        let r = 2 * (k - 1);
        let px = ((s.width + r) * (s.height + r) * sub * sub) as f64;
        flops += m * px * 2.0 * (k * k) as f64 * (c1 + c1 * c2);
    }
    flops
}

/// The sweep's estimated duration.
#[derive(Clone, Debug, PartialEq)]
pub struct TimeEstimate {
    pub seconds: f64,
    /// pixel · plane · source evaluations.
    pub evaluations: f64,
    /// FLOPs (learned costs) and the FLOP rate assumed for all threads.
    pub flops: Option<(f64, f64)>,
}

impl TimeEstimate {
    /// "estimated 42 s (1580 M pixel·plane·view at ~38 M/s)".
    pub fn message(&self) -> String {
        let rate = self.evaluations / self.seconds.max(1e-9);
        let mut m = format!(
            "estimated {} s ({:.0} M pixel·plane·view at ~{:.1} M/s",
            format_seconds(self.seconds),
            self.evaluations / 1e6,
            rate / 1e6
        );
        if let Some((flops, r)) = self.flops {
            m.push_str(&format!(", {:.0} GFLOP at ~{:.0} GFLOP/s", flops / 1e9, r / 1e9));
        }
        m.push(')');
        m
    }
}

/// Seconds for a message: whole seconds, in exponent form past 10⁹.
pub fn format_seconds(s: f64) -> String {
    if s < 1e9 { format!("{s:.0}") } else { format!("{s:.1e}") }
}

/// Time of the sweep of `s` at the conservative [`rates`] (see the module docs).
pub fn estimate_time(s: &JobSizes) -> TimeEstimate {
    let single = estimate_time_one_scale(s);
    // A --coarse-weight term is the same sweep once more on c² of the pixels.
    let more = s.coarse_scale.map_or(1.0, |c| 1.0 + c * c);
    TimeEstimate {
        seconds: single.seconds * more,
        evaluations: single.evaluations * more,
        flops: single.flops.map(|(flops, rate)| (flops * more, rate)),
    }
}

fn estimate_time_one_scale(s: &JobSizes) -> TimeEstimate {
    let workers = s.threads.clamp(1, s.cores.max(1)) as f64;
    let evaluations = s.evaluations();
    let at = |rate: f64| evaluations / (rate * workers);
    match s.cost {
        CostShape::Sad { .. } => TimeEstimate {
            seconds: at(rates::SAD),
            evaluations,
            flops: None,
        },
        CostShape::Zncc { .. } => TimeEstimate {
            seconds: at(rates::ZNCC),
            evaluations,
            flops: None,
        },
        CostShape::Sift { .. } => TimeEstimate {
            seconds: at(rates::SIFT),
            evaluations,
            flops: None,
        },
        CostShape::Descriptor { macs_per_pixel, .. } => {
            // Per plane and source: the warped source's descriptors, then a 128-d distance;
            // the reference's descriptors once.
            let px = (s.width * s.height) as f64;
            let per_pixel = 2.0 * macs_per_pixel as f64;
            let flops = evaluations * (per_pixel + 3.0 * 128.0) + px * per_pixel;
            let rate = rates::LEARNED_FLOPS * workers;
            TimeEstimate {
                seconds: flops / rate,
                evaluations,
                flops: Some((flops, rate)),
            }
        }
        CostShape::Learned {
            net,
            tile,
            pairs,
            prune,
            feature_warp,
            networks,
            ..
        } => {
            let flops = learned_sweep_flops(&net, tile, s, pairs, feature_warp) * networks.max(1) as f64;
            let rate = rates::LEARNED_FLOPS * workers;
            let (share, cascade) = match prune {
                None => (1.0, 0.0),
                Some(k) => {
                    // Each pixel's K nominations ±1; a pooled net's anchor reads ~(2·4 − 1)² pixels.
                    let footprint = if net.pool { 49.0 } else { 1.0 };
                    let share = (3.0 * k as f64 * footprint / s.planes.max(1) as f64).min(1.0);
                    (share, at(rates::ZNCC))
                }
            };
            TimeEstimate {
                seconds: flops * share / rate + cascade,
                evaluations,
                flops: Some((flops * share, rate)),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shipped dense_mv3 net (runs/dense_mv3/model.json) on 5 views.
    pub(crate) fn dense_mv3() -> NetShape {
        NetShape {
            kernel: 5,
            channels1: 16,
            channels2: 32,
            pool: false,
            head_kernel: 3,
            head_channels: 128,
            fused_channels: 64,
            parameters: 100_000,
        }
    }

    fn art(width: usize, height: usize, cost: CostShape) -> JobSizes {
        JobSizes {
            full_width: width,
            full_height: height,
            width,
            height,
            loaded_views: 7,
            views: 5,
            planes: 256,
            threads: 2,
            cores: 2,
            best_k: 0,
            cost,
            resident_bytes: 0.0,
            side_winners: 0,
            sgm_volumes: 0,
            coarse_scale: None,
        }
    }

    /// Peak RSS of `/usr/bin/time -v mpsim infer …` on this machine (2 threads, see the module
    /// docs for the commands) against the estimate: within 2× either way.
    #[test]
    fn estimates_are_within_2x_of_measured_peaks() {
        let learned = |prune| CostShape::Learned {
            net: dense_mv3(),
            tile: 192,
            planes_per_call: 8,
            pairs: false,
            prune,
            feature_warp: None,
            networks: 1,
        };
        let half = |s: JobSizes| JobSizes {
            width: s.full_width / 2,
            height: s.full_height / 2,
            ..s
        };
        let stereo = CostShape::Learned {
            net: dense_mv3(),
            tile: 192,
            planes_per_call: 8,
            pairs: true,
            prune: None,
            feature_warp: None,
            networks: 1,
        };
        let cases = [
            (
                "zncc 32 full Art",
                art(1390, 1110, CostShape::Zncc { window: 32 }),
                252_272,
                256,
            ),
            (
                "sad 7 full Art",
                art(1390, 1110, CostShape::Sad { window: 7 }),
                254_860,
                256,
            ),
            (
                "zncc 9 Art third",
                art(463, 370, CostShape::Zncc { window: 9 }),
                38_848,
                256,
            ),
            (
                "sift 64 Art third",
                art(463, 370, CostShape::Sift { window: 64 }),
                125_452,
                32,
            ),
            ("learned Art third", art(463, 370, learned(None)), 87_792, 16),
            ("learned prune 4", art(463, 370, learned(Some(4))), 94_728, 64),
            (
                "zncc 32 half Art, 8 threads",
                half(JobSizes {
                    threads: 8,
                    ..art(1390, 1110, CostShape::Zncc { window: 32 })
                }),
                141_448,
                256,
            ),
            (
                "sift 32 half Art",
                half(art(1390, 1110, CostShape::Sift { window: 32 })),
                281_488,
                8,
            ),
            (
                "zncc 9 bestk:2 full Art",
                JobSizes {
                    best_k: 2,
                    ..art(1390, 1110, CostShape::Zncc { window: 9 })
                },
                267_572,
                64,
            ),
            ("learned-stereo Art third", art(463, 370, stereo), 104_272, 8),
            (
                "zncc 9 DTU scan24 quarter, 10 views loaded",
                JobSizes {
                    width: 400,
                    height: 300,
                    loaded_views: 10,
                    ..art(1600, 1200, CostShape::Zncc { window: 9 })
                },
                169_116,
                32,
            ),
        ];
        for (name, mut sizes, peak_kib, planes) in cases {
            sizes.planes = planes;
            let (e, peak) = (estimate_memory(&sizes).total(), peak_kib as f64 * 1024.0);
            let ratio = e / peak;
            eprintln!("{name}: estimate {e:.3e} B, peak RSS {peak:.3e} B, ratio {ratio:.2}");
            assert!(
                (0.5..=2.0).contains(&ratio),
                "{name}: estimate {e:.3e} B, peak {peak:.3e} B"
            );
        }
    }

    #[test]
    fn memory_grows_with_the_options_that_drive_it() {
        let base = art(463, 370, CostShape::Zncc { window: 9 });
        let m = |s: &JobSizes| estimate_memory(s).total();
        let more_threads = JobSizes { threads: 64, ..base };
        // 62 more threads × (4 + 4 + 6) bytes × 171 310 pixels + their window rings.
        let ring = 10.0 * 463.0 * 4.0 * 4.0;
        let want = 62.0 * (463.0 * 370.0 * 14.0 + ring);
        assert!(
            (m(&more_threads) - m(&base) - want).abs() < 1.0,
            "{}",
            m(&more_threads) - m(&base)
        );
        let sift = JobSizes {
            cost: CostShape::Sift { window: 64 },
            ..base
        };
        assert!(m(&sift) > m(&base) + 463.0 * 370.0 * 513.0);
        // --sgm: two kept volumes, and on the 2 threads a copy (then the output) and a sum each.
        let sgm = JobSizes { sgm_volumes: 2, ..base };
        let volume = 463.0 * 370.0 * base.planes as f64 * 4.0;
        assert!((m(&sgm) - m(&base) - (2.0 + 1.0 + base.threads as f64) * volume).abs() < 1.0);
        // The cascade's candidate lists: 8 bytes per pixel and K.
        let pruned = |k| JobSizes {
            cost: CostShape::Learned {
                net: dense_mv3(),
                tile: 192,
                planes_per_call: 8,
                pairs: false,
                prune: Some(k),
                feature_warp: None,
                networks: 1,
            },
            ..base
        };
        let d = m(&pruned(1000)) - m(&pruned(10));
        assert!((d - 990.0 * 8.0 * 463.0 * 370.0).abs() < 1.0, "{d}");
    }

    #[test]
    fn an_absurd_job_is_refused_naming_its_options() {
        let s = JobSizes {
            width: 1852,
            height: 1480,
            planes: 8192,
            cost: CostShape::Learned {
                net: dense_mv3(),
                tile: 192,
                planes_per_call: 8,
                pairs: false,
                prune: Some(8192),
                feature_warp: None,
                networks: 1,
            },
            ..art(463, 370, CostShape::Zncc { window: 9 })
        };
        let e = estimate_memory(&s);
        assert_eq!(e.phase, "sweep");
        assert!(e.total() > 150e9, "{}", e.total());
        let msg = e.check(Some(64 << 30)).unwrap_err();
        assert!(
            msg.contains("--prune") && msg.contains("--scale") && msg.contains("64.0 GiB"),
            "{msg}"
        );
        assert!(msg.contains("cascade candidate lists"), "{msg}");
        assert!(e.check(None).is_ok(), "unknown memory is never refused");
        assert!(e.check(Some(u64::MAX)).is_ok());
    }

    #[test]
    fn time_is_evaluations_over_the_rate_of_the_threads_that_have_a_core() {
        let s = art(1390, 1110, CostShape::Zncc { window: 32 });
        let t = estimate_time(&s);
        let evals = 1390.0 * 1110.0 * 256.0 * 4.0;
        assert_eq!(t.evaluations, evals);
        assert!((t.seconds - evals / (2.0 * rates::ZNCC)).abs() < 1e-9);
        // More threads than cores: no faster.
        let t64 = estimate_time(&JobSizes { threads: 64, ..s });
        assert_eq!(t64.seconds, t.seconds);
        let m = t.message();
        assert!(
            m.starts_with("estimated 66 s (1580 M pixel·plane·view at ~24.0 M/s"),
            "{m}"
        );
        let sift = estimate_time(&JobSizes {
            cost: CostShape::Sift { window: 64 },
            ..s
        });
        assert!((sift.seconds - evals / (2.0 * rates::SIFT)).abs() < 1e-6);
    }

    #[test]
    fn the_cascade_scores_at_most_3k_of_the_planes() {
        let learned = |prune| JobSizes {
            planes: 64,
            cost: CostShape::Learned {
                net: dense_mv3(),
                tile: 192,
                planes_per_call: 8,
                pairs: false,
                prune,
                feature_warp: None,
                networks: 1,
            },
            ..art(463, 370, CostShape::Zncc { window: 9 })
        };
        let exact = estimate_time(&learned(None));
        let pruned = estimate_time(&learned(Some(4)));
        let zncc = learned(None).evaluations() / (2.0 * rates::ZNCC);
        let (flops, _) = exact.flops.unwrap();
        let (pflops, _) = pruned.flops.unwrap();
        assert!((pflops / flops - 12.0 / 64.0).abs() < 1e-12);
        assert!((pruned.seconds - (exact.seconds * 12.0 / 64.0 + zncc)).abs() < 1e-9);
        assert!(estimate_time(&learned(Some(100))).flops.unwrap().0 == flops);
    }
    #[test]
    fn fusion_estimate_counts_maps_and_cloud_and_names_the_options() {
        // 49 views of 320×256, --min-views 2: 4.0 M pixels.
        let e = estimate_fusion_memory(49, 320.0 * 256.0, 2, 50e6);
        let px = 49.0 * 320.0 * 256.0;
        let want = BASE_BYTES + 50e6 + px * FUSION_BYTES_PER_PIXEL + px / 3.0 * FUSED_POINT_BYTES;
        assert!((e.total() - want).abs() < 1.0);
        assert_eq!(e.phase, "fusion");
        assert!(e.check(Some(1 << 40)).is_ok());
        let why = e.check(Some(100 << 20)).unwrap_err();
        assert!(why.contains("fusion phase") && why.contains("--refs"), "{why}");
    }
}
