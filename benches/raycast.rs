//! The ray caster (trilinear, step 0.5 voxel, multi-threaded over rows):
//! the spatial-domain O(N^3) baseline of every FVR frame, on the same
//! volumes, view and images as `benches/frame.rs`. The padded copy it
//! reads is built once, outside the timed frame, as FVR's spectrum is.
//!
//! `cargo bench --bench raycast`; `FVR_BENCH_512=1` adds 512^3.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use fvr_core::raycast::RayCaster;
use fvr_core::ImageGeometry;

mod common;

fn raycast(c: &mut Criterion) {
    let mut group = c.benchmark_group("raycast");
    group.sample_size(10);
    for n in common::sizes() {
        let vol = common::volume(n);
        let caster = RayCaster::default();
        // The padded copy is built once, as FVR's spectrum is: only the frame is timed.
        let prepared = caster.prepare(&vol);
        let v = common::view();
        for side in common::IMAGES {
            let geom = ImageGeometry::covering(side, side, vol.bounding_radius()).expect("fixed geometry");
            let mut img = fvr_core::Image::new(side, side);
            let id = BenchmarkId::new(format!("trilinear_step_0.5_{side}x{side}"), format!("{n}^3"));
            group.bench_function(id, |b| {
                b.iter(|| {
                    caster
                        .render_prepared(black_box(&prepared), black_box(&v), &geom, &mut img)
                        .expect("raycast")
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, raycast);
criterion_main!(benches);
