//! The loss/accuracy curve image of a run (`curves.png`), drawn directly with `image` (no
//! plotting dependency): top panel loss (train blue, validation red, log-free linear axis from
//! 0), bottom panel accuracy (same colours, 50 % chance line grey, axis 0.4–1.0). Light grid
//! lines every tenth of each axis; the x axis is the iteration from 0 to the last logged step.

use crate::error::{Error, Result};
use crate::learned::checkpoint::LogRow;
use image::{Rgb, RgbImage};
use std::path::Path;

const W: u32 = 800;
const PANEL_H: u32 = 300;
const MARGIN: u32 = 20;
const TRAIN: Rgb<u8> = Rgb([40, 90, 200]);
const VAL: Rgb<u8> = Rgb([210, 40, 40]);
const GRID: Rgb<u8> = Rgb([225, 225, 225]);
const AXIS: Rgb<u8> = Rgb([90, 90, 90]);
const CHANCE: Rgb<u8> = Rgb([160, 160, 160]);

struct Panel {
    top: u32,
    y_min: f64,
    y_max: f64,
    x_max: f64,
}

impl Panel {
    fn to_px(&self, x: f64, y: f64) -> (f64, f64) {
        let inner_w = (W - 2 * MARGIN) as f64;
        let inner_h = (PANEL_H - 2 * MARGIN) as f64;
        let px = MARGIN as f64 + x / self.x_max.max(1.0) * inner_w;
        let t = ((y - self.y_min) / (self.y_max - self.y_min)).clamp(0.0, 1.0);
        let py = (self.top + PANEL_H - MARGIN) as f64 - t * inner_h;
        (px, py)
    }

    fn frame(&self, img: &mut RgbImage) {
        for i in 0..=10 {
            let f = i as f64 / 10.0;
            let (x, _) = self.to_px(f * self.x_max.max(1.0), self.y_min);
            let (_, y) = self.to_px(0.0, self.y_min + f * (self.y_max - self.y_min));
            let colour = if i == 0 || i == 10 { AXIS } else { GRID };
            line(
                img,
                (x, (self.top + MARGIN) as f64),
                (x, (self.top + PANEL_H - MARGIN) as f64),
                colour,
            );
            line(img, (MARGIN as f64, y), ((W - MARGIN) as f64, y), colour);
        }
    }

    fn series(&self, img: &mut RgbImage, pts: &[(f64, f64)], colour: Rgb<u8>) {
        for w in pts.windows(2) {
            line(img, self.to_px(w[0].0, w[0].1), self.to_px(w[1].0, w[1].1), colour);
        }
        for &(x, y) in pts {
            let (px, py) = self.to_px(x, y);
            for (dx, dy) in [(0, 0), (1, 0), (0, 1), (-1, 0), (0, -1)] {
                put(img, px as i64 + dx, py as i64 + dy, colour);
            }
        }
    }
}

fn put(img: &mut RgbImage, x: i64, y: i64, c: Rgb<u8>) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, c);
    }
}

fn line(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), c: Rgb<u8>) {
    let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
    for i in 0..=n {
        let t = i as f64 / n as f64;
        put(
            img,
            (a.0 + t * (b.0 - a.0)).round() as i64,
            (a.1 + t * (b.1 - a.1)).round() as i64,
            c,
        );
    }
}

/// Renders the curves of `rows` (empty rows give empty axes).
pub fn render(rows: &[LogRow]) -> RgbImage {
    let mut img = RgbImage::from_pixel(W, 2 * PANEL_H, Rgb([255, 255, 255]));
    let x_max = rows.last().map(|r| r.step as f64).unwrap_or(1.0);
    let finite = |v: f64| v.is_finite();
    let loss_max = rows
        .iter()
        .flat_map(|r| [r.train_loss, r.val_loss])
        .filter(|v| finite(*v))
        .fold(0.0f64, f64::max)
        .max(0.75);
    let loss = Panel {
        top: 0,
        y_min: 0.0,
        y_max: loss_max * 1.05,
        x_max,
    };
    let acc = Panel {
        top: PANEL_H,
        y_min: 0.4,
        y_max: 1.0,
        x_max,
    };
    loss.frame(&mut img);
    acc.frame(&mut img);
    line(&mut img, acc.to_px(0.0, 0.5), acc.to_px(x_max, 0.5), CHANCE);
    let pick = |f: &dyn Fn(&LogRow) -> f64| -> Vec<(f64, f64)> {
        rows.iter()
            .map(|r| (r.step as f64, f(r)))
            .filter(|p| p.1.is_finite())
            .collect()
    };
    loss.series(&mut img, &pick(&|r| r.train_loss), TRAIN);
    loss.series(&mut img, &pick(&|r| r.val_loss), VAL);
    acc.series(&mut img, &pick(&|r| r.train_accuracy), TRAIN);
    acc.series(&mut img, &pick(&|r| r.val_accuracy), VAL);
    img
}

/// Writes `curves.png` atomically.
pub fn write_curves(path: &Path, rows: &[LogRow]) -> Result<()> {
    let img = render(rows);
    let mut buf = std::io::Cursor::new(Vec::new());
    img.write_to(&mut buf, image::ImageFormat::Png)
        .map_err(|e| Error::image(path, e))?;
    crate::io::atomic::write_bytes_atomic(path, buf.get_ref())
}

/// The CSV log (`log.csv`): one row per logging window; empty cells where a value does not
/// exist (validation not run in that window; no training before step 0).
pub fn write_log_csv(path: &Path, rows: &[LogRow]) -> Result<()> {
    let mut s = String::from("step,learning_rate,train_loss,train_accuracy,val_loss,val_accuracy,samples_per_second\n");
    let opt = |v: f64| {
        if v.is_finite() {
            format!("{v:.6}")
        } else {
            String::new()
        }
    };
    for r in rows {
        s.push_str(&format!(
            "{},{:e},{},{},{},{},{}\n",
            r.step,
            r.learning_rate,
            opt(r.train_loss),
            opt(r.train_accuracy),
            opt(r.val_loss),
            opt(r.val_accuracy),
            if r.samples_per_second.is_finite() {
                format!("{:.1}", r.samples_per_second)
            } else {
                String::new()
            }
        ));
    }
    crate::io::atomic::write_bytes_atomic(path, s.as_bytes())
}
