//! The training log as files in the run folder: `log.csv` and the curve image `curves.png`.
//!
//! `curves.png` (drawn with `plotters`, text in the bundled DejaVu Sans, see `assets/`) has two
//! panels against samples seen (iteration × batch size): the cross-entropy loss and the
//! classification accuracy in %, each with the training (blue line, the mean of each logging
//! window) and validation (red line with dots) curves, a legend, and a grey 50 % chance line in
//! the accuracy panel. The axes follow the data, so the early plateau at ln 2 ≈ 0.693 and small
//! gains stay visible.

use crate::error::{Error, Result};
use crate::learned::checkpoint::LogRow;
use image::RgbImage;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;
use std::sync::OnceLock;

/// Image size of `curves.png`.
pub const WIDTH: u32 = 1000;
pub const HEIGHT: u32 = 800;
/// Height of the title band above the two panels: the title, then the legend on its own line
/// (on one line a long run name ran into the legend).
pub const TITLE_H: u32 = 68;
pub(crate) const FONT_NAME: &str = "sans-serif";
const FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

const TRAIN: RGBColor = RGBColor(40, 90, 200);
const VAL: RGBColor = RGBColor(210, 40, 40);
const CHANCE: RGBColor = RGBColor(150, 150, 150);
const LR_MARK: RGBColor = RGBColor(120, 120, 120);

/// The legend in the title band's second line: one entry per curve kind, right-aligned.
fn draw_legend<DB: DrawingBackend>(area: &DrawingArea<DB, plotters::coord::Shift>) -> std::result::Result<(), String> {
    let err = |e: &dyn std::fmt::Display| format!("drawing the legend: {e}");
    let font: TextStyle = (FONT_NAME, 15).into();
    let entries = [
        ("training (mean of each logging window)", TRAIN, false),
        ("validation (scenes never trained on)", VAL, true),
        ("chance (50 %)", CHANCE, false),
    ];
    let (w, h) = area.dim_in_pixel();
    let y = h as i32 - 14;
    let mut x = w as i32 - 16;
    for (text, colour, dot) in entries.iter().rev() {
        let (tw, _) = area.estimate_text_size(text, &font).map_err(|e| err(&e))?;
        x -= tw as i32;
        area.draw(&Text::new(
            *text,
            (x, y),
            font.color(&BLACK).pos(Pos::new(HPos::Left, VPos::Center)),
        ))
        .map_err(|e| err(&e))?;
        x -= 30;
        area.draw(&PathElement::new([(x, y), (x + 24, y)], colour.stroke_width(2)))
            .map_err(|e| err(&e))?;
        if *dot {
            area.draw(&Circle::new((x + 12, y), 4, colour.filled()))
                .map_err(|e| err(&e))?;
        }
        x -= 22;
    }
    Ok(())
}

/// Registers the bundled font under plotters' "sans-serif" once per process.
pub(crate) fn ensure_font() -> std::result::Result<(), String> {
    static DONE: OnceLock<std::result::Result<(), String>> = OnceLock::new();
    DONE.get_or_init(|| {
        plotters::style::register_font(FONT_NAME, FontStyle::Normal, FONT)
            .map_err(|_| "the bundled font assets/DejaVuSans.ttf is not a valid TrueType font".to_string())
    })
    .clone()
}

/// "0", "512", "12k", "1.5M": short tick labels for sample counts.
fn si(v: f64) -> String {
    let a = v.abs();
    let (x, suffix) = if a >= 1e9 {
        (v / 1e9, "G")
    } else if a >= 1e6 {
        (v / 1e6, "M")
    } else if a >= 1e3 {
        (v / 1e3, "k")
    } else {
        (v, "")
    };
    let s = format!("{x:.2}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    format!("{s}{suffix}")
}

/// A y range holding every finite value of `values` with 5 % head room, falling back to
/// `default` when there is none; never narrower than `min_span`, clamped to `bounds`.
fn y_range(values: impl Iterator<Item = f64>, default: (f64, f64), min_span: f64, bounds: (f64, f64)) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if !lo.is_finite() {
        return default;
    }
    let mid = 0.5 * (lo + hi);
    let half = (0.5 * (hi - lo) * 1.1).max(0.5 * min_span);
    let (mut lo, mut hi) = (mid - half, mid + half);
    if lo < bounds.0 {
        hi = (hi + bounds.0 - lo).min(bounds.1);
        lo = bounds.0;
    }
    if hi > bounds.1 {
        lo = (lo - (hi - bounds.1)).max(bounds.0);
        hi = bounds.1;
    }
    (lo, hi)
}

