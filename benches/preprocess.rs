//! Preprocessing: background, deapodization, padding and the real 3D FFT
//! of one term volume into the haloed half spectrum, sigma = 2, f32.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use fvr_core::kernel::Kernel;
use fvr_core::phantom::Phantom;
use fvr_core::spectrum::SpectralVolume;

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
    }
    group.finish();
}

criterion_group!(benches, preprocess);
criterion_main!(benches);
