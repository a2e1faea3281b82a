//! Beyond the paper: the scene picks its cost filter from its own cost curves
//! (`--textured-scene-filter F --textured-scene-share S`).
//!
//! The sweep folds every plane twice: once through its cost filter (`--box-filter N`, box or
//! guided) and once through the textured-scene filter F (e.g. a 5×5 box). If the F winner is
//! distinctive ([`crate::sweep::winner`], (c₂ₘ − c₁)/(c̄ − c₁) ≥ [`DISTINCT_PIXEL`]) on at
//! least S % of the pixels, the scene is textured enough for F's small support and the depth
//! map is F's; otherwise it is the large filter's.
//!
//! Why: the best support depends on the scene. On textured Middlebury scenes a 5×5 box beats
//! the 15×15 guided filter (Cloth1 bad-2 0.69 against 3.59 %, Wood1 6.73 / 7.72, Bowling2
//! 9.07 / 11.80), on weakly textured ones the other way round (Plastic 38.75 / 20.53, Midd1
//! 38.35 / 20.97, Lampshade2 16.82 / 11.32): one filter for all makes one kind pay. The share
//! of distinctive pixels orders these validation scenes the same way (Plastic 49 %, Midd1 55,
//! Monopoly 70, Lampshade2 74, Lampshade1 74 | Bowling2 83, Wood1 88, Baby1 91, Cloth1 97).
//! It is read off the costs, not the grey levels: the grey-level texture rule of
//! `--textured-box` did not predict the better box. Per pixel the same test did not help
//! (validation sum 34.79 → 34.40 at best): the choice is the scene's.
//!
//! With `--textured-scene-skip-clipped` (the stills preset) clipped pixels (grey ≥
//! [`CLIPPED_HIGH`] or ≤ [`CLIPPED_LOW`], [`counted_pixels`]) do not count: they measured
//! nothing, so no filter can match them, and they say nothing about the scene's texture. DTU's
//! white backdrop is 40–44 % of a view's pixels at 255 (no GT there); it made scan 24 read as
//! weakly textured (61.8 %; 90.6 % without them). The Middlebury validation and held-out views
//! have no clipped pixel, so the stills preset's choices there are unchanged. The video preset
//! counts every pixel: its 79 % was set on frames whose black borders (HoloLens: 0–11 % of a
//! frame at 0) counted, and no validation frame lies where skipping them would move it.

use crate::error::{Error, Result};
use crate::gray_image::GrayImage;
use crate::sweep::cost_filter::CostFilter;
use crate::sweep::winner::WinnerMaps;

/// A pixel's winner counts as distinctive from this distinctiveness on.
pub const DISTINCT_PIXEL: f32 = 0.3;

/// `--textured-scene-share`'s default: a scene is textured from this share (%) of distinctive
/// pixels on (chosen on the Middlebury validation scenes, see the module's text).
pub const TEXTURED_SHARE: f32 = 79.0;

/// Grey levels from which a pixel counts as clipped white (the 0–255 scale of [`GrayImage`]).
pub const CLIPPED_HIGH: f32 = 254.0;
/// Grey levels up to which a pixel counts as clipped black.
pub const CLIPPED_LOW: f32 = 1.0;

/// The pixels a texture test counts: those not clipped (module docs).
pub fn counted_pixels(image: &GrayImage) -> Vec<bool> {
    image
        .data
        .iter()
        .map(|&g| g > CLIPPED_LOW && g < CLIPPED_HIGH)
        .collect()
}

/// `--textured-scene-filter F --textured-scene-share S`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TexturedScene {
    /// The filter textured scenes get.
    pub filter: CostFilter,
    /// Share of distinctive pixels (%, 0–100) from which a scene counts as textured.
    pub min_share: f32,
    /// `--textured-scene-skip-clipped`: the share over the pixels that are not clipped
    /// ([`counted_pixels`]), for this test and `--sgm …,refine:R`'s; else over all pixels.
    pub skip_clipped: bool,
}