type Points = Vec<(f64, f64)>;

/// One panel: title, axis names, y range and the two series (plus an optional chance level).
struct Panel<'a> {
    caption: &'a str,
    y_desc: &'a str,
    y: (f64, f64),
    train: Points,
    val: Points,
    chance: Option<f64>,
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    p: &Panel,
    x_max: f64,
    x_desc: &str,
    lr_changes: &[(f64, f64)],
) -> std::result::Result<(), String> {
    let err = |e: &dyn std::fmt::Display| format!("drawing the {} panel: {e}", p.caption);
    let mut chart = ChartBuilder::on(area)
        .margin(12)
        .margin_right(28)
        .caption(p.caption, (FONT_NAME, 20))
        .x_label_area_size(48)
        .y_label_area_size(72)
        .build_cartesian_2d(0.0..x_max, p.y.0..p.y.1)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(p.y_desc)
        .x_labels(10)
        .y_labels(8)
        .x_label_formatter(&|v| si(*v))
        .y_label_formatter(&|v| {
            let step = (p.y.1 - p.y.0) / 8.0;
            let decimals = (-step.log10()).ceil().clamp(0.0, 4.0) as usize;
            format!("{v:.decimals$}")
        })
        .label_style((FONT_NAME, 15))
        .axis_desc_style((FONT_NAME, 16))
        .bold_line_style(RGBColor(215, 215, 215))
        .light_line_style(RGBColor(245, 245, 245))
        .draw()
        .map_err(|e| err(&e))?;
    for &(x, lr) in lr_changes {
        chart
            .draw_series(LineSeries::new([(x, p.y.0), (x, p.y.1)], LR_MARK.stroke_width(1)))
            .map_err(|e| err(&e))?;
        chart
            .draw_series([Text::new(
                format!("learning rate → {} ", short_rate(lr)),
                (x, p.y.1 - 0.02 * (p.y.1 - p.y.0)),
                (FONT_NAME, 13)
                    .into_font()
                    .color(&LR_MARK)
                    .pos(Pos::new(HPos::Right, VPos::Top)),
            )])
            .map_err(|e| err(&e))?;
    }
    if let Some(c) = p.chance
        && c > p.y.0
        && c < p.y.1
    {
        chart
            .draw_series(LineSeries::new([(0.0, c), (x_max, c)], CHANCE.stroke_width(1)))
            .map_err(|e| err(&e))?;
    }
    chart
        .draw_series(LineSeries::new(p.train.iter().copied(), TRAIN.stroke_width(2)))
        .map_err(|e| err(&e))?;
    chart
        .draw_series(LineSeries::new(p.val.iter().copied(), VAL.stroke_width(2)))
        .map_err(|e| err(&e))?;
    chart
        .draw_series(p.val.iter().map(|&pt| Circle::new(pt, 4, VAL.filled())))
        .map_err(|e| err(&e))?;
    if p.train.is_empty() && p.val.is_empty() {
        let (w, h) = area.dim_in_pixel();
        area.draw(&Text::new(
            "no values logged yet",
            (w as i32 / 2, h as i32 / 2),
            (FONT_NAME, 18)
                .into_font()
                .color(&CHANCE)
                .pos(Pos::new(HPos::Center, VPos::Center)),
        ))
        .map_err(|e| err(&e))?;
    }
    Ok(())
}

/// What the two panels' y axes measure: the multi-patch network's cross-entropy and tuple
/// accuracy, or the learned descriptor's contrastive loss and pair accuracy.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CurveLabels {
    pub loss: &'static str,
    pub accuracy: &'static str,
}

