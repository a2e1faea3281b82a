mod common;
use mpsim::readers::load_scene;
use mpsim::view_selection::*;
#[test]
fn scratch() {
    let d = common::shared_data();
    let variants = [("V8", 0.03, 0.15, 0.015, 0.3)];
    for (dir, refs) in [("sun3d/fragment-1", vec!["000945", "000960", "000975"]), ("hololens/000", vec!["00050", "00123", "00180"])] {
        let s = load_scene(&d.join(dir), None).unwrap();
        for name in refs {
            let r = s.view_index(name).unwrap();
            let geo = source_geometry(&s, r);
            for (tag, lo, hi, sep, ov) in variants {
                let o = ViewSelectionOptions { min_parallax: lo, max_parallax: hi, min_source_separation: sep, min_overlap: ov, ..Default::default() };
                let Ok(sel) = select_sources(&s, r, 4, &o) else { println!("ERR {dir} {name} {tag}"); continue };
                let names: Vec<String> = sel.iter().map(|&i| s.views[i].name.clone()).collect();
                let ps: Vec<String> = sel.iter().map(|&i| { let g = geo.iter().find(|g| g.index == i).unwrap(); format!("{:.3}/{:.2}", g.parallax.unwrap(), g.overlap.unwrap()) }).collect();
                println!("SET {dir} {name} {tag} {} {}", names.join(","), ps.join(","));
            }
        }
    }
}
