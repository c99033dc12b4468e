//! Preprocessing: background, deapodization, padding and the real 3D FFT
//! of one term volume into the haloed half spectrum, sigma = 2, f32: the
//! whole spectrum, and only the band an image of half the volume's side shows.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use fvr_core::kernel::Kernel;
use fvr_core::phantom::Phantom;
use fvr_core::spectrum::{image_band, SpectralVolume, SpectrumShape};
use fvr_core::volume::PlaneSource;
use fvr_core::ImageGeometry;

fn preprocess(c: &mut Criterion) {
    let mut group = c.benchmark_group("preprocess");
    group.sample_size(10);
    let mut sizes = vec![64usize, 128, 256];
    if std::env::var_os("FVR_BENCH_512").is_some() {
        sizes.push(512);
    }
    for n in sizes {
        let h = n as f64 / 2.0;
        let vol = Phantom::blobs([h, h, h], 12, 2002).sample([n, n, n], [1.0; 3], 1);
        let kernel = Kernel::exp_semicircle(6, 2.0);
        group.bench_with_input(BenchmarkId::new("es6_sigma2", format!("{n}^3")), &n, |b, _| {
            b.iter(|| SpectralVolume::<f32>::build(&[black_box(&vol)], kernel, 2.0, |_| {}).expect("spectrum"))
        });
        // Only the band an (n/2)^2 image covering the volume shows (`--band image`).
        let geom = ImageGeometry::covering(n / 2, n / 2, vol.bounding_radius()).expect("geometry");
        let grid = SpectrumShape::new(vol.dims(), 2.0, kernel.width(), 1).grid;
        let band = image_band(grid, vol.spacing(), geom.pixel_size);
        group.bench_with_input(
            BenchmarkId::new("es6_sigma2_image_band", format!("{n}^3 for {}^2", n / 2)),
            &n,
            |b, _| {
                b.iter(|| {
                    let sources: [&dyn PlaneSource; 1] = [black_box(&vol)];
                    SpectralVolume::<f32>::build_band(&sources, kernel, 2.0, band, |_| {}).expect("spectrum")
                })
            },
        );
    }
    group.finish();
}

criterion_group!(benches, preprocess);
criterion_main!(benches);
