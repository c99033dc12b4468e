//! The library in ten lines: a volume, a plan, the spectrum, a frame, a PNG.
//!
//! `cargo run --release --example render [OUT.png]`

use std::sync::Arc;

use fvr_core::io::{save_image, SaveOptions};
use fvr_core::phantom::{self, PhantomKind};
use fvr_core::plan::{PlanRequest, RenderPlan};
use fvr_core::renderer::{Renderer, TermWeight};
use fvr_core::spectrum::SpectralVolume;
use fvr_core::{DVec3, ImageGeometry, View};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::env::args().nth(1).unwrap_or_else(|| "shepp-logan.png".into());
    // Or a file: fvr_core::io::load_volume(path, &Default::default())?
    let (_, volume) = phantom::build(PhantomKind::SheppLogan, [128; 3], [1.0; 3]);
    // The default plan meets a 1e-3 error in f32 (a plan may ask for f64: see plan.precision).
    let plan = RenderPlan::choose(volume.dims(), 1, &PlanRequest::default())?;
    let spectrum = SpectralVolume::<f32>::build(&[&volume], plan.kernel, plan.sigma, |_| {})?;
    let geometry = ImageGeometry::covering(512, 512, volume.bounding_radius())?;
    let mut renderer = Renderer::new(Arc::new(spectrum), geometry);
    let view = View::new(DVec3::new(0.5, -1.0, -0.45), DVec3::Z)?;
    let mut image = renderer.new_image();
    renderer.render(&view, &[TermWeight::constant(1.0)], &mut image)?;
    save_image(&image, out.as_ref(), &SaveOptions::default())?;
    println!("{}: {} with {}", out, plan.kernel.describe(), plan.precision);
    Ok(())
}