impl CurveLabels {
    /// The multi-patch network (`learned::training`).
    pub const CROSS_ENTROPY: CurveLabels = CurveLabels {
        loss: "softmax cross-entropy (nats)",
        accuracy: "correctly classified tuples (%)",
    };
    /// The multi-patch network with `[train.ranking]`: training rows are the ranking loss plus
    /// the per-tuple one and the balanced accuracy; validation rows stay per-tuple.
    pub const RANKING: CurveLabels = CurveLabels {
        loss: "nats (training: ranking + tuple CE; validation: tuple CE)",
        accuracy: "tuples classified right (%; training: balanced)",
    };
    /// The learned descriptor (`learned::descriptor_training`).
    pub const CONTRASTIVE: CurveLabels = CurveLabels {
        loss: "contrastive loss (d², (m − d)₊²)",
        accuracy: "pairs right at d = m/2 (%)",
    };
}

/// Renders the curves of `rows`; `batch_size` turns iterations into samples seen and `title`
/// (the run name) heads the image. An empty log, or one without validation, gives the axes
/// and whatever series exist.
pub fn render(rows: &[LogRow], batch_size: usize, title: &str) -> std::result::Result<RgbImage, String> {
    render_labelled(rows, batch_size, title, CurveLabels::CROSS_ENTROPY)
}

/// [`render`] with the axes labelled by `labels`.
pub fn render_labelled(
    rows: &[LogRow],
    batch_size: usize,
    title: &str,
    labels: CurveLabels,
) -> std::result::Result<RgbImage, String> {
    ensure_font()?;
    let batch = batch_size.max(1) as f64;
    let x_of = |r: &LogRow| r.step as f64 * batch;
    // 2 % room on the right so the last validation dot is not cut by the frame.
    let x_max = rows.iter().map(x_of).fold(0.0, f64::max).max(batch) * 1.02;
    let pick = |f: fn(&LogRow) -> f64, scale: f64| -> Points {
        rows.iter()
            .map(|r| (x_of(r), scale * f(r)))
            .filter(|p| p.1.is_finite())
            .collect()
    };
    let loss = Panel {
        caption: "Loss",
        y_desc: labels.loss,
        y: y_range(
            rows.iter().flat_map(|r| [r.train_loss, r.val_loss]),
            (0.0, 1.0),
            0.02,
            (0.0, f64::INFINITY),
        ),
        train: pick(|r| r.train_loss, 1.0),
        val: pick(|r| r.val_loss, 1.0),
        chance: None,
    };
    let accuracy = Panel {
        caption: "Accuracy",
        y_desc: labels.accuracy,
        y: y_range(
            rows.iter()
                .flat_map(|r| [r.train_accuracy, r.val_accuracy])
                .map(|v| 100.0 * v),
            (40.0, 100.0),
            4.0,
            (0.0, 100.0),
        ),
        train: pick(|r| r.train_accuracy, 100.0),
        val: pick(|r| r.val_accuracy, 100.0),
        chance: Some(50.0),
    };
    // Where the learning rate changes (the step schedule): (samples seen, new rate).
    let lr_changes: Vec<(f64, f64)> = rows
        .windows(2)
        .filter(|w| w[0].learning_rate.is_finite() && w[1].learning_rate != w[0].learning_rate)
        .map(|w| (x_of(&w[0]), w[1].learning_rate))
        .collect();
    let x_desc = format!("samples seen (iterations × batch {batch_size})");
    let mut buf = vec![255u8; (WIDTH * HEIGHT * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (WIDTH, HEIGHT)).into_drawing_area();
        let (head, body) = root.split_vertically(TITLE_H);
        let last = rows.last().map(|r| r.step).unwrap_or(0);
        let heading = if title.is_empty() {
            format!("{last} iterations")
        } else {
            format!("{title} — {last} iterations")
        };
        head.draw(&Text::new(heading, (16, 10), (FONT_NAME, 24).into_font().color(&BLACK)))
            .map_err(|e| format!("drawing the title: {e}"))?;
        draw_legend(&head)?;
        let (top, bottom) = body.split_vertically((HEIGHT - TITLE_H) / 2);
        draw_panel(&top, &loss, x_max, &x_desc, &lr_changes)?;
        draw_panel(&bottom, &accuracy, x_max, &x_desc, &lr_changes)?;
        root.present().map_err(|e| format!("finishing the image: {e}"))?;
    }
    RgbImage::from_raw(WIDTH, HEIGHT, buf).ok_or_else(|| "image buffer has the wrong size".to_string())
}

