//! One FVR frame (slice + term combination + inverse 2D FFT + crop) per
//! kernel, for 128^3 and 256^3 volumes rendered to 512x512, sigma = 2, f32.
//! The ray caster on the same view is the O(N^3) baseline.
//!
//! `cargo bench --bench frame`; `FVR_BENCH_512=1` adds 512^3 (about 4.3 GB
//! of spectrum per kernel).

use std::hint::black_box;
use std::sync::Arc;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use fvr_core::kernel::Kernel;
use fvr_core::phantom::Phantom;
use fvr_core::raycast::RayCaster;
use fvr_core::renderer::{Renderer, TermWeight};
use fvr_core::spectrum::SpectralVolume;
use fvr_core::{DVec3, ImageGeometry, View, Volume};

fn sizes() -> Vec<usize> {
    let mut s = vec![128, 256];
    if std::env::var_os("FVR_BENCH_512").is_some() {
        s.push(512);
    }
    s
}

/// A seeded blob phantom filling an n^3 unit-spacing grid.
pub fn volume(n: usize) -> Volume {
    let h = n as f64 / 2.0;
    Phantom::blobs([h, h, h], 12, 2002).sample([n, n, n], [1.0; 3], 1)
}

fn view() -> View {
    View::new(DVec3::new(0.5, -1.0, -0.45), DVec3::Z).expect("fixed view")
}

fn frame(c: &mut Criterion) {
    let mut group = c.benchmark_group("frame_512x512");
    group.sample_size(20);
    for n in sizes() {
        let vol = volume(n);
        let geom = ImageGeometry::covering(512, 512, vol.bounding_radius()).expect("fixed geometry");
        for kernel in [
            Kernel::Trilinear,
            Kernel::exp_semicircle(4, 2.0),
            Kernel::exp_semicircle(6, 2.0),
        ] {
            let spec = Arc::new(SpectralVolume::<f32>::build(&[&vol], kernel, 2.0, |_| {}).expect("spectrum"));
            let mut r = Renderer::new(spec, geom);
            let mut img = r.new_image();
            let v = view();
            let w = [TermWeight::constant(1.0)];
            let name = match kernel {
                Kernel::Trilinear => "trilinear".to_string(),
                Kernel::ExpSemicircle { width, .. } => format!("es{width}"),
                other => other.describe(),
            };
            group.bench_with_input(BenchmarkId::new(name, format!("{n}^3")), &n, |b, _| {
                b.iter(|| r.render(black_box(&v), black_box(&w), &mut img).expect("frame"))
            });
        }
    }
    group.finish();
}

fn raycast(c: &mut Criterion) {
    let mut group = c.benchmark_group("raycast_512x512");
    group.sample_size(10);
    for n in sizes() {
        let vol = volume(n);
        let geom = ImageGeometry::covering(512, 512, vol.bounding_radius()).expect("fixed geometry");
        let caster = RayCaster::default();
        // The padded copy is built once, as FVR's spectrum is: only the frame is timed.
        let prepared = caster.prepare(&vol);
        let v = view();
        let mut img = fvr_core::Image::new(512, 512);
        group.bench_with_input(BenchmarkId::new("trilinear_step_0.5", format!("{n}^3")), &n, |b, _| {
            b.iter(|| {
                caster
                    .render_prepared(black_box(&prepared), black_box(&v), &geom, &mut img)
                    .expect("raycast")
            })
        });
    }
    group.finish();
}

criterion_group!(benches, frame, raycast);
criterion_main!(benches);
