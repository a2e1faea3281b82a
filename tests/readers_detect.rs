mod common;

use mpsim::readers::{Format, detect, load_scene};

#[test]
fn every_shared_layout_is_detected_as_exactly_its_format() {
    let d = common::shared_data();
    let cases = [
        ("middlebury2005/Art", Format::Middlebury2005),
        ("middlebury2005/Dolls", Format::Middlebury2005),
        ("middlebury2003/cones", Format::Middlebury2003),
        ("hololens/000", Format::Video),
        ("dtu", Format::Dtu),
        ("dtu/Rectified/scan24", Format::Dtu),
        ("strecha/fountain-P11", Format::Strecha),
        ("middlebury_mview/templeSparseRing", Format::Mview),
    ];
    for (dir, want) in cases {
        // `detect` refuses folders that match several layouts, so Ok means unique.
        assert_eq!(detect(&d.join(dir)).unwrap(), want, "{dir}");
        // The Middlebury 2005/2006 releases share file names; `detect` tells them apart by content.
        let sibling = |f: Format| matches!(f, Format::Middlebury2005 | Format::Middlebury2006);
        let others: Vec<Format> = Format::ALL
            .iter()
            .copied()
            .filter(|f| *f != want && !(sibling(*f) && sibling(want)) && f.matches(&d.join(dir)))
            .collect();
        assert!(others.is_empty(), "{dir} also matches {others:?}");
    }
    // Parent folders are no scene.
    for dir in ["middlebury2005", "hololens", "strecha", "dtu/Calibration"] {
        let e = detect(&d.join(dir)).unwrap_err().to_string();
        assert!(e.contains("no known scene layout"), "{dir}: {e}");
    }
}

#[test]
fn format_names_parse_and_ambiguity_is_refused() {
    for f in Format::ALL {
        assert_eq!(Format::parse(f.name()).unwrap(), *f);
    }
    let names: Vec<&str> = Format::ALL.iter().map(|f| f.name()).collect();
    assert_eq!(
        names,
        [
            "middlebury2005",
            "middlebury2006",
            "middlebury2003",
            "video",
            "dtu",
            "strecha",
            "mview",
            "mvsnet",
            "colmap"
        ]
    );
    // A folder with both an MVSNet cams/ folder and a COLMAP model.
    let t = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(t.path().join("cams")).unwrap();
    std::fs::create_dir_all(t.path().join("sparse")).unwrap();
    std::fs::write(t.path().join("sparse/cameras.txt"), "").unwrap();
    let e = detect(t.path()).unwrap_err().to_string();
    assert!(
        e.contains("several scene layouts (mvsnet, colmap)") && e.contains("--format"),
        "{e}"
    );
    // Naming the format resolves it (and then the reader reports what is missing).
    let e = load_scene(t.path(), Some("mvsnet")).unwrap_err().to_string();
    assert!(e.contains("no *_cam.txt"), "{e}");
    let e = load_scene(std::path::Path::new("/nonexistent/x"), Some("dtu"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("/nonexistent/x") && e.contains("does not exist"), "{e}");
}
