//! A turntable: 36 views of one prepared scene into PNGs, one renderer and
//! one image reused for every frame.
//!
//! `cargo run --release --example many_views [DIR] [N]`

use fvr_core::io::{save_image, SaveOptions};
use fvr_core::phantom::{self, PhantomKind};
use fvr_core::{DVec3, Fvr, ImageGeometry, View};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::path::PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "turntable".into()));
    let n = std::env::args().nth(2).and_then(|s| s.parse().ok()).unwrap_or(96);
    let (_, volume) = phantom::build(PhantomKind::SheppLogan, [n; 3], [1.0; 3]);
    let prepared = Fvr::new(&volume).prepare(|_| {})?;
    let mut renderer = prepared.renderer(ImageGeometry::covering(256, 256, volume.bounding_radius())?)?;
    let mut image = renderer.new_image();
    std::fs::create_dir_all(&dir)?;
    for i in 0..36 {
        let a = (i as f64 * 10.0).to_radians();
        renderer.render_into(&View::new(DVec3::new(a.cos(), a.sin(), -0.3), DVec3::Z)?, &mut image)?;
        save_image(&image, &dir.join(format!("view{i:02}.png")), &SaveOptions::default())?;
    }
    println!("{}: 36 views", dir.display());
    Ok(())
}
