//! Shaded frames: one frame per shading model, with and without depth
//! cueing, for 64^3..256^3 volumes rendered to 256x256 and 512x512, trilinear,
//! sigma = 2, f32 (the paper's setting: the extra cost of shading is the
//! extra term volumes gathered at the same points). And the preprocessing
//! of the SH order 2 terms (smoothed gradient, term volumes, FFTs).
//!
//! `cargo bench --bench shading`. The 256^3 SH spectra take about 3.9 GB.

use std::hint::black_box;
use std::sync::Arc;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use fvr_core::kernel::Kernel;
use fvr_core::renderer::{Renderer, TermWeight};
use fvr_core::shading::{Light, Scene, ShadingModel, TermSet};
use fvr_core::spectrum::SpectralVolume;
use fvr_core::{DVec3, ImageGeometry, Volume};

mod common;

fn scene(model: ShadingModel, depth_cue: f64) -> Scene {
    Scene {
        model,
        ambient: 0.3,
        diffuse: 1.0,
        smoothing: 1.0,
        lights: vec![Light::new(DVec3::new(-1.0, 1.0, 1.0), 1.0).expect("fixed light")],
        environment: None,
        depth_cue,
        noise_floor: 0.0,
    }
}

fn frames(c: &mut Criterion) {
    let mut group = c.benchmark_group("shaded_frame");
    group.sample_size(20);
    for n in common::sizes() {
        let vol = common::volume(n);
        let v = common::view();
        // Spectra shared between the modes that use the same term set.
        let cases: [(&str, ShadingModel, &[f64]); 4] = [
            ("none", ShadingModel::None, &[0.0, 0.5]),
            ("hemispherical", ShadingModel::Hemispherical, &[0.0, 0.5]),
            ("gchs_baked", ShadingModel::Gchs, &[0.0, 0.5]),
            ("sh2", ShadingModel::Sh { order: 2 }, &[0.0, 0.5]),
        ];
        for (name, model, cues) in cases {
            let set = TermSet::plan(&scene(model, 0.0), false).expect("plan");
            let volumes = set.build_volumes(&vol, |_| {}).expect("terms");
            let refs: Vec<&Volume> = volumes.iter().collect();
            let spec = Arc::new(SpectralVolume::<f32>::build(&refs, Kernel::Trilinear, 2.0, |_| {}).expect("spectrum"));
            drop(volumes);
            for side in common::IMAGES {
                let geom = ImageGeometry::covering(side, side, vol.bounding_radius()).expect("fixed geometry");
                let mut r = Renderer::new(Arc::clone(&spec), geom);
                let mut img = r.new_image();
                for &cue in cues {
                    let sc = scene(model, cue);
                    let mut w = vec![TermWeight::constant(0.0); set.terms().len()];
                    set.weights(&sc, &mut w).expect("weights");
                    let em = set.emission(&sc, &w);
                    let id = if cue > 0.0 {
                        format!("{name}_depth_cue_{side}x{side}")
                    } else {
                        format!("{name}_{side}x{side}")
                    };
                    group.bench_with_input(BenchmarkId::new(id, format!("{n}^3")), &n, |b, _| {
                        b.iter(|| {
                            r.render_emission(black_box(&v), black_box(&em), &mut img)
                                .expect("frame")
                        })
                    });
                }
            }
        }
    }
    group.finish();
}

fn preprocess(c: &mut Criterion) {
    let mut group = c.benchmark_group("shading_preprocess");
    group.sample_size(10);
    let n = 128;
    let vol = common::volume(n);
    let set = TermSet::plan(&scene(ShadingModel::Sh { order: 2 }, 0.0), false).expect("plan");
    group.bench_with_input(
        BenchmarkId::new("sh2_terms_and_spectra", format!("{n}^3")),
        &n,
        |b, _| {
            b.iter(|| {
                let volumes = set.build_volumes(black_box(&vol), |_| {}).expect("terms");
                let refs: Vec<&Volume> = volumes.iter().collect();
                SpectralVolume::<f32>::build(&refs, Kernel::Trilinear, 2.0, |_| {}).expect("spectrum")
            })
        },
    );
    group.finish();
}

criterion_group!(benches, frames, preprocess);
criterion_main!(benches);
