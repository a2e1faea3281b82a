//! Prints, for a scene of a training index, positives' depth against the reference's GT depth
//! map and the sources used. usage: sample_check CONFIG INDEX SCENE_NAME
//! | sample_check SCENE REF SRC… (GT warp agreement) | sample_check --contrast IMAGE… (local std)
use mpsim::learned::config::TrainingConfig;
use mpsim::learned::training::SampleSet;
use std::path::Path;

fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().collect();
    if a.get(1).map(String::as_str) == Some("--contrast") {
        for path in &a[2..] {
            contrast_report(Path::new(path))?;
        }
        return Ok(());
    }
    if a.len() > 4 {
        let scene = mpsim::readers::load_scene(Path::new(&a[1]), None)?;
        let r = scene.view_index(&a[2]).unwrap();
        let s: Vec<usize> = a[3..].iter().map(|n| scene.view_index(n).unwrap()).collect();
        warp_report(&scene, r, &s);
        return Ok(());
    }
    let cfg = TrainingConfig::load(Path::new(&a[1]))?;
    let set = SampleSet::open(
        Path::new(&a[2]),
        &cfg.data.expanded_scenes()?,
        mpsim::learned::data::InputNorm::GLOBAL,
    )?;
    let mut shown = 0;
    let n = set.len();
    for i in (0..n).step_by(97) {
        let s = set.specs(&[i])?[0];
        let src = &set.scenes[s.scene as usize];
        if src.scene.name != a[3] || s.label != 1 {
            continue;
        }
        let r = &src.scene.views[s.reference as usize];
        let gt = r
            .gt_depth
            .as_ref()
            .map(|g| g.data[(s.y as usize) * g.width + s.x as usize]);
        let names: Vec<&str> = s
            .sources()
            .iter()
            .map(|&v| src.scene.views[v as usize].name.as_str())
            .collect();
        println!(
            "ref {} ({:.0},{:.0}) depth {:.3} gt {:?} sources {:?}",
            r.name, s.x, s.y, s.depth, gt, names
        );
        shown += 1;
        if shown > 12 {
            break;
        }
    }
    Ok(())
}

/// GT warp agreement of a video reference with its sources (called with a 4th argument).
#[allow(dead_code)]
fn warp_report(scene: &mpsim::scene::Scene, r: usize, sources: &[usize]) {
    for &s in sources {
        let w = mpsim::scene_check::gt_warp_agreement(scene, r, s, None);
        println!("{} → {}: {:?}", scene.views[r].name, scene.views[s].name, w);
    }
}

/// Percentiles of the 11×11 local standard deviation (grey levels) of an image: how much
/// texture a window sees, beside `LOCAL_NORM_EPSILON`.
fn contrast_report(path: &Path) -> anyhow::Result<()> {
    let img = image::open(path)?.to_luma32f();
    let (w, h) = (img.width() as usize, img.height() as usize);
    let g: Vec<f64> = img.pixels().map(|p| p.0[0] as f64 * 255.0).collect();
    let r = 5usize;
    let mut s: Vec<f64> = Vec::new();
    for y in (r..h - r).step_by(3) {
        for x in (r..w - r).step_by(3) {
            let (mut m1, mut m2) = (0.0, 0.0);
            for yy in y - r..=y + r {
                for xx in x - r..=x + r {
                    let v = g[yy * w + xx];
                    m1 += v;
                    m2 += v * v;
                }
            }
            let n = ((2 * r + 1) * (2 * r + 1)) as f64;
            let m = m1 / n;
            s.push((m2 / n - m * m).max(0.0).sqrt());
        }
    }
    s.sort_by(f64::total_cmp);
    let q = |f: f64| s[((s.len() - 1) as f64 * f) as usize];
    let mean = g.iter().sum::<f64>() / g.len() as f64;
    println!(
        "{}: {w}×{h}, mean {mean:.1}, local std p10 {:.1} p25 {:.1} p50 {:.1} p90 {:.1}",
        path.display(),
        q(0.1),
        q(0.25),
        q(0.5),
        q(0.9)
    );
    Ok(())
}
