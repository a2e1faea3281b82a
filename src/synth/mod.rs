//! Synthetic multi-view scenes with exact ground truth (`mpsim synth`).
//!
//! A seeded, deterministic ray caster renders scenes of textured primitives (planes, boxes,
//! spheres, height fields, thin cylinders) under point lights with Lambertian + Blinn–Phong
//! shading, cast shadows, per-view gain and sensor noise, from cameras on DTU-like arcs, and
//! writes them in DTU's layout with per-view GT depth and a GT point cloud. It covers the
//! hard cases of the paper: specular highlights, weak texture, thin structures, occlusion
//! boundaries and exposure changes between views.
//!
//! Radiance is linear (no gamma), so a gain change is exactly a scale of the grey values.

pub mod cache;
pub mod cloud;
pub mod config;
pub mod cuboid;
pub mod cylinder;
pub mod dtu_layout;
pub mod dtu_rig;
pub mod generate;
pub mod height_field;
pub mod layout;
pub mod light;
pub mod material;
pub mod ray;
pub mod rect;
pub mod render;
pub mod rig;
pub mod seed;
pub mod shape;
pub mod sphere;
pub mod texture;
pub mod world;

pub use config::SynthConfig;
pub use dtu_layout::DtuLayout;
pub use generate::{ScanSummary, SynthScene, write_scan};
pub use render::{Exposure, RenderSettings, RenderedView, render_view};
pub use world::{SynthObject, SynthWorld};
