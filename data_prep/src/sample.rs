//! One training tuple, as stored in the sample index: which views, which reference pixel, which
//! depth, and whether that depth is the ground truth (positive) or a few planes off (negative;
//! the paper: 15, see `sampling`).
//! Patches are cut from it at training time, never stored.

/// Maximum number of source views one sample may name (9-view training = 8 sources).
pub const MAX_SOURCES: usize = 8;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SampleSpec {
    /// Index of the scene in the training config's scene list.
    pub scene: u16,
    /// Reference view index within that scene (reader order).
    pub reference: u16,
    /// Number of valid entries in `sources`.
    pub source_count: u8,
    /// Source view indices within that scene.
    pub sources: [u16; MAX_SOURCES],
    /// Reference pixel (pixel-centre convention) at the scene's training resolution.
    pub x: f32,
    pub y: f32,
    /// Depth (reference camera z) of the plane the tuple is cut at.
    pub depth: f32,
    /// 1 = positive (GT depth), 0 = negative.
    pub label: u8,
}

impl SampleSpec {
    pub fn sources(&self) -> &[u16] {
        &self.sources[..self.source_count as usize]
    }
}
