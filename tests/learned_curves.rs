//! `curves.png` and `mpsim plot`: a synthetic log renders into a PNG of the documented size with
//! curves in both panels; empty and validation-free logs render without panicking; `replot`
//! reads `log.csv` + `config.json` back and explains what is missing.

use mpsim::learned::checkpoint::LogRow;
use mpsim::learned::curves::{HEIGHT, TITLE_H, WIDTH, read_log_csv, replot, write_curves, write_log_csv};
use std::path::Path;

fn synthetic_log(with_validation: bool) -> Vec<LogRow> {
    (0..=50u64)
        .map(|i| {
            let step = i * 10;
            let t = i as f64 / 50.0;
            let val = with_validation && i % 10 == 0;
            LogRow {
                step,
                learning_rate: if step < 300 { 1e-3 } else { 1e-4 },
                train_loss: if i == 0 { f64::NAN } else { 0.69 - 0.3 * t },
                train_accuracy: if i == 0 { f64::NAN } else { 0.5 + 0.35 * t },
                val_loss: if val { 0.69 - 0.25 * t } else { f64::NAN },
                val_accuracy: if val { 0.5 + 0.3 * t } else { f64::NAN },
                samples_per_second: if i == 0 { f64::NAN } else { 300.0 },
            }
        })
        .collect()
}

/// Pixels in rows `y0..y1` whose colour is strongly blue (training) or red (validation).
fn curve_pixels(img: &image::RgbImage, y0: u32, y1: u32) -> (usize, usize) {
    let (mut blue, mut red) = (0, 0);
    for y in y0..y1 {
        for x in 0..img.width() {
            let [r, g, b] = img.get_pixel(x, y).0;
            let (r, g, b) = (r as i32, g as i32, b as i32);
            if b > 150 && b - r > 80 && b - g > 50 {
                blue += 1;
            }
            if r > 150 && r - g > 100 && r - b > 100 {
                red += 1;
            }
        }
    }
    (blue, red)
}

fn render_to(path: &Path, rows: &[LogRow]) -> image::RgbImage {
    write_curves(path, rows, 256, "synthetic").unwrap();
    assert!(
        !path.with_extension("png.tmp").exists(),
        "the temporary file of the atomic write was left behind"
    );
    image::open(path).unwrap().to_rgb8()
}

#[test]
fn a_synthetic_log_draws_curves_in_both_panels() {
    let dir = tempfile::tempdir().unwrap();
    let img = render_to(&dir.path().join("curves.png"), &synthetic_log(true));
    assert_eq!(img.dimensions(), (WIDTH, HEIGHT));
    // The legend sits in the title band (top TITLE_H rows): count below it only.
    let mid = TITLE_H + (HEIGHT - TITLE_H) / 2;
    let (blue_top, red_top) = curve_pixels(&img, TITLE_H, mid);
    let (blue_bottom, red_bottom) = curve_pixels(&img, mid, HEIGHT);
    for (what, n) in [
        ("training loss", blue_top),
        ("validation loss", red_top),
        ("training accuracy", blue_bottom),
        ("validation accuracy", red_bottom),
    ] {
        assert!(n > 300, "{what}: only {n} curve pixels");
    }
    // Text is drawn (dark anti-aliased glyph pixels in the title band).
    let dark = (0..TITLE_H)
        .flat_map(|y| (0..WIDTH).map(move |x| (x, y)))
        .filter(|&(x, y)| img.get_pixel(x, y).0.iter().all(|&c| c < 80))
        .count();
    assert!(dark > 100, "title band has {dark} dark pixels: no text drawn?");
}

#[test]
fn empty_and_validation_free_logs_render() {
    let dir = tempfile::tempdir().unwrap();
    let empty = render_to(&dir.path().join("empty.png"), &[]);
    assert_eq!(empty.dimensions(), (WIDTH, HEIGHT));
    let img = render_to(&dir.path().join("train-only.png"), &synthetic_log(false));
    let mid = TITLE_H + (HEIGHT - TITLE_H) / 2;
    let (blue, red) = curve_pixels(&img, TITLE_H, mid);
    assert!(blue > 300 && red == 0, "blue {blue}, red {red}");
    // A log whose only row is the step-0 validation (NaN training values).
    let first = vec![synthetic_log(true)[0].clone()];
    render_to(&dir.path().join("step0.png"), &first);
}

#[test]
fn replot_reads_the_log_and_the_run_config() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path();
    let rows = synthetic_log(true);
    write_log_csv(&run.join("log.csv"), &rows).unwrap();
    let back = read_log_csv(&run.join("log.csv")).unwrap();
    assert_eq!(back.len(), rows.len());
    assert!(back[0].train_loss.is_nan() && (back[10].val_accuracy - rows[10].val_accuracy).abs() < 1e-6);

    // No config.json: the batch size must be given, and the error says how.
    let e = replot(run, None, None, None).unwrap_err().to_string();
    assert!(e.contains("--batch-size"), "{e}");
    let out = replot(run, Some(128), None, None).unwrap();
    assert_eq!(out, run.join("curves.png"));
    assert!(out.is_file());

    std::fs::write(
        run.join("config.json"),
        r#"{"name": "demo", "train": {"batch_size": 64}}"#,
    )
    .unwrap();
    let other = run.join("other.png");
    replot(run, None, None, Some(&other)).unwrap();
    assert_eq!(image::open(&other).unwrap().to_rgb8().dimensions(), (WIDTH, HEIGHT));

    std::fs::write(run.join("config.json"), r#"{"train": {"batch_size": "x"}}"#).unwrap();
    let e = replot(run, None, None, None).unwrap_err().to_string();
    assert!(e.contains("config.json") && e.contains("batch_size"), "{e}");

    std::fs::write(run.join("log.csv"), "step,oops\n1,2\n").unwrap();
    let e = replot(run, Some(8), None, None).unwrap_err().to_string();
    assert!(e.contains("log.csv") && e.contains("header"), "{e}");
}
