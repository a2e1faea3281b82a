//! Katz hidden-point removal against known geometry (a sphere in front of a plane) and against
//! depth-map visibility on real data (Middlebury 2005 Art, GT of views 1 and 5).

mod common;

use data_prep::depth::DepthImage;
use data_prep::hpr::{HprOptions, hidden_point_removal};
use data_prep::lift::lift_depth_map;
use data_prep::visibility::{depth_map_check, visible_from};
use mpsim::prep::pinhole;
use nalgebra::{Point3, Vector3};

/// Precision and recall of `predicted` against `truth` (over the same items).
fn precision_recall(predicted: &[bool], truth: &[bool]) -> (f64, f64) {
    let tp = predicted.iter().zip(truth).filter(|(p, t)| **p && **t).count() as f64;
    let pp = predicted.iter().filter(|p| **p).count() as f64;
    let tt = truth.iter().filter(|t| **t).count() as f64;
    (tp / pp.max(1.0), tp / tt.max(1.0))
}

#[test]
fn sphere_in_front_of_a_plane_hides_its_shadow() {
    // Viewpoint at the origin looking down +z; plane z = 10 (grid over [-4, 4]²), sphere of
    // radius 1 centred at (0, 0, 5). A plane point is hidden iff the ray to it meets the sphere.
    let eye = Point3::origin();
    let centre = Point3::new(0.0, 0.0, 5.0);
    let radius = 1.0;
    let mut points = Vec::new();
    let n = 120;
    for i in 0..n {
        for j in 0..n {
            let x = -4.0 + 8.0 * (i as f64 + 0.5) / n as f64;
            let y = -4.0 + 8.0 * (j as f64 + 0.5) / n as f64;
            points.push(Point3::new(x, y, 10.0));
        }
    }
    let plane_count = points.len();
    let m = 3000;
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    for i in 0..m {
        let y = 1.0 - 2.0 * (i as f64 + 0.5) / m as f64;
        let r = (1.0 - y * y).sqrt();
        let th = golden * i as f64;
        points.push(centre + Vector3::new(r * th.cos(), y, r * th.sin()) * radius);
    }
    let hidden_by_sphere = |p: &Point3<f64>| {
        // Distance from the sphere centre to the eye→p ray (the sphere lies between).
        let d = (p - eye).normalize();
        let t = (centre - eye).dot(&d);
        t > 0.0 && ((centre - eye) - d * t).norm() < radius
    };
    let truth: Vec<bool> = points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            if i < plane_count {
                !hidden_by_sphere(p)
            } else {
                (p - centre).dot(&(eye - p)) > 0.0
            }
        })
        .collect();
    let opts = HprOptions {
        gamma: 3.0,
        max_points: 0,
        seed: 0,
    };
    let visible = hidden_point_removal(&points, &eye, &opts).unwrap();
    let mut predicted = vec![false; points.len()];
    for i in visible {
        predicted[i] = true;
    }
    let (p_plane, r_plane) = precision_recall(&predicted[..plane_count], &truth[..plane_count]);
    let hidden_plane: Vec<bool> = truth[..plane_count].iter().map(|t| !t).collect();
    let pred_hidden: Vec<bool> = predicted[..plane_count].iter().map(|p| !p).collect();
    let (p_shadow, r_shadow) = precision_recall(&pred_hidden, &hidden_plane);
    let (p_sphere, r_sphere) = precision_recall(&predicted[plane_count..], &truth[plane_count..]);
    eprintln!(
        "plane visible: precision {p_plane:.3} recall {r_plane:.3}; shadow: precision {p_shadow:.3} recall {r_shadow:.3}; sphere: precision {p_sphere:.3} recall {r_sphere:.3}"
    );
    assert!(
        hidden_plane.iter().filter(|h| **h).count() > 1000,
        "the test needs a real shadow"
    );
    assert!(p_plane > 0.99 && r_plane > 0.95, "plane: {p_plane} / {r_plane}");
    assert!(p_shadow > 0.8 && r_shadow > 0.97, "shadow: {p_shadow} / {r_shadow}");
    assert!(p_sphere > 0.85 && r_sphere > 0.95, "sphere: {p_sphere} / {r_sphere}");
}

#[test]
fn hpr_agrees_with_depth_map_visibility_on_art() {
    let dir = common::shared_data().join("middlebury2005/Art");
    let scene = mpsim::readers::load_scene(&dir, None).unwrap().scaled(0.25);
    let v1 = &scene.views[scene.view_index("1").unwrap()];
    let v5 = &scene.views[scene.view_index("5").unwrap()];
    let (c1, c5) = (pinhole(&v1.camera), pinhole(&v5.camera));
    let d1 = v1.gt_depth.as_ref().unwrap();
    let d5 = v5.gt_depth.as_ref().unwrap();
    let depth1 = DepthImage::new(d1.width, d1.height, &d1.data).unwrap();
    let depth5 = DepthImage::new(d5.width, d5.height, &d5.data).unwrap();
    let mut cloud = lift_depth_map(&c1, &depth1, 1).unwrap();
    let from_view1 = cloud.len();
    cloud.extend(lift_depth_map(&c5, &depth5, 1).unwrap());
    let gamma = 4.0; // the config default
    let opts = HprOptions {
        gamma,
        max_points: 0,
        seed: 0,
    };
    let vis = visible_from(&c1, &cloud, &opts, 0.0).unwrap();
    let mut predicted = vec![false; cloud.len()];
    for &i in &vis.visible {
        predicted[i] = true;
    }
    // Judge the points lifted from view 5 (view 1's own points trivially match its map) that
    // view 1's map can judge: 2 % covers the disparity quantisation at quarter scale.
    let verdict = depth_map_check(&c1, &depth1, &cloud[from_view1..], 0.02).unwrap();
    let (mut pred, mut truth) = (Vec::new(), Vec::new());
    for (k, v) in verdict.iter().enumerate() {
        if let Some(t) = v {
            pred.push(predicted[from_view1 + k]);
            truth.push(*t);
        }
    }
    let hidden = truth.iter().filter(|t| !**t).count();
    let (precision, recall) = precision_recall(&pred, &truth);
    let not_pred: Vec<bool> = pred.iter().map(|p| !p).collect();
    let not_truth: Vec<bool> = truth.iter().map(|t| !t).collect();
    let (p_hidden, r_hidden) = precision_recall(&not_pred, &not_truth);
    let own = predicted[..from_view1].iter().filter(|p| **p).count() as f64 / from_view1 as f64;
    eprintln!(
        "Art ¼, γ={gamma}: cloud {} ({} in frustum), {} visible; view-5 points judged {} ({hidden} hidden in view 1): \
         visible precision {precision:.3} recall {recall:.3}, hidden precision {p_hidden:.3} recall {r_hidden:.3}; \
         view-1 points kept {own:.3}",
        cloud.len(),
        vis.in_frustum,
        vis.visible.len(),
        truth.len()
    );
    // Measured (γ = 4, no subsample): visible precision 0.993, recall 0.874; hidden recall 0.971.
    assert!(
        hidden > 5000,
        "Art's view 5 sees a real occluded region of view 1 ({hidden})"
    );
    assert!(
        precision > 0.98,
        "HPR calls too many occluded points visible: precision {precision:.3}"
    );
    assert!(recall > 0.8, "HPR misses too many visible points: recall {recall:.3}");
    assert!(
        r_hidden > 0.95,
        "HPR misses occluded points: hidden recall {r_hidden:.3}"
    );
    assert!(
        own > 0.8,
        "view 1's own GT points must mostly be visible from it ({own:.3})"
    );
}
