//! The network's inference forward on the host, for the sweep: the same parameters and the same
//! function as [`MultiPatchNet::branch`] / [`MultiPatchNet::head`], computed as single-threaded
//! GEMMs on channels-last maps in reusable buffers.
//!
//! Why a second forward: burn-flex runs a convolution as an NCHW → NHWC copy and a scalar
//! im2col on one thread, GEMMs of 512 output pixels against the kernel, a scattered write back
//! to NCHW and a fresh allocation per layer; its tanh is scalar libm. On a tile that is about a
//! sixth of the GEMM rate, and its own rayon splitting inside each convolution competes with the
//! sweep's tiles for the same cores. Here every layer is im2col of a block of output rows
//! (contiguous `k·C` runs of the channels-last input) and one GEMM against the kernel, the
//! pooling, bias and activation run in one vectorised pass on the block while it is in cache,
//! and the head's 1×1 convolutions are plain matmuls on the hidden rows; its first layer, a 3×3
//! or 5×5 convolution, runs by Winograd's minimal filtering ([`crate::learned::winograd`]) where
//! the channel counts allow (im2col otherwise, or with `LearnedCostOptions::winograd = false`). The caller runs one
//! tile per thread, so the GEMMs are single-threaded and nothing is oversubscribed.
//!
//! The branch's tanh is the rational approximation the training path uses (absolute error
//! < 4e-7); scores agree with the burn forward to ~1e-6 (tests/learned_inference.rs).

use crate::error::{Error, Result};
use crate::learned::inference::ScoreCost;
use crate::learned::model::{Fusion, MultiPatchNet, MultiPatchNetConfig, fast_tanh};
use crate::learned::winograd::{BlockGrid, Winograd, WinogradScratch};
use burn::module::{Module, ModuleVisitor, Param};
use burn::prelude::*;
use std::collections::HashMap;

/// One valid k×k convolution as a GEMM operand.
#[derive(Clone, Debug)]
struct ConvLayer {
    k: usize,
    cin: usize,
    cout: usize,
    /// `[k·k·cin, cout]`, rows in (ky, kx, c) order: the im2col row layout of a channels-last map.
    weight: Vec<f32>,
    bias: Vec<f32>, // [cout]
}

impl ConvLayer {
    /// From burn's `[cout, cin, k, k]` weight (+ optional `[cout]` bias).
    fn from_burn(name: &str, params: &Params) -> Result<Self> {
        let (dims, w) = params.get(&format!("{name}.weight"))?;
        let &[cout, cin, kh, kw] = dims.as_slice() else {
            return Err(Error::config(format!(
                "{name}.weight has shape {dims:?}, expected 4 dims"
            )));
        };
        if kh != kw {
            return Err(Error::config(format!("{name}: non-square kernel {kh}×{kw}")));
        }
        let k = kh;
        let weight = gemm_layout(w, cout, cin, k * k);
        let bias = match params.get(&format!("{name}.bias")) {
            Ok((_, b)) if b.len() == cout => b.to_vec(),
            Ok((d, _)) => return Err(Error::config(format!("{name}.bias has shape {d:?}, expected [{cout}]"))),
            Err(_) => vec![0.0; cout],
        };
        Ok(ConvLayer {
            k,
            cin,
            cout,
            weight,
            bias,
        })
    }

    fn rows(&self) -> usize {
        self.k * self.k * self.cin
    }
}

/// A convolution weight from burn's `[cout, cin, k, k]` to the GEMM layout `[k·k·cin, cout]`
/// (rows in (ky, kx, c) order: the im2col row layout of a channels-last map); `kk` = k·k.
pub(crate) fn gemm_layout(w: &[f32], cout: usize, cin: usize, kk: usize) -> Vec<f32> {
    let mut out = vec![0f32; kk * cin * cout];
    for o in 0..cout {
        for c in 0..cin {
            for j in 0..kk {
                out[(j * cin + c) * cout + o] = w[(o * cin + c) * kk + j];
            }
        }
    }
    out
}

/// The inverse of [`gemm_layout`]: `[k·k·cin, cout]` → burn's `[cout, cin, k, k]`.
pub(crate) fn burn_layout(w: &[f32], cout: usize, cin: usize, kk: usize) -> Vec<f32> {
    let mut out = vec![0f32; kk * cin * cout];
    for o in 0..cout {
        for c in 0..cin {
            for j in 0..kk {
                out[(o * cin + c) * kk + j] = w[(j * cin + c) * cout + o];
            }
        }
    }
    out
}

/// The model's float parameters by module path ("conv1.weight" → (dims, values)).
struct Params(HashMap<String, (Vec<usize>, Vec<f32>)>);

