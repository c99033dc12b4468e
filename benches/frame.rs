//! One FVR frame (slice + term combination + inverse 2D FFT + crop) per
//! kernel, for 64^3, 128^3 and 256^3 volumes rendered to 256x256 and
//! 512x512, sigma = 2, f32. The ray caster on the same view, the O(N^3)
//! baseline, is `benches/raycast.rs`.
//!
//! `cargo bench --bench frame`; `FVR_BENCH_512=1` adds 512^3 (about 4.3 GB
//! of spectrum per kernel).

use std::hint::black_box;
use std::sync::Arc;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use fvr_core::kernel::Kernel;
use fvr_core::renderer::{Renderer, TermWeight};
use fvr_core::spectrum::SpectralVolume;
use fvr_core::ImageGeometry;

mod common;

fn frame(c: &mut Criterion) {
    let mut group = c.benchmark_group("frame");
    group.sample_size(20);
    for n in common::sizes() {
        let vol = common::volume(n);
        for kernel in [
            Kernel::Trilinear,
            Kernel::exp_semicircle(4, 2.0),
            Kernel::exp_semicircle(6, 2.0),
        ] {
            let spec = Arc::new(SpectralVolume::<f32>::build(&[&vol], kernel, 2.0, |_| {}).expect("spectrum"));
            let name = kernel.choice().to_string();
            for side in common::IMAGES {
                let geom = ImageGeometry::covering(side, side, vol.bounding_radius()).expect("fixed geometry");
                let mut r = Renderer::new(Arc::clone(&spec), geom);
                let mut img = r.new_image();
                let v = common::view();
                let w = [TermWeight::constant(1.0)];
                let id = BenchmarkId::new(format!("{name}_{side}x{side}"), format!("{n}^3"));
                group.bench_function(id, |b| {
                    b.iter(|| r.render(black_box(&v), black_box(&w), &mut img).expect("frame"))
                });
            }
        }
    }
    group.finish();
}

criterion_group!(benches, frame);
criterion_main!(benches);
