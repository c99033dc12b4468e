//! Spherical-harmonic shading with two lights and a depth cue.
//!
//! `cargo run --release --example shaded [OUT.png] [N]`

use fvr_core::io::{save_image, SaveOptions};
use fvr_core::phantom::{self, PhantomKind};
use fvr_core::shading::{Light, Scene};
use fvr_core::{DVec3, Fvr, ImageGeometry, View};

fn main() -> fvr_core::Result<()> {
    let out = std::env::args().nth(1).unwrap_or_else(|| "spheres-sh.png".into());
    let n = std::env::args().nth(2).and_then(|s| s.parse().ok()).unwrap_or(128);
    let (_, volume) = phantom::build(PhantomKind::Spheres, [n; 3], [1.0; 3]);
    let scene = Scene::sh(2)
        .light(Light::towards(1.0, 1.0, 1.0))
        .light(Light::towards(-1.0, 0.5, 0.2))
        .depth_cue(0.25);
    let prepared = Fvr::new(&volume).scene(scene).prepare(|p| eprint!("\r{p:<40}"))?;
    let mut renderer = prepared.renderer(ImageGeometry::covering(512, 512, volume.bounding_radius())?)?;
    let image = renderer.render(&View::looking(DVec3::new(0.5, -1.0, -0.45))?)?;
    save_image(&image, out.as_ref(), &SaveOptions::default())?;
    eprintln!("\r{out}: {}", prepared.terms().describe());
    Ok(())
}