impl Params {
    fn of(model: &MultiPatchNet) -> Result<Self> {
        #[derive(Default)]
        struct Collect {
            path: Vec<String>,
            params: HashMap<String, (Vec<usize>, Vec<f32>)>,
            error: Option<String>,
        }
        impl ModuleVisitor for Collect {
            fn enter_module(&mut self, name: &str, _container: &str) {
                self.path.push(name.to_string());
            }
            fn exit_module(&mut self, _name: &str, _container: &str) {
                self.path.pop();
            }
            fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
                let t = param.val();
                let dims = t.dims().to_vec();
                match t.into_data().convert::<f32>().try_into_vec::<f32>() {
                    Ok(v) => {
                        self.params.insert(self.path.join("."), (dims, v));
                    }
                    Err(e) => self.error = Some(format!("{}: {e:?}", self.path.join("."))),
                }
            }
        }
        let mut c = Collect::default();
        model.visit(&mut c);
        match c.error {
            Some(e) => Err(Error::config(format!("reading the model's parameters failed: {e}"))),
            None => Ok(Params(c.params)),
        }
    }

    fn get(&self, key: &str) -> Result<&(Vec<usize>, Vec<f32>)> {
        self.0.get(key).ok_or_else(|| {
            let mut names: Vec<&String> = self.0.keys().collect();
            names.sort();
            Error::config(format!("the model has no parameter '{key}' (it has {names:?})"))
        })
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Act {
    Tanh,
    Relu,
}

/// Floats of im2col rows one GEMM block holds: ~512 KiB, so the block, its GEMM output and the
/// packed kernel stay in the 2 MiB L2 while pooling and the activation run on them.
pub const BLOCK_FLOATS: usize = 1 << 18;

/// Fewest rows of one head GEMM when the head's weights outgrow [`BLOCK_FLOATS`] (the paper's
/// 1600×2048 and 2048×2048 layers): the GEMM packs its whole weight operand once per call, and
/// at the 163 rows a block would give, packing 13–16 MB costs about a fifth of the multiply.
/// Measured on the 2-core VM, both cores each running a plane's paper head (625 rows), the
/// chunk sizes interleaved in one process over 6 rounds: 97–112 GFLOP/s with 163-row chunks,
/// 107–140 with 320, 115–140 with 640 (one chunk).
const HEAD_MIN_ROWS: usize = 640;

/// Rows per head GEMM for a layer of `kk` inputs and `cout` outputs: a block of
/// [`BLOCK_FLOATS`] im2col floats, or at least [`HEAD_MIN_ROWS`] when the weights outgrow it.
pub fn head_block_rows(kk: usize, cout: usize) -> usize {
    let rows = (BLOCK_FLOATS / kk.max(1)).max(1);
    if kk * cout > BLOCK_FLOATS {
        rows.max(HEAD_MIN_ROWS)
    } else {
        rows
    }
}

/// Reusable per-thread buffers of [`HostNet`] (grown on first use, never shrunk).
#[derive(Default)]
pub struct HostScratch {
    cols: Vec<f32>,          // im2col rows of one block  [M, k·k·C]
    block: Vec<f32>,         // GEMM output of one block  [M, C_out]
    conv: Vec<f32>,          // a layer's output before pooling [ch·cw, C_out]
    act1: Vec<f32>,          // first branch layer        [h1·w1, c1]
    hidden: Vec<f32>,        // second head layer         [M, H]
    costs: Vec<f32>,         // one block's costs         [M]
    mask: Vec<bool>,         // dilation's intermediate
    blocks: Vec<(u32, u32)>, // head 1's Winograd blocks (top-left score)
    positions: Vec<u32>,     // the scores of one chunk of blocks
    rest: Vec<u32>,          // the scores head 1 computes by im2col
    winograd: WinogradScratch,
}

/// The positions of one map that a [`Plan`] computes: a `[h, w]` bitmap and its set positions
/// (y·w + x, ascending).
#[derive(Clone, Debug, Default)]
pub struct Needed {
    pub w: usize,
    pub h: usize,
    mask: Vec<bool>,
    list: Vec<u32>,
}

impl Needed {
    fn set(&mut self, w: usize, h: usize, f: impl Fn(usize, usize) -> bool) {
        (self.w, self.h) = (w, h);
        self.mask.clear();
        self.mask.extend((0..w * h).map(|i| f(i % w, i / w)));
        self.index();
    }

    fn index(&mut self) {
        self.list.clear();
        self.list
            .extend(self.mask.iter().enumerate().filter(|(_, m)| **m).map(|(i, _)| i as u32));
    }

    /// Set positions, row-major.
    pub fn positions(&self) -> &[u32] {
        &self.list
    }

    pub fn is_full(&self) -> bool {
        self.list.len() == self.w * self.h
    }

    /// `self` = `src` dilated by a valid k×k convolution's footprint: (w + k − 1)×(h + k − 1),
    /// (x, y) set when some (x − dx, y − dy) of `src` is, dx, dy < k: the inputs the outputs
    /// of `src` read.
    fn dilate(&mut self, src: &Needed, k: usize, tmp: &mut Vec<bool>) {
        let (w, h) = (src.w + k - 1, src.h + k - 1);
        tmp.clear();
        tmp.resize(w * src.h, false); // horizontal pass  [src.h, w]
        for y in 0..src.h {
            for x in 0..src.w {
                if src.mask[y * src.w + x] {
                    tmp[y * w + x..y * w + x + k].iter_mut().for_each(|m| *m = true);
                }
            }
        }
        (self.w, self.h) = (w, h);
        self.mask.clear();
        self.mask.resize(w * h, false); // vertical pass  [h, w]
        for y in 0..src.h {
            for x in 0..w {
                if tmp[y * w + x] {
                    for dy in 0..k {
                        self.mask[(y + dy) * w + x] = true;
                    }
                }
            }
        }
        self.index();
    }

    /// `self` = every output of the blocks of `grid` that own a position `src` sets (the
    /// whole block, its overlap with a neighbour included).
    fn fill_blocks(&mut self, src: &Needed, grid: &BlockGrid) {
        let m = grid.m();
        self.set(src.w, src.h, |_, _| false);
        for (x, y) in grid.blocks() {
            if block_wanted(src, grid, (x, y)) {
                for dy in 0..m {
                    self.mask[(y + dy) * src.w + x..][..m]
                        .iter_mut()
                        .for_each(|v| *v = true);
                }
            }
        }
        self.index();
    }

    /// `self` = the w×h positions before a 2×2 max-pool of `src`: (x, y) set when (x/2, y/2) is.
    fn unpool(&mut self, src: &Needed, w: usize, h: usize) {
        self.set(w, h, |x, y| {
            x / 2 < src.w && y / 2 < src.h && src.mask[(y / 2) * src.w + x / 2]
        });
    }
}

/// Which positions each layer computes for one input tile: every score, or the subset a
/// cascade asks for, each layer computing exactly what the next one reads (no halo beyond).
#[derive(Clone, Debug, Default)]
pub struct Plan {
    pub scores: Needed, // head output       [sh, sw]
    head_reads: Needed, // the scores' Winograd blocks, filled (partial plans only)
    pub fused: Needed,  // branch output     [fh, fw]
    conv2: Needed,      // conv 2 before pooling (unused without pooling)
    act1: Needed,       // branch layer 1 output
    conv1: Needed,      // conv 1 before pooling (unused without pooling)
    pub input: Needed,  // the tile          [th, tw]
}

impl Plan {
    fn conv2(&self, pool: bool) -> &Needed {
        if pool { &self.conv2 } else { &self.fused }
    }

    fn conv1(&self, pool: bool) -> &Needed {
        if pool { &self.conv1 } else { &self.act1 }
    }
}

/// The network's parameters laid out for host GEMMs (see the module docs).
#[derive(Clone, Debug)]
pub struct HostNet {
    conv1: ConvLayer,
    conv2: ConvLayer,
    pool: bool,
    head1: ConvLayer,
    head2: ConvLayer,
    /// The last layer as one row `[H]`: the margin d = z₀ − z₁ of its two logits (dissimilar,
    /// similar) is the dot product with w₀ − w₁ plus b₀ − b₁, and every cost is a function of d.
    head3: Vec<f32>,
    head3_bias: f32,
    fusion: Fusion,
    /// Head 1 by Winograd (a 3×3 or 5×5 kernel over whole vectors of channels), else im2col.
    winograd: Option<Winograd>,
}

impl HostNet {
    pub fn new(model: &MultiPatchNet, config: &MultiPatchNetConfig) -> Result<Self> {
        let p = Params::of(model)?;
        let conv1 = ConvLayer::from_burn("conv1", &p)?;
        let conv2 = ConvLayer::from_burn("conv2", &p)?;
        let head1 = ConvLayer::from_burn("head1", &p)?;
        let head2 = ConvLayer::from_burn("head2", &p)?;
        let head3 = ConvLayer::from_burn("head3", &p)?;
        let fits = conv1.cin == 1
            && conv2.cin == conv1.cout
            && head2.k == 1
            && head2.cin == head1.cout
            && head3.k == 1
            && head3.cin == head2.cout
            && head3.cout == 2
            && conv1.k == config.branch.kernel
            && conv2.k == config.branch.kernel
            && head1.k == config.head_kernel;
        if !fits {
            return Err(Error::config(format!(
                "the model's layers do not have the shapes model.json describes ({config:?})"
            )));
        }
        let row = |o: usize| (0..head3.cin).map(|c| head3.weight[c * 2 + o]).collect::<Vec<f32>>();
        let winograd = Winograd::new(&head1.weight, head1.k, head1.cin, head1.cout);
        Ok(HostNet {
            winograd,
            head3: row(0).iter().zip(row(1)).map(|(a, b)| a - b).collect(),
            head3_bias: head3.bias[0] - head3.bias[1],
            conv1,
            conv2,
            pool: config.branch.pool,
            head1,
            head2,
            fusion: model.fusion(),
        })
    }

    /// Channels of one view's branch features.
    pub fn feature_channels(&self) -> usize {
        self.conv2.cout
    }

    pub fn fusion(&self) -> Fusion {
        self.fusion
    }

    /// Half the branch's window for a dense net (branch output (i, j) of an input is the window
    /// centred on input pixel (i + r, j + r)); `None` for a pooled net, whose outputs lie on a
    /// stride-4 grid.
    pub fn branch_radius(&self) -> Option<usize> {
        let span = self.conv1.k + self.conv2.k - 2;
        (!self.pool && span.is_multiple_of(2)).then_some(span / 2)
    }

    /// Side of the branch output for an input side (the inverse of the tile geometry).
    pub fn branch_output(&self, input: usize) -> usize {
        let pool = |s: usize| if self.pool { s / 2 } else { s };
        pool(pool(input + 1 - self.conv1.k) + 1 - self.conv2.k)
    }

    /// The plan of a `tw`×`th` input computing the scores where `wanted(x, y)` (score
    /// coordinates) holds, and what they read; `tmp` is scratch.
    pub fn plan(
        &self,
        tw: usize,
        th: usize,
        wanted: impl Fn(usize, usize) -> bool,
        plan: &mut Plan,
        tmp: &mut Vec<bool>,
    ) {
        let (fw, fh) = (self.branch_output(tw), self.branch_output(th));
        let hk = self.head1.k;
        plan.scores.set(fw + 1 - hk, fh + 1 - hk, wanted);
        let grid = self.block_grid(&plan.scores);
        if let (Some(grid), false) = (grid, plan.scores.is_full()) {
            // Winograd's blocks read their whole input window (its transforms cancel the terms
            // of inputs outside an output's support only in exact arithmetic): computing them
            // keeps every score a function of its own window, equal to the full plan's.
            plan.head_reads.fill_blocks(&plan.scores, &grid);
            plan.fused.dilate(&plan.head_reads, hk, tmp); // [fh, fw]
        } else {
            plan.fused.dilate(&plan.scores, hk, tmp); // [fh, fw]
        }
        self.plan_branch_inputs(tw, th, plan, tmp);
    }

    /// The branch's part of a plan for every branch output of a `tw`×`th` input (no head: the
    /// input may be smaller than a score's window).
    pub fn plan_branch(&self, tw: usize, th: usize, plan: &mut Plan, tmp: &mut Vec<bool>) {
        let (fw, fh) = (self.branch_output(tw), self.branch_output(th));
        plan.scores.set(0, 0, |_, _| false);
        plan.fused.set(fw, fh, |_, _| true);
        self.plan_branch_inputs(tw, th, plan, tmp);
    }

    /// `plan`'s layers from `plan.fused` down to the input.
    fn plan_branch_inputs(&self, tw: usize, th: usize, plan: &mut Plan, tmp: &mut Vec<bool>) {
        let (fw, fh) = (plan.fused.w, plan.fused.h);
        let conv = |s: usize, k: usize| s + 1 - k; // valid convolution output side
        let (a1w, a1h) = (self.pooled_input(fw), self.pooled_input(fh)); // conv 2 input sides
        if self.pool {
            plan.conv2
                .unpool(&plan.fused, conv(a1w, self.conv2.k), conv(a1h, self.conv2.k));
        }
        let src = if self.pool { &plan.conv2 } else { &plan.fused };
        plan.act1.dilate(src, self.conv2.k, tmp); // [a1h, a1w]
        debug_assert_eq!((plan.act1.w, plan.act1.h), (a1w, a1h));
        if self.pool {
            plan.conv1
                .unpool(&plan.act1, conv(tw, self.conv1.k), conv(th, self.conv1.k));
        }
        let src = if self.pool { &plan.conv1 } else { &plan.act1 };
        plan.input.dilate(src, self.conv1.k, tmp); // [th, tw]
        debug_assert_eq!((plan.input.w, plan.input.h), (tw, th));
    }

    /// FLOPs (2 per multiply-add) the branch spends on one view at the positions of `plan`.
    pub fn branch_flops(&self, plan: &Plan) -> f64 {
        let layer = |l: &ConvLayer, at: &Needed| 2.0 * (at.positions().len() * l.rows() * l.cout) as f64;
        layer(&self.conv1, plan.conv1(self.pool)) + layer(&self.conv2, plan.conv2(self.pool))
    }

    /// FLOPs of the (dense) branch per output position, its layer-1 halo left out.
    pub fn branch_flops_per_position(&self) -> f64 {
        2.0 * (self.conv1.rows() * self.conv1.cout + self.conv2.rows() * self.conv2.cout) as f64
    }

    /// FLOPs the head executes at the positions of `plan`: with Winograd, head 1's GEMMs on
    /// every block that owns a wanted score (its transforms' adds not counted), im2col's
    /// otherwise.
    pub fn head_flops(&self, plan: &Plan) -> f64 {
        let scores = &plan.scores;
        let n = scores.positions().len() as f64;
        let rest = 2.0 * (self.head2.rows() * self.head2.cout + 2 * self.head2.cout) as f64 * n;
        let direct = 2.0 * (self.head1.rows() * self.head1.cout) as f64;
        match &self.winograd {
            None => rest + direct * n,
            Some(wino) => {
                let (mut blocks, mut outside) = (Vec::new(), Vec::new());
                winograd_blocks(scores, self.block_grid(scores), &mut blocks, &mut outside);
                let outputs = (wino.block() * wino.block() * blocks.len()) as f64;
                rest + 2.0 * wino.macs_per_output() * outputs + direct * outside.len() as f64
            }
        }
    }

    /// How head 1's Winograd blocks tile `scores` (None: no Winograd, or a side shorter than a
    /// block: im2col then).
    fn block_grid(&self, scores: &Needed) -> Option<BlockGrid> {
        BlockGrid::new(self.winograd.as_ref()?.block(), scores.w, scores.h)
    }

    /// Whether head 1 runs by Winograd ([`crate::learned::winograd`]).
    pub fn uses_winograd(&self) -> bool {
        self.winograd.is_some()
    }

    /// The same net with head 1 by im2col only: the reference the Winograd path is tested and
    /// timed against.
    pub fn without_winograd(mut self) -> Self {
        self.winograd = None;
        self
    }

    /// Side of layer 1's output (= conv 2's input) that yields a branch output of side `f`.
    fn pooled_input(&self, f: usize) -> usize {
        let c2 = if self.pool { 2 * f } else { f };
        c2 + self.conv2.k - 1
    }

    /// The branch on one single-channel `iw`×`ih` input (row-major) → channels-last features
    /// `[fh·fw, c2]` in `out`; returns (fw, fh).
    pub fn branch(
        &self,
        input: &[f32],
        iw: usize,
        ih: usize,
        out: &mut Vec<f32>,
        s: &mut HostScratch,
    ) -> (usize, usize) {
        let mut plan = Plan::default();
        self.plan_branch(iw, ih, &mut plan, &mut s.mask);
        self.branch_planned(input, &plan, out, s);
        (plan.fused.w, plan.fused.h)
    }

    /// The branch at the positions of `plan` → features `[fh·fw, c2]` in `out` (channels-last;
    /// positions outside `plan.fused` are left unspecified).
    pub fn branch_planned(&self, input: &[f32], plan: &Plan, out: &mut Vec<f32>, s: &mut HostScratch) {
        let mut act1 = std::mem::take(&mut s.act1);
        let p = self.pool;
        conv_stage(
            &self.conv1,
            input,
            plan.input.w,
            plan.conv1(p),
            &plan.act1,
            p,
            Act::Tanh,
            &mut act1,
            s,
        ); // [h1·w1, c1]
        conv_stage(
            &self.conv2,
            &act1,
            plan.act1.w,
            plan.conv2(p),
            &plan.fused,
            p,
            Act::Tanh,
            out,
            s,
        ); // [fh·fw, c2]
        s.act1 = act1;
    }

    /// The head on fused channels-last features `[fh·fw, C_f]` → one cost per score
    /// `[sh·sw]` (row-major) in `out`; returns (sw, sh).
    pub fn head(
        &self,
        fused: &[f32],
        fw: usize,
        fh: usize,
        cost: ScoreCost,
        out: &mut [f32],
        s: &mut HostScratch,
    ) -> (usize, usize) {
        let k = self.head1.k;
        let mut scores = Needed::default();
        scores.set(fw + 1 - k, fh + 1 - k, |_, _| true);
        self.head_planned(fused, fw, &scores, cost, out, s);
        (scores.w, scores.h)
    }

    /// The head at the positions of `scores` (of a `fw`-wide fused map) → costs in `out`
    /// `[sh·sw]`, `INFINITY` at the positions not computed.
    pub fn head_planned(
        &self,
        fused: &[f32],
        fw: usize,
        scores: &Needed,
        cost: ScoreCost,
        out: &mut [f32],
        s: &mut HostScratch,
    ) {
        let l1 = &self.head1;
        debug_assert_eq!(scores.w + l1.k - 1, fw);
        debug_assert!(out.len() >= scores.w * scores.h);
        if !scores.is_full() {
            out.fill(f32::INFINITY);
        }
        let (hc, kk) = (l1.cout, l1.rows());
        let mut rest = std::mem::take(&mut s.rest);
        rest.clear();
        match &self.winograd {
            Some(wino) => {
                // Head 1 by Winograd on the blocks that own a wanted score (a side shorter than
                // a block goes the im2col way below).
                let grid = self.block_grid(scores);
                let mut blocks = std::mem::take(&mut s.blocks);
                winograd_blocks(scores, grid, &mut blocks, &mut rest);
                let m = wino.block();
                let outputs = m * m;
                let per_chunk = wino.blocks_per_call();
                let mut positions = std::mem::take(&mut s.positions);
                for chunk in blocks.chunks(per_chunk) {
                    let rows = outputs * chunk.len();
                    grow(&mut s.block, rows * hc);
                    wino.conv_blocks(fused, fw, chunk, &mut s.block[..rows * hc], &mut s.winograd); // [m²·T, H]
                    // Keep the wanted scores each block owns, in place (a full plan keeps all
                    // but the overlap of the last blocks).
                    positions.clear();
                    for (i, &(x, y)) in chunk.iter().enumerate() {
                        for q in 0..outputs {
                            let (px, py) = (x as usize + q % m, y as usize + q / m);
                            let pos = py * scores.w + px;
                            let owned = grid.is_some_and(|g| g.owns((x as usize, y as usize), (px, py)));
                            if scores.mask[pos] && owned {
                                let (from, to) = (outputs * i + q, positions.len());
                                if from != to {
                                    s.block.copy_within(from * hc..(from + 1) * hc, to * hc);
                                }
                                positions.push(pos as u32);
                            }
                        }
                    }
                    self.head_rest(&positions, None, cost, out, s);
                }
                s.positions = positions;
                s.blocks = blocks;
            }
            None => rest.extend_from_slice(scores.positions()),
        }
        for chunk in rest.chunks(head_block_rows(kk, hc)) {
            let m = chunk.len();
            // Head 1: k×k convolution of the fused map, as im2col + GEMM.  // [M, H]
            grow(&mut s.block, m * hc);
            let run = contiguous(chunk);
            match run {
                Some(first) if l1.k == 1 => matmul(
                    &mut s.block[..m * hc],
                    &fused[first * kk..(first + m) * kk],
                    &l1.weight,
                    m,
                    kk,
                    hc,
                ),
                _ => {
                    grow(&mut s.cols, m * kk);
                    im2col(fused, fw, l1.cin, l1.k, scores.w, chunk, &mut s.cols[..m * kk]);
                    matmul(&mut s.block[..m * hc], &s.cols[..m * kk], &l1.weight, m, kk, hc);
                }
            }
            self.head_rest(chunk, run, cost, out, s);
        }
        s.rest = rest;
    }

    /// The head after layer 1's convolution: `s.block` holds it (no bias) for the scores at
    /// `positions` `[M, H]`; layer 1's bias and ReLU, layer 2, the logits and the cost of each
    /// → `out[position]` (`run`: the positions are the consecutive run from this one).
    fn head_rest(&self, positions: &[u32], run: Option<usize>, cost: ScoreCost, out: &mut [f32], s: &mut HostScratch) {
        let (l1, l2) = (&self.head1, &self.head2);
        let (m, hc) = (positions.len(), l1.cout);
        bias_act(&mut s.block[..m * hc], &l1.bias, Act::Relu);
        // Head 2: 1×1 convolution = matmul on the hidden rows.  // [M, H]
        grow(&mut s.hidden, m * l2.cout);
        matmul(
            &mut s.hidden[..m * l2.cout],
            &s.block[..m * hc],
            &l2.weight,
            m,
            hc,
            l2.cout,
        );
        bias_act(&mut s.hidden[..m * l2.cout], &l2.bias, Act::Relu);
        // Head 3: two logits per score, then the cost of log-softmax's "similar" entry.
        let hidden = &s.hidden[..m * l2.cout];
        match run {
            Some(first) => logits_to_cost(hidden, &self.head3, self.head3_bias, cost, &mut out[first..first + m]),
            None => {
                grow(&mut s.costs, m);
                logits_to_cost(hidden, &self.head3, self.head3_bias, cost, &mut s.costs[..m]);
                for (&pos, &c) in positions.iter().zip(&s.costs) {
                    out[pos as usize] = c;
                }
            }
        }
    }
}

/// Whether the block of `grid` at `origin` owns a position `scores` sets.
fn block_wanted(scores: &Needed, grid: &BlockGrid, (x, y): (usize, usize)) -> bool {
    let m = grid.m();
    (0..m).any(|dy| (0..m).any(|dx| scores.mask[(y + dy) * scores.w + x + dx] && grid.owns((x, y), (x + dx, y + dy))))
}

/// The Winograd blocks of `scores` that own a wanted score (top-left score, row-major) in
/// `blocks`; without a grid every wanted score goes to `rest` (im2col).
fn winograd_blocks(scores: &Needed, grid: Option<BlockGrid>, blocks: &mut Vec<(u32, u32)>, rest: &mut Vec<u32>) {
    blocks.clear();
    rest.clear();
    match grid {
        Some(grid) => blocks.extend(
            grid.blocks()
                .filter(|&b| block_wanted(scores, &grid, b))
                .map(|(x, y)| (x as u32, y as u32)),
        ),
        None => rest.extend_from_slice(scores.positions()),
    }
}

/// Makes `v` hold at least `n` values (keeps its allocation otherwise).
fn grow(v: &mut Vec<f32>, n: usize) {
    if v.len() < n {
        v.resize(n, 0.0);
    }
}

/// The first position when `positions` are consecutive (a dense run: results can be written in
/// place instead of scattered).
fn contiguous(positions: &[u32]) -> Option<usize> {
    let (&first, &last) = (positions.first()?, positions.last()?);
    (last - first + 1 == positions.len() as u32).then_some(first as usize)
}

/// One layer at the positions `conv` (convolution-output coordinates, `conv.w` wide): a valid
/// convolution of the channels-last map `[·, iw, cin]`, then (with `pool`) a 2×2 max-pool at
/// the positions `out_needed`, the bias and the activation → `out` `[out_needed.h·out_needed.w, cout]`.
/// Max-pool before bias and activation equals burn's order (conv + bias, pool, tanh): adding a
/// per-channel constant and tanh are both increasing, so they commute with the max.
#[allow(clippy::too_many_arguments)]
fn conv_stage(
    layer: &ConvLayer,
    input: &[f32],
    iw: usize,
    conv: &Needed,
    out_needed: &Needed,
    pool: bool,
    act: Act,
    out: &mut Vec<f32>,
    s: &mut HostScratch,
) {
    let (k, cin, cout) = (layer.k, layer.cin, layer.cout);
    let kk = layer.rows();
    debug_assert_eq!(conv.w, iw + 1 - k);
    out.resize(out_needed.w * out_needed.h * cout, 0.0); // the needed positions are written below
    let mut conv_out = std::mem::take(&mut s.conv);
    if pool {
        conv_out.resize(conv.w * conv.h * cout, 0.0); // [ch·cw, cout]
    }
    for chunk in conv.positions().chunks((BLOCK_FLOATS / kk).max(1)) {
        let m = chunk.len();
        grow(&mut s.cols, m * kk);
        im2col(input, iw, cin, k, conv.w, chunk, &mut s.cols[..m * kk]);
        let dst: &mut [f32] = match (pool, contiguous(chunk)) {
            (true, Some(first)) => &mut conv_out[first * cout..(first + m) * cout],
            (false, Some(first)) => &mut out[first * cout..(first + m) * cout],
            _ => {
                grow(&mut s.block, m * cout);
                &mut s.block[..m * cout]
            }
        };
        matmul(dst, &s.cols[..m * kk], &layer.weight, m, kk, cout); // [M, cout]
        if !pool {
            bias_act(dst, &layer.bias, act);
        }
        if contiguous(chunk).is_none() {
            let target: &mut [f32] = if pool { &mut conv_out } else { out };
            for (i, &pos) in chunk.iter().enumerate() {
                let pos = pos as usize;
                copy_row(
                    &mut target[pos * cout..(pos + 1) * cout],
                    &s.block[i * cout..(i + 1) * cout],
                );
            }
        }
    }
    if pool {
        // 2×2 max-pool at the needed outputs, a block at a time, then bias and activation.
        let ow = out_needed.w;
        for chunk in out_needed.positions().chunks(BLOCK_FLOATS / cout) {
            let m = chunk.len();
            grow(&mut s.block, m * cout);
            let block = &mut s.block[..m * cout];
            for (i, &q) in chunk.iter().enumerate() {
                let (x, y) = (2 * (q as usize % ow), 2 * (q as usize / ow));
                let at = |dx: usize, dy: usize| ((y + dy) * conv.w + x + dx) * cout;
                max4(
                    &conv_out[at(0, 0)..at(0, 0) + cout],
                    &conv_out[at(1, 0)..at(1, 0) + cout],
                    &conv_out[at(0, 1)..at(0, 1) + cout],
                    &conv_out[at(1, 1)..at(1, 1) + cout],
                    &mut block[i * cout..(i + 1) * cout],
                );
            }
            bias_act(block, &layer.bias, act);
            match contiguous(chunk) {
                Some(first) => out[first * cout..(first + m) * cout].copy_from_slice(block),
                None => {
                    for (i, &q) in chunk.iter().enumerate() {
                        let q = q as usize;
                        copy_row(&mut out[q * cout..(q + 1) * cout], &block[i * cout..(i + 1) * cout]);
                    }
                }
            }
        }
    }
    s.conv = conv_out;
}

/// `dst.copy_from_slice(src)` for one channel row, inlined for the common widths (scatters
/// and gathers copy millions of 16- or 32-float rows; a `memcpy` call each costs as much).
#[inline]
pub fn copy_row(dst: &mut [f32], src: &[f32]) {
    fn fixed<const N: usize>(dst: &mut [f32], src: &[f32]) {
        let d: &mut [f32; N] = dst.try_into().expect("row length");
        *d = src.try_into().expect("row length");
    }
    match dst.len() {
        16 => fixed::<16>(dst, src),
        32 => fixed::<32>(dst, src),
        64 => fixed::<64>(dst, src),
        _ => dst.copy_from_slice(src),
    }
}

/// im2col of a valid k×k convolution of the channels-last map `[·, iw, cin]` at `positions`
/// (y·ow + x in output coordinates): one row `[k·k·cin]` per position in (ky, kx, c) order,
/// each `ky` a contiguous run of `k·cin` input values. Short runs (the first layer's single
/// channel) and the common channel counts are copied with a compile-time length: a `memcpy`
/// call per run costs as much as the copy.
pub(crate) fn im2col(input: &[f32], iw: usize, cin: usize, k: usize, ow: usize, positions: &[u32], cols: &mut [f32]) {
    match k * cin {
        3 => im2col_runs::<3>(input, iw, cin, k, ow, positions, cols),
        5 => im2col_runs::<5>(input, iw, cin, k, ow, positions, cols),
        7 => im2col_runs::<7>(input, iw, cin, k, ow, positions, cols),
        // 5×5 over 8 channels (the tiny net).
        40 => im2col_runs::<40>(input, iw, cin, k, ow, positions, cols),
        // 5×5 over 16 channels, 3×3 and 5×5 over 32 (the shipped and the cpu_mix nets).
        80 => im2col_runs::<80>(input, iw, cin, k, ow, positions, cols),
        96 => im2col_runs::<96>(input, iw, cin, k, ow, positions, cols),
        160 => im2col_runs::<160>(input, iw, cin, k, ow, positions, cols),
        _ => im2col_runs::<0>(input, iw, cin, k, ow, positions, cols),
    }
}

/// [`im2col`] with runs of `R` values (`R = 0`: any length, copied by `copy_from_slice`).
fn im2col_runs<const R: usize>(
    input: &[f32],
    iw: usize,
    cin: usize,
    k: usize,
    ow: usize,
    positions: &[u32],
    cols: &mut [f32],
) {
    let run = k * cin;
    debug_assert!(R == 0 || R == run);
    let kk = k * run;
    debug_assert_eq!(cols.len(), positions.len() * kk);
    for (&pos, row) in positions.iter().zip(cols.chunks_exact_mut(kk)) {
        let (x, y) = (pos as usize % ow, pos as usize / ow);
        for (ky, dst) in row.chunks_exact_mut(run).enumerate() {
            let start = ((y + ky) * iw + x) * cin;
            let src = &input[start..start + run];
            if R == 0 {
                dst.copy_from_slice(src);
            } else {
                let d: &mut [f32; R] = dst.try_into().expect("run length");
                *d = src.try_into().expect("run length");
            }
        }
    }
}

/// `dst[m×n] = a[m×k] · b[k×n]`, all row-major and contiguous, on the calling thread (the
/// sweep runs one tile per thread; see the module docs).
pub(crate) fn matmul(dst: &mut [f32], a: &[f32], b: &[f32], m: usize, k: usize, n: usize) {
    matmul_strided(dst, a, (k, 1), b, (n, 1), m, k, n);
}

/// `dst[m×n] = A · B` on the calling thread, `dst` row-major and contiguous, A (m×k) and B (k×n)
/// read from `a` and `b` with the given (row, column) strides: (k, 1) is row-major, (1, m) the
/// transpose of a row-major k×m array, so transposed operands need no copy.
#[allow(clippy::too_many_arguments)]
pub(crate) fn matmul_strided(
    dst: &mut [f32],
    a: &[f32],
    (a_rs, a_cs): (usize, usize),
    b: &[f32],
    (b_rs, b_cs): (usize, usize),
    m: usize,
    k: usize,
    n: usize,
) {
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        dst[..m * n].fill(0.0);
        return;
    }
    assert!(
        dst.len() >= m * n && a.len() > (m - 1) * a_rs + (k - 1) * a_cs && b.len() > (k - 1) * b_rs + (n - 1) * b_cs,
        "matmul: operand too small"
    );
    // SAFETY: the largest offsets the strides address, (m−1)·a_rs + (k−1)·a_cs in `a`,
    // (k−1)·b_rs + (n−1)·b_cs in `b` and m·n − 1 in `dst` (column stride 1, row stride n), are
    // in bounds (asserted above); `dst` is a unique borrow, so it aliases neither input;
    // `read_dst = false`, so its old contents are never read.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            false,
            a.as_ptr(),
            a_cs as isize,
            a_rs as isize,
            b.as_ptr(),
            b_cs as isize,
            b_rs as isize,
            0.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// Elementwise max of the four conv outputs under one 2×2 pooling window (first maximum on
/// ties, as burn's max-pool; the values are equal then anyway).
#[inline]
fn max4(a: &[f32], b: &[f32], c: &[f32], d: &[f32], out: &mut [f32]) {
    for ((((o, &a), &b), &c), &d) in out.iter_mut().zip(a).zip(b).zip(c).zip(d) {
        *o = a.max(b).max(c).max(d);
    }
}

/// `x ← act(x + bias)` on rows `[·, C]`.
fn bias_act(x: &mut [f32], bias: &[f32], act: Act) {
    match act {
        Act::Tanh => bias_tanh_dispatch(x, bias),
        Act::Relu => bias_relu_dispatch(x, bias),
    }
}

crate::sweep::simd::multiversion!(pub(crate) fn bias_tanh_dispatch / bias_tanh_avx2 = bias_tanh_generic(x: &mut [f32], bias: &[f32]));
crate::sweep::simd::multiversion!(fn bias_relu_dispatch / bias_relu_avx2 = bias_relu_generic(x: &mut [f32], bias: &[f32]));

#[inline(always)]
fn bias_tanh_generic(x: &mut [f32], bias: &[f32]) {
    for row in x.chunks_exact_mut(bias.len()) {
        for (v, &b) in row.iter_mut().zip(bias) {
            *v = fast_tanh(*v + b);
        }
    }
}

#[inline(always)]
fn bias_relu_generic(x: &mut [f32], bias: &[f32]) {
    for row in x.chunks_exact_mut(bias.len()) {
        for (v, &b) in row.iter_mut().zip(bias) {
            *v = (*v + b).max(0.0);
        }
    }
}

/// Rows `[M, H]` of the last hidden layer → M costs: logits l = W₃·h + b₃, and the cost of
/// p(similar) = softmax(l)₁: −ln p = softplus(l₀ − l₁), 1 − p = σ(l₀ − l₁).
fn logits_to_cost(hidden: &[f32], w: &[f32], b: f32, cost: ScoreCost, out: &mut [f32]) {
    logits_dispatch(hidden, w, b, cost, out)
}

crate::sweep::simd::multiversion!(fn logits_dispatch / logits_avx2 = logits_generic(hidden: &[f32], w: &[f32], b: f32, cost: ScoreCost, out: &mut [f32]));

#[inline(always)]
fn logits_generic(hidden: &[f32], w: &[f32], b: f32, cost: ScoreCost, out: &mut [f32]) {
    let h = w.len();
    for (row, o) in hidden.chunks_exact(h).zip(out.iter_mut()) {
        // Two sets of 8 partial sums, so the dot product vectorises and its adds overlap.
        let (mut s0, mut s1) = ([0f32; 8], [0f32; 8]);
        let (pairs, rest) = (row.chunks_exact(16), row.len() % 16);
        for (r, a) in pairs.zip(w.chunks_exact(16)) {
            for i in 0..8 {
                s0[i] += r[i] * a[i];
                s1[i] += r[8 + i] * a[8 + i];
            }
        }
        let mut d = b + s0.iter().zip(&s1).map(|(x, y)| x + y).sum::<f32>();
        for i in h - rest..h {
            d += row[i] * w[i];
        }
        *o = match cost {
            ScoreCost::NegLog => d.max(0.0) + (-d.abs()).exp().ln_1p(),
            ScoreCost::OneMinus => 1.0 / (1.0 + (-d).exp()),
            ScoreCost::Margin => d,
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learned::backend::to_vec;
    use crate::learned::model::BranchConfig;
    use burn::tensor::activation::log_softmax;

    /// Host branch + head on random inputs equal burn's forward of the same parameters, for the
    /// pooled and the dense geometry and both fusions.
    #[test]
    fn host_forward_equals_burn_forward() {
        let device = Device::flex();
        device.seed(7);
        let pooled = MultiPatchNetConfig::new()
            .with_branch(BranchConfig::new().with_channels1(8).with_channels2(16))
            .with_head_channels(24)
            .with_views(3);
        let dense = MultiPatchNetConfig::new()
            .with_branch(
                BranchConfig::new()
                    .with_channels1(8)
                    .with_channels2(16)
                    .with_pool(false),
            )
            .with_head_channels(24)
            .with_head_kernel(3)
            .with_views(3);
        for (cfg, side) in [(pooled, 44usize), (dense, 23)] {
            for fusion in [Fusion::Mean, Fusion::Concat, Fusion::MeanVar] {
                let cfg = cfg.clone().with_fusion(fusion);
                let net = cfg.init(&device);
                let host = HostNet::new(&net, &cfg).unwrap();
                let x = Tensor::<4>::random(
                    [1, 3, side, side],
                    burn::tensor::Distribution::Normal(0.0, 1.0),
                    &device,
                );
                let logits = net.forward(x.clone()); // [1, 2, s, s]
                let [_, _, s, _] = logits.dims();
                let want: Vec<f32> = to_vec(log_softmax(logits, 1).narrow(1, 1, 1))
                    .unwrap()
                    .iter()
                    .map(|v| -v)
                    .collect();
                let xs = to_vec(x).unwrap();
                let mut scratch = HostScratch::default();
                let c2 = host.feature_channels();
                let mut feats = Vec::new();
                let (mut fw, mut fh) = (0, 0);
                for v in 0..3 {
                    let mut f = Vec::new();
                    (fw, fh) = host.branch(
                        &xs[v * side * side..(v + 1) * side * side],
                        side,
                        side,
                        &mut f,
                        &mut scratch,
                    );
                    feats.push(f);
                }
                assert_eq!(host.branch_output(side), fw);
                let fused: Vec<f32> = match fusion {
                    Fusion::Mean => (0..fw * fh * c2)
                        .map(|i| feats.iter().map(|f| f[i]).sum::<f32>() / 3.0)
                        .collect(),
                    Fusion::Concat => (0..fw * fh)
                        .flat_map(|p| feats.iter().flat_map(move |f| f[p * c2..(p + 1) * c2].to_vec()))
                        .collect(),
                    Fusion::MeanVar => (0..fw * fh)
                        .flat_map(|p| {
                            let feats = &feats;
                            let mean = move |i: usize| feats.iter().map(|f| f[p * c2 + i]).sum::<f32>() / 3.0;
                            let var = move |i: usize| {
                                feats.iter().map(|f| (f[p * c2 + i] - mean(i)).powi(2)).sum::<f32>() / 3.0
                            };
                            (0..c2).map(mean).chain((0..c2).map(var)).collect::<Vec<_>>()
                        })
                        .collect(),
                };
                let mut got = vec![0f32; s * s];
                assert_eq!(
                    host.head(&fused, fw, fh, ScoreCost::NegLog, &mut got, &mut scratch),
                    (s, s)
                );
                for (g, w) in got.iter().zip(&want) {
                    assert!((g - w).abs() < 1e-4, "{fusion} side {side}: {g} vs {w}");
                }
            }
        }
    }

    #[test]
    fn fast_tanh_is_close_to_tanh() {
        for i in -2000..=2000 {
            let x = i as f32 * 0.005;
            assert!((fast_tanh(x) - x.tanh()).abs() < 1e-6, "{x}");
        }
    }

    /// Single-thread rates of the host engine's pieces (run by hand: `cargo test --release
    /// --lib host_engine_rates -- --ignored --nocapture`).
    #[test]
    #[ignore]
    fn host_engine_rates() {
        // Thread CPU time, so that other processes on the machine do not count.
        #[repr(C)]
        struct Timespec {
            sec: i64,
            nsec: i64,
        }
        unsafe extern "C" {
            fn clock_gettime(clock: i32, ts: *mut Timespec) -> i32;
        }
        let cpu = || {
            let mut ts = Timespec { sec: 0, nsec: 0 };
            // SAFETY: `ts` is a valid, writable timespec; 3 = CLOCK_THREAD_CPUTIME_ID.
            unsafe { clock_gettime(3, &mut ts) };
            ts.sec as f64 + ts.nsec as f64 * 1e-9
        };
        let time = |f: &mut dyn FnMut()| {
            f();
            let t = cpu();
            for _ in 0..5 {
                f();
            }
            (cpu() - t) / 5.0
        };
        let n = 512;
        let a = vec![0.5f32; n * n];
        let b = vec![0.25f32; n * n];
        let mut c = vec![0f32; n * n];
        let t = time(&mut || matmul(&mut c, &a, &b, n, n, n));
        eprintln!("gemm {n}³ 1 thread: {:.1} GFLOP/s", 2.0 * (n as f64).powi(3) / t / 1e9);
        for (m, k, n) in [
            (455, 576, 128),
            (64, 64, 128),
            (128, 64, 128),
            (256, 64, 128),
            (455, 128, 128),
            (96, 64, 128),
        ] {
            let a = vec![0.5f32; m * k];
            let b = vec![0.25f32; k * n];
            let mut c = vec![0f32; m * n];
            let reps = 20;
            let t = time(&mut || {
                for _ in 0..reps {
                    matmul(&mut c, &a, &b, m, k, n)
                }
            });
            eprintln!(
                "gemm {m}×{k}×{n}: {:.1} GFLOP/s",
                2.0 * (m * k * n * reps) as f64 / t / 1e9
            );
        }
        let device = Device::flex();
        let dense = MultiPatchNetConfig::new()
            .with_branch(
                BranchConfig::new()
                    .with_channels1(16)
                    .with_channels2(32)
                    .with_pool(false),
            )
            .with_head_channels(128)
            .with_head_kernel(3)
            .with_fusion(Fusion::MeanVar);
        let pooled = MultiPatchNetConfig::new()
            .with_branch(BranchConfig::new().with_channels1(16).with_channels2(32))
            .with_head_channels(256);
        for (name, cfg) in [("dense 16/32/128", dense), ("pooled 16/32/256", pooled)] {
            let host = HostNet::new(&cfg.init(&device), &cfg).unwrap();
            let side = 128;
            let input: Vec<f32> = (0..side * side)
                .map(|i| ((i * 7919) % 251) as f32 / 125.0 - 1.0)
                .collect();
            let mut s = HostScratch::default();
            let mut f = Vec::new();
            let tb = time(&mut || {
                host.branch(&input, side, side, &mut f, &mut s);
            });
            let fw = host.branch_output(side);
            let sw = fw + 1 - cfg.head_kernel;
            if host.fusion() == Fusion::MeanVar {
                // [fw·fw, 2·c2]: the features and their squares, for the head's width.
                let c = host.feature_channels();
                f = f
                    .chunks(c)
                    .flat_map(|r| r.iter().copied().chain(r.iter().map(|v| v * v)))
                    .collect();
            }
            let mut out = vec![0f32; sw * sw];
            let th = time(&mut || {
                host.head(&f, fw, fw, ScoreCost::NegLog, &mut out, &mut s);
            });
            let direct = host.clone().without_winograd();
            let td = time(&mut || {
                direct.head(&f, fw, fw, ScoreCost::NegLog, &mut out, &mut s);
            });
            let bf = cfg.branch_flops(side);
            let hf = cfg.head_flops(sw, 5);
            eprintln!(
                "{name}: branch {:.2} ms ({:.1} GFLOP/s), head {:.2} ms ({:.1} GFLOP/s direct-count; \
                 Winograd {}), head by im2col {:.2} ms ({:.1} GFLOP/s)",
                tb * 1e3,
                bf / tb / 1e9,
                th * 1e3,
                hf / th / 1e9,
                host.uses_winograd(),
                td * 1e3,
                hf / td / 1e9
            );
        }
    }
}