/// What a texture test found for one depth map: the switch's (on the textured filter's
/// winners), or `--sgm …,refine:R`'s (on the winners before SGM).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SceneChoice {
    /// Share (%) of the pixels whose tested winner is distinctive.
    pub share: f32,
    /// Whether the share reaches the textured-scene share: the switch then takes the textured
    /// filter's map, the refinement refines the map.
    pub textured: bool,
}

impl TexturedScene {
    pub fn validate(&self, primary: CostFilter) -> Result<()> {
        if !(0.0..=100.0).contains(&self.min_share) {
            return Err(Error::config(format!(
                "--textured-scene-share must be a percentage in [0, 100], got {}",
                self.min_share
            )));
        }
        if self.filter == primary {
            return Err(Error::config(format!(
                "--textured-scene-filter {} is the sweep's own filter; name a different one",
                self.filter
            )));
        }
        Ok(())
    }

    /// Decides from the textured filter's winners, over the `counted` pixels.
    pub fn choose(&self, textured: &WinnerMaps, counted: &[bool]) -> SceneChoice {
        SceneChoice::at(distinct_share(textured, counted), self.min_share)
    }
}

impl SceneChoice {
    /// A share and whether it reaches `min_share`.
    pub fn at(share: f32, min_share: f32) -> SceneChoice {
        SceneChoice {
            share,
            textured: share >= min_share,
        }
    }
}

/// Share (%) of the `counted` pixels whose winner has a depth and a distinctiveness ≥
/// [`DISTINCT_PIXEL`]; 0 where none is counted.
pub fn distinct_share(maps: &WinnerMaps, counted: &[bool]) -> f32 {
    let (mut n, mut distinct) = (0usize, 0usize);
    for ((p, d), _) in maps
        .plane
        .iter()
        .zip(&maps.distinctiveness)
        .zip(counted)
        .filter(|(_, c)| **c)
    {
        n += 1;
        if p.is_finite() && *d >= DISTINCT_PIXEL {
            distinct += 1;
        }
    }
    if n == 0 {
        return 0.0;
    }
    100.0 * distinct as f32 / n as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sweep::winner::RunningWinner;

    #[test]
    fn clipped_pixels_are_not_counted() {
        let image = GrayImage {
            width: 5,
            height: 1,
            data: vec![0.0, 1.0, 1.5, 253.9, 255.0],
        };
        assert_eq!(counted_pixels(&image), vec![false, false, true, true, false]);
    }

    #[test]
    fn the_share_of_clear_minima_decides() {
        // Pixel 0: one clear minimum; pixel 1: two equal minima; pixel 2: flat.
        let curves = [[0.9, 0.1, 0.9, 0.9, 0.9], [0.9, 0.1, 0.9, 0.1, 0.9], [0.5; 5]];
        let vol: Vec<f32> = (0..5).flat_map(|p| curves.iter().map(move |c| c[p])).collect();
        let mut w = RunningWinner::new(3, 5);
        w.fold(&vol);
        let maps = w.finish(false);
        let all = [true; 3];
        assert!((distinct_share(&maps, &all) - 100.0 / 3.0).abs() < 1e-4);
        // A pixel that is not counted (clipped) is out of both the count and the total.
        assert!((distinct_share(&maps, &[true, false, true]) - 50.0).abs() < 1e-4);
        assert!((distinct_share(&maps, &[false, true, true])).abs() < 1e-4);
        assert_eq!(distinct_share(&maps, &[false; 3]), 0.0);
        let switch = |min_share| TexturedScene {
            filter: CostFilter {
                size: 5,
                guided_eps: None,
            },
            min_share,
            skip_clipped: false,
        };
        assert!(switch(30.0).choose(&maps, &all).textured);
        assert!(!switch(40.0).choose(&maps, &all).textured);
        assert!(switch(40.0).choose(&maps, &[true, false, true]).textured);
        let primary = CostFilter {
            size: 15,
            guided_eps: Some(16.0),
        };
        assert!(switch(79.0).validate(primary).is_ok());
        assert!(switch(120.0).validate(primary).is_err());
        assert!(
            TexturedScene {
                filter: primary,
                min_share: 79.0,
                skip_clipped: false,
            }
            .validate(primary)
            .is_err()
        );
    }
}
