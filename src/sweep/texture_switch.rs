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

use crate::error::{Error, Result};
use crate::sweep::cost_filter::CostFilter;
use crate::sweep::winner::WinnerMaps;

/// A pixel's winner counts as distinctive from this distinctiveness on.
pub const DISTINCT_PIXEL: f32 = 0.3;

/// `--textured-scene-share`'s default: a scene is textured from this share (%) of distinctive
/// pixels on (chosen on the Middlebury validation scenes, see the module's text).
pub const TEXTURED_SHARE: f32 = 79.0;

/// `--textured-scene-filter F --textured-scene-share S`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TexturedScene {
    /// The filter textured scenes get.
    pub filter: CostFilter,
    /// Share of distinctive pixels (%, 0–100) from which a scene counts as textured.
    pub min_share: f32,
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

    /// Decides from the textured filter's winners.
    pub fn choose(&self, textured: &WinnerMaps) -> SceneChoice {
        let share = distinct_share(textured);
        SceneChoice {
            share,
            textured: share >= self.min_share,
        }
    }
}

/// Share (%) of all pixels whose winner has a depth and a distinctiveness ≥ [`DISTINCT_PIXEL`].
pub fn distinct_share(maps: &WinnerMaps) -> f32 {
    let n = maps.plane.len();
    if n == 0 {
        return 0.0;
    }
    let distinct = maps
        .plane
        .iter()
        .zip(&maps.distinctiveness)
        .filter(|(p, d)| p.is_finite() && **d >= DISTINCT_PIXEL)
        .count();
    100.0 * distinct as f32 / n as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sweep::winner::RunningWinner;

    #[test]
    fn the_share_of_clear_minima_decides() {
        // Pixel 0: one clear minimum; pixel 1: two equal minima; pixel 2: flat.
        let curves = [[0.9, 0.1, 0.9, 0.9, 0.9], [0.9, 0.1, 0.9, 0.1, 0.9], [0.5; 5]];
        let vol: Vec<f32> = (0..5).flat_map(|p| curves.iter().map(move |c| c[p])).collect();
        let mut w = RunningWinner::new(3, 5);
        w.fold(&vol);
        let maps = w.finish(false);
        assert!((distinct_share(&maps) - 100.0 / 3.0).abs() < 1e-4);
        let switch = |min_share| TexturedScene {
            filter: CostFilter {
                size: 5,
                guided_eps: None,
            },
            min_share,
        };
        assert!(switch(30.0).choose(&maps).textured);
        assert!(!switch(40.0).choose(&maps).textured);
        let primary = CostFilter {
            size: 15,
            guided_eps: Some(16.0),
        };
        assert!(switch(79.0).validate(primary).is_ok());
        assert!(switch(120.0).validate(primary).is_err());
        assert!(
            TexturedScene {
                filter: primary,
                min_share: 79.0
            }
            .validate(primary)
            .is_err()
        );
    }
}
