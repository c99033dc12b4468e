//! The frame's inverse 2D FFT alone (complex along v, complex-to-real
//! along u), for images of 256^2, 512^2 and 1024^2 of a 128^3 volume:
//! the part of a frame that does not depend on the kernel or the terms.
//!
//! Criterion times the renderer's own FFT stage
//! (`FrameTimings::inverse_fft`) with `iter_custom`.
//! `cargo bench --bench fft`.

use std::hint::black_box;
use std::sync::Arc;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use fvr_core::kernel::Kernel;
use fvr_core::renderer::{Renderer, TermWeight};
use fvr_core::spectrum::SpectralVolume;
use fvr_core::ImageGeometry;

mod common;

fn inverse_fft(c: &mut Criterion) {
    let mut group = c.benchmark_group("inverse_fft_2d");
    group.sample_size(30);
    let vol = common::volume(128);
    let spec = Arc::new(SpectralVolume::<f32>::build(&[&vol], Kernel::Trilinear, 2.0, |_| {}).expect("spectrum"));
    for side in [256, 512, 1024] {
        let geom = ImageGeometry::covering(side, side, vol.bounding_radius()).expect("geometry");
        let mut r = Renderer::new(Arc::clone(&spec), geom);
        let grid = r.frame_grid();
        let mut img = r.new_image();
        let (v, w) = (common::view(), [TermWeight::constant(1.0)]);
        let id = BenchmarkId::new("grid", format!("{}x{}", grid.mu, grid.mv));
        group.bench_function(id, |b| {
            b.iter_custom(|iters| {
                (0..iters).fold(Duration::ZERO, |t, _| {
                    t + r
                        .render(black_box(&v), black_box(&w), &mut img)
                        .expect("frame")
                        .inverse_fft
                })
            })
        });
    }
    group.finish();
}

criterion_group!(benches, inverse_fft);
criterion_main!(benches);