/// Renders and writes `curves.png` atomically (see [`render`]).
pub fn write_curves(path: &Path, rows: &[LogRow], batch_size: usize, title: &str) -> Result<()> {
    write_curves_labelled(path, rows, batch_size, title, CurveLabels::CROSS_ENTROPY)
}

/// [`write_curves`] with the axes labelled by `labels`.
pub fn write_curves_labelled(
    path: &Path,
    rows: &[LogRow],
    batch_size: usize,
    title: &str,
    labels: CurveLabels,
) -> Result<()> {
    let img = render_labelled(rows, batch_size, title, labels).map_err(|m| Error::invalid(path, m))?;
    // Best compression: the image is rewritten every logging window and kept in run folders;
    // mostly-white anti-aliased plots shrink by about half for a few ms more.
    let mut buf = Vec::new();
    let encoder = image::codecs::png::PngEncoder::new_with_quality(
        &mut buf,
        image::codecs::png::CompressionType::Best,
        image::codecs::png::FilterType::Adaptive,
    );
    img.write_with_encoder(encoder).map_err(|e| Error::image(path, e))?;
    crate::io::atomic::write_bytes_atomic(path, &buf)
}

/// A learning rate in scientific notation with at most 4 significant digits, trailing zeros
/// dropped: the schedule's products (1e-3 · 0.3² = 8.999999999999999e-5 in f64) read as the
/// rates they stand for ("9e-5", "2.7e-5"), and parse back within 5e-4 relative.
fn short_rate(lr: f64) -> String {
    let s = format!("{lr:.3e}");
    match s.split_once('e') {
        Some((mantissa, exponent)) if mantissa.contains('.') => {
            let mantissa = mantissa.trim_end_matches('0').trim_end_matches('.');
            format!("{mantissa}e{exponent}")
        }
        _ => s,
    }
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
            "{},{},{},{},{},{},{}\n",
            r.step,
            short_rate(r.learning_rate),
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

/// Reads a `log.csv` written by [`write_log_csv`] (empty cells → NaN); errors name the file
/// and line.
pub fn read_log_csv(path: &Path) -> Result<Vec<LogRow>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut lines = text.lines().enumerate();
    const HEADER: [&str; 7] = [
        "step",
        "learning_rate",
        "train_loss",
        "train_accuracy",
        "val_loss",
        "val_accuracy",
        "samples_per_second",
    ];
    match lines.next() {
        Some((_, h)) if h.split(',').map(str::trim).eq(HEADER) => {}
        _ => {
            return Err(Error::parse(
                path,
                1,
                format!("expected the header '{}'", HEADER.join(",")),
            ));
        }
    }
    let mut rows = Vec::new();
    for (i, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        if cells.len() != HEADER.len() {
            return Err(Error::parse(
                path,
                i + 1,
                format!("expected {} comma-separated cells, found {}", HEADER.len(), cells.len()),
            ));
        }
        let num = |k: usize| -> Result<f64> {
            if cells[k].is_empty() {
                return Ok(f64::NAN);
            }
            cells[k]
                .parse::<f64>()
                .map_err(|_| Error::parse(path, i + 1, format!("{}: '{}' is not a number", HEADER[k], cells[k])))
        };
        let step = cells[0]
            .parse::<u64>()
            .map_err(|_| Error::parse(path, i + 1, format!("step: '{}' is not a whole number", cells[0])))?;
        rows.push(LogRow {
            step,
            learning_rate: num(1)?,
            train_loss: num(2)?,
            train_accuracy: num(3)?,
            val_loss: num(4)?,
            val_accuracy: num(5)?,
            samples_per_second: num(6)?,
        });
    }
    Ok(rows)
}

/// What `curves.png` needs beyond the log: the batch size and the run name, from the run
/// folder's `config.json` (the copy `mpsim train` writes) when it is there.
#[derive(Clone, Debug, PartialEq)]
pub struct RunInfo {
    pub batch_size: Option<usize>,
    pub name: Option<String>,
    /// Contrastive for a `[descriptor]` run, else cross-entropy.
    pub labels: CurveLabels,
}

