//! `[model] normalization_window`: the input's local contrast normalisation, on a real view.

mod common;

use mpsim::gray_image::GrayImage;
use mpsim::learned::config::TrainingConfig;
use mpsim::learned::data::{InputNorm, LOCAL_NORM_EPSILON, NormalizedImage};
use mpsim::readers::load_scene;

fn art_view() -> GrayImage {
    let scene = load_scene(&common::shared_data().join("middlebury2005/Art"), None)
        .unwrap()
        .scaled(0.5);
    scene.views[1].image.clone()
}

/// A gain and offset on the right half of the image (a shadow, a vignette, another exposure)
/// leaves the locally normalised image unchanged away from the seam where the texture is well
/// above ε; the global normalisation keeps the difference.
#[test]
fn local_normalisation_removes_a_local_gain_and_offset() {
    let g = art_view();
    let (w, h) = (g.width, g.height);
    let mut changed = g.clone();
    for y in 0..h {
        for x in w / 2..w {
            let v = &mut changed.data[y * w + x];
            *v = 0.6 * *v + 40.0; // stays in 0–255
        }
    }
    let window = 11;
    let (a, b) = (
        NormalizedImage::local(&g, window, LOCAL_NORM_EPSILON),
        NormalizedImage::local(&changed, window, LOCAL_NORM_EPSILON),
    );
    let (ga, gb) = (NormalizedImage::new(&g), NormalizedImage::new(&changed));
    let (mut local, mut global, mut n) = (0f64, 0f64, 0usize);
    for y in 0..h {
        for x in w / 2 + window..w {
            // Textured pixels only: there ε is negligible beside the local deviation.
            if a.image.get(x, y).abs() > 0.5 {
                local += (a.image.get(x, y) - b.image.get(x, y)).abs() as f64;
                global += (ga.image.get(x, y) - gb.image.get(x, y)).abs() as f64;
                n += 1;
            }
        }
    }
    assert!(n > 10_000, "only {n} textured pixels");
    let (local, global) = (local / n as f64, global / n as f64);
    assert!(local < 0.1, "locally normalised images differ by {local} on average");
    assert!(global > 3.0 * local, "global {global} vs local {local}");
}

#[test]
fn a_flat_image_normalises_to_zero_and_window_zero_is_the_global_normalisation() {
    let flat = GrayImage::from_vec(40, 30, vec![93.0; 1200]);
    assert!(
        NormalizedImage::local(&flat, 11, LOCAL_NORM_EPSILON)
            .image
            .data
            .iter()
            .all(|v| *v == 0.0)
    );
    let g = art_view();
    assert_eq!(
        NormalizedImage::for_net(&g, InputNorm::GLOBAL).image.data,
        NormalizedImage::new(&g).image.data
    );
    let l = NormalizedImage::for_net(&g, InputNorm::local(7, 1.5));
    assert_eq!(l.image.data, NormalizedImage::local(&g, 7, 1.5).image.data);
    assert!(l.image.data.iter().all(|v| v.is_finite()));
}

fn load(extra_model: &str, extra_augment: &str) -> Result<TrainingConfig, String> {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("c.toml");
    let art = common::shared_data().join("middlebury2005/Art");
    std::fs::write(
        &p,
        format!(
            "name = \"t\"\n[data]\nwindow = 11\nscenes = [{{ path = {:?}, references = [\"1\"] }}]\n[model]\npool = false\nchannels1 = 4\nchannels2 = 4\nhead_channels = 8\n{extra_model}\n[augment]\n{extra_augment}\n",
            art.display().to_string()
        ),
    )
    .unwrap();
    TrainingConfig::load(&p).map_err(|e| e.to_string())
}

#[test]
fn the_config_refuses_an_even_window_and_gamma_on_local_inputs() {
    assert!(load("normalization_window = 11", "").is_ok());
    let e = load("normalization_window = 10", "").unwrap_err();
    assert!(e.contains("normalization_window = 10") && e.contains("odd"), "{e}");
    let e = load("normalization_window = 11", "enabled = true\ngamma_probability = 0.3").unwrap_err();
    assert!(e.contains("gamma_probability"), "{e}");
    assert!(load("normalization_window = 0", "enabled = true\ngamma_probability = 0.3").is_ok());
}
