//! Side-by-side figures like the paper's Fig. 4–6: labelled panels (reference image, GT depth,
//! each similarity's depth and error maps) on a grid, with the error colour legend (log-scaled
//! jet, dark blue = 0, dark red at the threshold; [`crate::output::error_png`]).

use crate::error::{Error, Result};
use crate::output::colormap::jet;
use crate::output::error_png::log_error_scale;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// One labelled image.
pub struct Panel {
    pub image: image::RgbImage,
    pub label: String,
}

/// The error legend: threshold and unit of the error maps.
pub struct ErrorLegend {
    pub threshold: f64,
    pub unit: String,
}

const LABEL_H: u32 = 24;
const GAP: u32 = 6;
const LEGEND_H: u32 = 54;
/// Room left of the legend bar for its label, and right of it for the last tick (13 px text).
const LEGEND_LABEL_W: u32 = 200;
const LEGEND_TICK_W: u32 = 40;

/// Composes `panels` row by row, `columns` per row (each cell as large as the largest panel),
/// with `title` on top and the legend, if any, at the bottom.
pub fn compose(panels: &[Panel], columns: usize, title: &str, legend: Option<&ErrorLegend>) -> Result<image::RgbImage> {
    if panels.is_empty() || columns == 0 {
        return Err(Error::config("a figure needs at least one panel and one column"));
    }
    crate::learned::curves::ensure_font().map_err(Error::config)?;
    let cw = panels.iter().map(|p| p.image.width()).max().unwrap_or(1);
    let ch = panels.iter().map(|p| p.image.height()).max().unwrap_or(1);
    let cols = columns.min(panels.len()) as u32;
    let rows = panels.len().div_ceil(columns) as u32;
    let width = cols * (cw + GAP) + GAP;
    let top = LABEL_H + GAP;
    let height = top + rows * (ch + LABEL_H + GAP) + GAP + if legend.is_some() { LEGEND_H } else { 0 };
    let mut buf = vec![255u8; (width * height * 3) as usize];
    {
        let err = |e: &dyn std::fmt::Display| Error::config(format!("drawing the figure: {e}"));
        let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
        let font: TextStyle = (crate::learned::curves::FONT_NAME, 16).into();
        root.draw(&Text::new(
            title.to_string(),
            ((width / 2) as i32, (LABEL_H / 2 + 2) as i32),
            font.color(&BLACK).pos(Pos::new(HPos::Center, VPos::Center)),
        ))
        .map_err(|e| err(&e))?;
        for (i, p) in panels.iter().enumerate() {
            let (c, r) = ((i as u32) % cols, (i as u32) / cols);
            let x0 = GAP + c * (cw + GAP);
            let y0 = top + r * (ch + LABEL_H + GAP);
            root.draw(&Text::new(
                p.label.clone(),
                ((x0 + cw / 2) as i32, (y0 + LABEL_H / 2) as i32),
                font.color(&BLACK).pos(Pos::new(HPos::Center, VPos::Center)),
            ))
            .map_err(|e| err(&e))?;
            let (ox, oy) = (x0 + (cw - p.image.width()) / 2, y0 + LABEL_H);
            for (x, y, px) in p.image.enumerate_pixels() {
                root.draw_pixel(((ox + x) as i32, (oy + y) as i32), &RGBColor(px.0[0], px.0[1], px.0[2]))
                    .map_err(|e| err(&e))?;
            }
        }
        if let Some(l) = legend {
            // A log-scaled bar with ticks at 0, thr/10, thr/2 and thr; room on its left for the
            // label and on its right for the last tick, so a two-column figure of 320-pixel
            // panels (video at half resolution) does not clip them.
            let (label_w, tick_w) = (LEGEND_LABEL_W, LEGEND_TICK_W);
            let bar_w = width.saturating_sub(label_w + tick_w).clamp(1, 600);
            let bx = label_w + width.saturating_sub(label_w + tick_w + bar_w) / 2;
            let by = height - LEGEND_H + 4;
            for x in 0..bar_w {
                let e = l.threshold * x as f64 / (bar_w - 1).max(1) as f64;
                let [r, g, b] = jet(log_error_scale(e, l.threshold));
                root.draw(&Rectangle::new(
                    [
                        (bx as i32 + x as i32, by as i32),
                        (bx as i32 + x as i32 + 1, by as i32 + 14),
                    ],
                    RGBColor(r, g, b).filled(),
                ))
                .map_err(|e| err(&e))?;
            }
            let small: TextStyle = (crate::learned::curves::FONT_NAME, 13).into();
            for f in [0.0, 0.1, 0.5, 1.0] {
                let x = bx as f64 + f * (bar_w - 1) as f64;
                let text = format!("{} {}", tick_label(l.threshold * f), l.unit);
                root.draw(&Text::new(
                    if f == 1.0 { format!("≥ {text}") } else { text },
                    (x as i32, by as i32 + 28),
                    small.color(&BLACK).pos(Pos::new(HPos::Center, VPos::Center)),
                ))
                .map_err(|e| err(&e))?;
            }
            root.draw(&Text::new(
                "|depth − GT| (white: no GT)".to_string(),
                (bx as i32 - 8, by as i32 + 7),
                small.color(&BLACK).pos(Pos::new(HPos::Right, VPos::Center)),
            ))
            .map_err(|e| err(&e))?;
        }
        root.present().map_err(|e| err(&e))?;
    }
    image::RgbImage::from_raw(width, height, buf).ok_or_else(|| Error::config("figure buffer has the wrong size"))
}

/// A legend tick: at most 4 decimals, trailing zeros dropped (0.2 × 0.1 is
/// 0.020000000000000004 in floating point; the legend says 0.02).
fn tick_label(v: f64) -> String {
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s.is_empty() || s == "-" {
        "0".to_string()
    } else {
        s.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn legend_ticks_are_short() {
        assert_eq!(tick_label(0.2 * 0.1), "0.02");
        assert_eq!(tick_label(20.0), "20");
        assert_eq!(tick_label(0.0), "0");
        assert_eq!(tick_label(2.5), "2.5");
    }

    #[test]
    fn panels_are_laid_out_on_the_grid_with_the_legend_below() {
        let panel = |w, h, v| Panel {
            image: image::RgbImage::from_pixel(w, h, image::Rgb([v, 0, 0])),
            label: format!("p{v}"),
        };
        let panels = [panel(40, 30, 10), panel(20, 30, 20), panel(40, 20, 30)];
        let plain = compose(&panels, 2, "t", None).unwrap();
        assert_eq!(plain.width(), 2 * (40 + GAP) + GAP);
        assert_eq!(plain.height(), LABEL_H + GAP + 2 * (30 + LABEL_H + GAP) + GAP);
        // The first panel's pixels land in the first cell, under its label.
        assert_eq!(plain.get_pixel(GAP + 5, LABEL_H + GAP + LABEL_H + 5).0, [10, 0, 0]);
        let legend = ErrorLegend {
            threshold: 20.0,
            unit: "mm".into(),
        };
        let with = compose(&panels, 2, "t", Some(&legend)).unwrap();
        assert_eq!(with.height(), plain.height() + LEGEND_H);
        assert!(compose(&[], 2, "t", None).is_err());
    }
}
