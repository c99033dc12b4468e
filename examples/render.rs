//! Plain FVR in a few lines: a volume, the prepared scene, a frame, a PNG.
//!
//! `cargo run --release --example render [OUT.png] [N]`

use fvr_core::io::{save_image, SaveOptions};
use fvr_core::phantom::{self, PhantomKind};
use fvr_core::{DVec3, Fvr, ImageGeometry, View};

fn main() -> fvr_core::Result<()> {
    let out = std::env::args().nth(1).unwrap_or_else(|| "shepp-logan.png".into());
    let n = std::env::args().nth(2).and_then(|s| s.parse().ok()).unwrap_or(128);
    // Or a file: fvr_core::io::load_volume(path, &Default::default())?
    let (_, volume) = phantom::build(PhantomKind::SheppLogan, [n; 3], [1.0; 3]);
    let prepared = Fvr::new(&volume).tolerance(1e-3).prepare(|_| {})?;
    let mut renderer = prepared.renderer(ImageGeometry::covering(512, 512, volume.bounding_radius())?)?;
    let image = renderer.render(&View::looking(DVec3::new(0.5, -1.0, -0.45))?)?;
    save_image(&image, out.as_ref(), &SaveOptions::default())?;
    println!(
        "{out}: {} ({})",
        prepared.plan().kernel.describe(),
        prepared.plan().precision
    );
    Ok(())
}
