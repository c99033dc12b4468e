//! A volume whose full spectrum exceeds the memory budget still renders at
//! the resolution the image needs: a synthetic 512^3 volume, evaluated one
//! plane at a time (it is never held whole), is transformed into the band a
//! 256^2 image shows under a 1 GiB budget, and the frame is checked against
//! the closed-form projection.
//!
//! This file holds one test so the process's peak memory (VmHWM) is its alone.

use std::sync::Arc;

use fvr_core::phantom::{Blob, Phantom};
use fvr_core::plan::{Crop, PlanError, PlanRequest, RenderPlan};
use fvr_core::renderer::{Renderer, TermWeight};
use fvr_core::spectrum::SpectralVolume;
use fvr_core::volume::PlaneSource;
use fvr_core::{DVec3, ImageGeometry, View};
use glam::DMat3;

const N: usize = 512;

/// Axis-aligned Gaussian blobs sampled at the voxel centres, evaluated per
/// plane from separable per-axis tables (`N` values per blob and axis).
struct BlobVolume {
    phantom: Phantom,
    /// `[blob][axis][index]`.
    tables: Vec<[Vec<f32>; 3]>,
}

impl BlobVolume {
    fn new() -> Self {
        // Fixed blobs well inside the box, 6..30 voxels wide (1.7..8.7
        // pixels of the 256^2 image, so the image's band holds their spectra).
        let spec: [([f64; 3], [f64; 3], f64); 7] = [
            ([0.0, 0.0, 0.0], [30.0, 22.0, 26.0], 1.0),
            ([-90.0, 40.0, 20.0], [12.0, 18.0, 9.0], 0.8),
            ([100.0, -60.0, -30.0], [20.0, 8.0, 14.0], 1.5),
            ([30.0, 120.0, -80.0], [6.0, 6.0, 6.0], 2.0),
            ([-40.0, -110.0, 90.0], [16.0, 25.0, 10.0], -0.6),
            ([140.0, 90.0, 110.0], [9.0, 14.0, 20.0], 1.2),
            ([-130.0, -20.0, -120.0], [24.0, 10.0, 7.0], 0.9),
        ];
        let blobs: Vec<Blob> = spec
            .iter()
            .map(|&(c, s, a)| Blob::new(DVec3::from_array(c), DVec3::from_array(s), DMat3::IDENTITY, a))
            .collect();
        let centre = (N as f64 - 1.0) / 2.0;
        let tables = blobs
            .iter()
            .map(|b| {
                std::array::from_fn(|a| {
                    (0..N)
                        .map(|i| {
                            let x = i as f64 - centre - b.center[a];
                            let g = (-0.5 * (x / b.sigmas[a]).powi(2)).exp();
                            (if a == 2 { b.amplitude * g } else { g }) as f32
                        })
                        .collect()
                })
            })
            .collect();
        Self {
            phantom: Phantom {
                ellipsoids: Vec::new(),
                blobs,
            },
            tables,
        }
    }
}

impl PlaneSource for BlobVolume {
    fn dims(&self) -> [usize; 3] {
        [N; 3]
    }
    fn spacing(&self) -> [f64; 3] {
        [1.0; 3]
    }
    fn plane(&self, k: usize, out: &mut [f32]) {
        out.iter_mut().for_each(|v| *v = 0.0);
        for [gx, gy, gz] in &self.tables {
            let wk = gz[k];
            if wk.abs() < 1e-30 {
                continue;
            }
            for (row, &gj) in out.chunks_exact_mut(N).zip(gy) {
                let w = wk * gj;
                for (o, &g) in row.iter_mut().zip(gx) {
                    *o += w * g;
                }
            }
        }
    }
}

/// Peak resident memory of this process (Linux), in bytes.
fn peak_rss() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

#[test]
fn a_512_cubed_volume_renders_in_the_image_band_under_a_1_gib_budget() {
    let source = BlobVolume::new();
    let radius = source.phantom_radius();
    let geom = ImageGeometry::covering(256, 256, radius).unwrap();
    let limit = 1u64 << 30;
    let request = PlanRequest {
        memory_limit: limit,
        oversampling: Some(2.0),
        ..Default::default()
    };
    // The whole spectrum does not fit the budget...
    let whole = RenderPlan::choose([N; 3], 1, &request);
    let Err(PlanError::TooLarge { need, .. }) = whole else {
        panic!("the whole spectrum should exceed 1 GiB: {whole:?}")
    };
    // ...the band the image shows does.
    let plan = RenderPlan::choose(
        [N; 3],
        1,
        &PlanRequest {
            crop: Some(Crop {
                pixel_size: geom.pixel_size,
                spacing: [1.0; 3],
                always: false,
            }),
            ..request
        },
    )
    .unwrap();
    assert!(plan.is_cropped() && plan.spectrum_bytes() <= limit);
    let before = peak_rss();
    let t = std::time::Instant::now();
    let sources: [&dyn PlaneSource; 1] = [&source];
    let spectrum =
        SpectralVolume::<f32>::build_band(&sources, plan.kernel, plan.sigma, plan.shape.band, |_| {}).unwrap();
    let t_build = t.elapsed();
    assert_eq!(spectrum.bytes(), plan.spectrum_bytes());
    let mut renderer = Renderer::new(Arc::new(spectrum), geom);
    let mut image = renderer.new_image();
    let mut worst = 0.0f64;
    for d in [[1.0, -0.5, -0.3], [0.2, 0.9, -0.4], [0.0, 0.0, 1.0]] {
        let view = View::looking(DVec3::from_array(d)).unwrap();
        renderer
            .render(&view, &[TermWeight::constant(1.0)], &mut image)
            .unwrap();
        let exact = source.phantom.project(&view, &geom);
        let (mut num, mut den) = (0.0f64, 0.0f64);
        for (&a, &b) in image.data().iter().zip(exact.data()) {
            num += (a as f64 - b as f64).powi(2);
            den += (b as f64).powi(2);
        }
        worst = worst.max((num / den).sqrt());
    }
    let peak = peak_rss();
    let mib = |b: u64| b as f64 / (1u64 << 20) as f64;
    println!(
        "512^3 -> 256^2, {} at sigma {}: band {:?} of {:?}; spectrum {:.0} MiB, predicted peak {:.0} MiB \
         (whole spectrum {:.0} MiB, budget {:.0} MiB); built in {:.1} s; peak RSS {} (before the build {}); \
         worst relative RMSE vs the closed form {worst:.2e}",
        plan.kernel.describe(),
        plan.sigma,
        plan.shape.band,
        plan.shape.grid.map(|m| m / 2),
        mib(plan.spectrum_bytes()),
        mib(plan.peak_bytes([N; 3])),
        mib(need),
        mib(limit),
        t_build.as_secs_f64(),
        peak.map_or("unknown".into(), |p| format!("{:.0} MiB", mib(p))),
        before.map_or("unknown".into(), |p| format!("{:.0} MiB", mib(p))),
    );
    // The predicted worst case of the plan's kernel (white noise) bounds smooth blobs.
    assert!(worst <= plan.predicted_error, "{worst:e} > {:e}", plan.predicted_error);
    if let Some(p) = peak {
        // Everything this process ever held stays below half the whole
        // spectrum: the full-resolution spectrum never existed.
        assert!(p < need / 2, "peak {:.0} MiB", mib(p));
    }
}

impl BlobVolume {
    fn phantom_radius(&self) -> f64 {
        (3.0f64).sqrt() * N as f64 / 2.0
    }
}
