mod common;
use mpsim::readers::load_scene;
use mpsim::view_selection::*;
fn old() -> ViewSelectionOptions { ViewSelectionOptions { min_parallax: 0.0, max_parallax: 1e9, min_overlap: 0.0, min_source_separation: 0.0, ..Default::default() } }
#[test]
fn scratch() {
    let d = common::shared_data();
    let cases: Vec<(&str, Vec<&str>)> = vec![
        ("sun3d/fragment-1", vec!["000945", "000960", "000975"]),
        ("hololens/000", vec!["00050", "00123", "00180"]),
        ("middlebury2005/Art", vec!["1", "5"]),
        ("middlebury2006/Baby1", vec!["1", "5"]),
        ("middlebury2006/Plastic", vec!["1"]),
        ("middlebury2006/Rocks1", vec!["1"]),
        ("middlebury2003/cones", vec!["2"]),
        ("dtu", vec!["1", "12", "24"]),
        ("middlebury_mview/templeSparseRing", vec!["templeSR0001", "templeSR0005"]),
        ("strecha/fountain-P11", vec!["0005"]),
    ];
    for (dir, refs) in cases {
        let s = load_scene(&d.join(dir), None).unwrap();
        for name in refs {
            let Some(r) = s.view_index(name) else { println!("{dir}: no {name}"); continue };
            let z = reference_depth(&s, r);
            let f_w = s.views[r].camera.k[(0,0)] / s.views[r].camera.width as f64;
            println!("== {dir} ref {name}: Z {z:?} f/W {f_w:.3}");
            let geo = source_geometry(&s, r);
            let show = |sel: &[usize]| sel.iter().map(|&i| { let g = geo.iter().find(|g| g.index == i).unwrap(); format!("{}(B={:.3},B/Z={:.3},p={:.3},o={:.2})", s.views[i].name, g.baseline, g.baseline_to_depth.unwrap_or(f64::NAN), g.parallax.unwrap_or(f64::NAN), g.overlap.unwrap_or(f64::NAN)) }).collect::<Vec<_>>().join(" ");
            let before = select_sources(&s, r, 4, &old()).unwrap();
            let after = select_sources(&s, r, 4, &ViewSelectionOptions::default());
            println!("  before: {}", show(&before));
            match after { Ok(a) => println!("  after:  {}", show(&a)), Err(e) => println!("  after: ERR {e}") }
            if dir.starts_with("sun3d") || dir.starts_with("holo") {
                let mut g2: Vec<_> = geo.iter().filter(|g| (g.index as i64 - r as i64).abs() <= 30 && (g.index as i64 - r as i64) % 3 == 0).collect();
                g2.sort_by_key(|g| g.index);
                for g in g2 { println!("    off {:+} B={:.3} B/Z={:.3} p={:.3} o={:.2} ang={:.1}", g.index as i64 - r as i64, g.baseline, g.baseline_to_depth.unwrap(), g.parallax.unwrap_or(f64::NAN), g.overlap.unwrap(), g.axis_angle_deg); }
            }
        }
    }
}
