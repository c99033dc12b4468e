//! The same prepared scene on the GPU (a hardware adapter when there is
//! one, else the CPU, saying why; `gpu` as the first argument insists).
//!
//! `cargo run --release --example gpu [auto|cpu|gpu] [OUT.png] [N]`

use fvr_core::phantom::{self, PhantomKind};
use fvr_core::{io, shading::Light, shading::Scene, DVec3, Fvr, ImageGeometry, View};
use fvr_gpu::{Backend, Device};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let arg = |i: usize| std::env::args().nth(i);
    let backend: Backend = arg(1).unwrap_or_else(|| "auto".into()).parse()?;
    let (_, volume) = phantom::build(
        PhantomKind::Spheres,
        [arg(3).map_or(Ok(96), |s| s.parse())?; 3],
        [1.0; 3],
    );
    let mut device = Device::open(backend)?;
    let scene = Scene::sh(2).light(Light::towards(1.0, 1.0, 1.0)).depth_cue(0.25);
    let prepared = device.fit(Fvr::new(&volume).scene(scene))?.prepare(|_| {})?;
    let mut renderer = device.renderer(&prepared, ImageGeometry::covering(512, 512, volume.bounding_radius())?)?;
    let image = renderer.render(&View::looking(DVec3::new(0.5, -1.0, -0.45))?)?;
    let out = arg(2).unwrap_or_else(|| "gpu.png".into());
    io::save_image(&image, out.as_ref(), &Default::default())?;
    println!("{out}: {} {:?}", renderer.describe(), renderer.notes());
    Ok(())
}