/// Reads `run_dir/config.json` if present (only `name` and `train.batch_size` are used, so
/// configs written by older versions still work).
pub fn read_run_info(run_dir: &Path) -> Result<RunInfo> {
    let path = run_dir.join("config.json");
    if !path.is_file() {
        return Ok(RunInfo {
            batch_size: None,
            name: None,
            labels: CurveLabels::CROSS_ENTROPY,
        });
    }
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| Error::parse(&path, e.line(), e.to_string()))?;
    let batch_size = match v.pointer("/train/batch_size") {
        None => None,
        Some(b) => Some(
            b.as_u64()
                .filter(|&b| b > 0)
                .ok_or_else(|| Error::invalid(&path, format!("train.batch_size is {b}, not a positive integer")))?
                as usize,
        ),
    };
    Ok(RunInfo {
        batch_size,
        name: v.get("name").and_then(|n| n.as_str()).map(str::to_string),
        labels: match v.get("descriptor") {
            Some(d) if !d.is_null() => CurveLabels::CONTRASTIVE,
            _ if v.pointer("/train/ranking").is_some_and(|r| !r.is_null()) => CurveLabels::RANKING,
            _ => CurveLabels::CROSS_ENTROPY,
        },
    })
}

/// Re-renders a run's curves from `run_dir/log.csv`: the batch size and title come from the
/// arguments, else from `config.json`, else (title only) the folder name. Writes `out`
/// (default `run_dir/curves.png`) atomically and returns its path.
pub fn replot(
    run_dir: &Path,
    batch_size: Option<usize>,
    title: Option<&str>,
    out: Option<&Path>,
) -> Result<std::path::PathBuf> {
    let log_path = run_dir.join("log.csv");
    let rows = read_log_csv(&log_path)?;
    let info = read_run_info(run_dir)?;
    let batch = batch_size.or(info.batch_size).ok_or_else(|| {
        Error::invalid(
            run_dir,
            "no config.json with train.batch_size in this run folder: pass --batch-size N (the run's [train] batch_size)",
        )
    })?;
    if batch == 0 {
        return Err(Error::config("--batch-size must be > 0"));
    }
    let folder = run_dir
        .canonicalize()
        .ok()
        .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
        .unwrap_or_default();
    let title = title.map(str::to_string).or(info.name).unwrap_or(folder);
    let out = out.map(Path::to_path_buf).unwrap_or_else(|| run_dir.join("curves.png"));
    write_curves_labelled(&out, &rows, batch, &title, info.labels)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn learning_rates_print_as_the_schedule_means_them() {
        assert_eq!(short_rate(1e-3 * 0.3 * 0.3), "9e-5");
        assert_eq!(short_rate(1e-3 * 0.3 * 0.3 * 0.3), "2.7e-5");
        assert_eq!(short_rate(1e-3), "1e-3");
        assert_eq!(short_rate(0.000125), "1.25e-4");
        assert_eq!(short_rate(0.0), "0e0");
    }

    #[test]
    fn tick_labels_are_short() {
        assert_eq!(si(0.0), "0");
        assert_eq!(si(512.0), "512");
        assert_eq!(si(12_000.0), "12k");
        assert_eq!(si(1_536_000.0), "1.54M");
    }

    #[test]
    fn y_ranges_follow_the_data_within_bounds() {
        assert_eq!(y_range([f64::NAN].into_iter(), (0.0, 1.0), 0.1, (0.0, 9.0)), (0.0, 1.0));
        let (lo, hi) = y_range([0.69, 0.70].into_iter(), (0.0, 1.0), 0.02, (0.0, f64::INFINITY));
        assert!(lo < 0.69 && hi > 0.70 && hi - lo >= 0.02 - 1e-12, "{lo} {hi}");
        let (lo, hi) = y_range([99.0, 100.0].into_iter(), (40.0, 100.0), 4.0, (0.0, 100.0));
        assert!(hi == 100.0 && lo <= 96.0, "{lo} {hi}");
    }
}
