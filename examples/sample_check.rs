//! Prints, for a scene of a training index, positives' depth against the reference's GT depth
//! map and the sources used. usage: sample_check CONFIG INDEX SCENE_NAME
use mpsim::config::TrainingConfig;
use mpsim::learned::training::SampleSet;
use std::path::Path;

fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().collect();
    if a.len() > 4 {
        let scene = mpsim::readers::load_scene(Path::new(&a[1]), None)?;
        let r = scene.view_index(&a[2]).unwrap();
        let s: Vec<usize> = a[3..].iter().map(|n| scene.view_index(n).unwrap()).collect();
        warp_report(&scene, r, &s);
        return Ok(());
    }
    let cfg = TrainingConfig::load(Path::new(&a[1]))?;
    let set = SampleSet::open(Path::new(&a[2]), &cfg.data.expanded_scenes()?, 0)?;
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
