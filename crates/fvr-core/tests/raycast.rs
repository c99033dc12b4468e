//! The reference ray caster against closed forms and an independent,
//! deliberately naive re-implementation of the same contract.
//!
//! Run with `--nocapture` to see the measured errors.

use fvr_core::geometry::{box_chord, box_interval};
use fvr_core::image::{relative_max_error, relative_rmse};
use fvr_core::phantom::{Blob, Phantom};
use fvr_core::raycast::{Interpolation, RayCaster, RaycastError};
use fvr_core::{DVec3, Image, ImageGeometry, View, Volume};
use glam::DMat3;

const BOTH: [Interpolation; 2] = [Interpolation::Trilinear, Interpolation::Tricubic];

/// The anisotropic test grid: 40 x 52 x 36 voxels of (1.0, 0.8, 1.3), a box
/// of half-extent 20 x 20.8 x 23.4.
const DIMS: [usize; 3] = [40, 52, 36];
const SPACING: [f64; 3] = [1.0, 0.8, 1.3];

fn caster(step: f64, interpolation: Interpolation) -> RayCaster {
    RayCaster::new(step, interpolation)
}

/// Three rotated blobs for the [`DIMS`] box with standard deviations of
/// 3.75 to 5 world units (3.75-5 x voxels, 4.7-6.3 y, 2.9-3.8 z): smooth on
/// the grid, and at least ~3.6 directional sigma from every face, so the
/// part of the closed form outside the box is ~1e-5 of the total.
fn smooth_blobs() -> Phantom {
    let blob = |c: [f64; 3], s: [f64; 3], az: f64, ay: f64, a: f64| {
        let rot = DMat3::from_rotation_z(az) * DMat3::from_rotation_y(ay);
        Blob::new(DVec3::from_array(c), DVec3::from_array(s) * 1.25, rot, a)
    };
    Phantom {
        ellipsoids: Vec::new(),
        blobs: vec![
            blob([2.0, -3.0, 1.0], [3.0, 4.0, 3.5], 0.4, 0.9, 1.0),
            blob([-3.0, 2.5, -2.0], [4.0, 3.0, 3.2], -1.1, 0.3, 0.7),
            blob([1.0, 3.0, 4.0], [3.2, 3.6, 4.0], 2.0, -0.6, 0.5),
        ],
    }
}

/// A direction rounded to two decimals, for printing.
fn rounded(d: DVec3) -> [f64; 3] {
    d.to_array().map(|v| (v * 100.0).round() / 100.0)
}

fn oblique() -> View {
    View::looking(DVec3::new(0.6, -0.5, 0.62)).unwrap()
}

#[test]
fn constant_volume_integrates_to_the_chord() {
    // Bound 1e-6 relative per pixel: the midpoint sum of a constant over
    // steps that exactly fill the chord is c * chord up to f64 rounding; the
    // f32 output adds 6e-8.
    let c = 2.5f32;
    let vol = Volume::from_vec(DIMS, SPACING, vec![c; DIMS.iter().product()]).unwrap();
    let h = vol.half_extent();
    let views = [
        ("oblique", oblique()),
        ("along x", View::looking(DVec3::X).unwrap()),
        ("along -z", View::new(-DVec3::Z, DVec3::Y).unwrap()),
    ];
    // A little wider than the box, so some rays miss and some graze.
    let geom = ImageGeometry::covering(61, 53, 1.05 * vol.bounding_radius()).unwrap();
    for interp in BOTH {
        for (name, view) in &views {
            let img = caster(0.5, interp).render_new(&vol, view, &geom).unwrap();
            let (mut worst, mut hits, mut misses) = (0.0f64, 0, 0);
            for r in 0..geom.height {
                for col in 0..geom.width {
                    let want = c as f64 * box_chord(geom.pixel_center(view, col, r), view.direction(), h);
                    let got = img.get(col, r) as f64;
                    if want > 0.0 {
                        worst = worst.max((got - want).abs() / want);
                        hits += 1;
                    } else {
                        assert_eq!(got, 0.0, "a ray that misses the box must give 0");
                        misses += 1;
                    }
                }
            }
            println!("constant {c}, {interp}, {name}: {hits} hits, {misses} misses, max relative error {worst:.3e}");
            assert!(hits > 0 && misses > 0);
            assert!(worst < 1e-6, "{interp} {name}: {worst:e}");
        }
    }
}

#[test]
fn axis_view_of_blobs_matches_closed_form() {
    // Bounds 1e-2 (trilinear) and 1e-3 (tricubic): the interpolation error
    // of blobs 4-6 voxels wide (trilinear's smoothing costs ~0.1 / sigma^2
    // with sigma in voxels; Catmull-Rom's is an order of magnitude less).
    // Pixels (0.7) are not aligned with voxel columns, so the in-plane
    // interpolation is exercised.
    let phantom = smooth_blobs();
    let vol = phantom.sample(DIMS, SPACING, 1);
    let view = View::looking(DVec3::Y).unwrap();
    let geom = ImageGeometry::covering(64, 64, 24.0).unwrap();
    let truth = phantom.project(&view, &geom);
    for (interp, bound) in [(Interpolation::Trilinear, 1e-2), (Interpolation::Tricubic, 1e-3)] {
        let img = RayCaster {
            interpolation: interp,
            ..RayCaster::default()
        }
        .render_new(&vol, &view, &geom)
        .unwrap();
        let err = relative_rmse(img.data(), truth.data());
        println!("axis view (+y), {interp}, step 0.5: relative RMSE {err:.3e} (bound {bound:e})");
        assert!(err < bound);
    }
}

#[test]
fn oblique_anisotropic_blobs_match_closed_form() {
    // Bounds as in the axis test; here all three axes interpolate and the
    // spacing differs per axis, so a mix-up of axes or spacings would show
    // as an error of order 1.
    let phantom = smooth_blobs();
    let vol = phantom.sample(DIMS, SPACING, 1);
    let geom = ImageGeometry::covering(72, 64, vol.bounding_radius()).unwrap();
    for view in [
        oblique(),
        View::new(DVec3::new(-0.3, 0.8, -0.5), DVec3::new(0.2, 0.1, 1.0)).unwrap(),
    ] {
        let truth = phantom.project(&view, &geom);
        for (interp, bound) in [(Interpolation::Trilinear, 1e-2), (Interpolation::Tricubic, 1e-3)] {
            for step in [0.5, 0.25] {
                let img = caster(step, interp).render_new(&vol, &view, &geom).unwrap();
                let err = relative_rmse(img.data(), truth.data());
                let max = relative_max_error(img.data(), truth.data());
                println!(
                    "oblique {:?}, {interp}, step {step}: relative RMSE {err:.3e}, max {max:.3e} (bound {bound:e})",
                    rounded(view.direction())
                );
                assert!(err < bound);
            }
        }
    }
}

#[test]
fn step_refinement_converges() {
    // Halving the step must shrink the change between successive images:
    // the midpoint rule is second order on smooth integrands, and the
    // trilinear interpolant's kinks at cell faces still leave it at least
    // first order. Bound: each change at most 0.6 of the previous one.
    let phantom = smooth_blobs();
    let vol = phantom.sample(DIMS, SPACING, 1);
    let view = oblique();
    let geom = ImageGeometry::covering(48, 48, vol.bounding_radius()).unwrap();
    let truth = phantom.project(&view, &geom);
    for interp in BOTH {
        let steps = [2.0, 1.0, 0.5, 0.25, 0.125];
        let imgs: Vec<Image> = steps
            .iter()
            .map(|&s| caster(s, interp).render_new(&vol, &view, &geom).unwrap())
            .collect();
        let mut prev = f64::INFINITY;
        for n in 1..steps.len() {
            let change = relative_rmse(imgs[n].data(), imgs[n - 1].data());
            let err = relative_rmse(imgs[n].data(), truth.data());
            println!(
                "{interp}: step {} -> {}: change {change:.3e}, error vs closed form {err:.3e}",
                steps[n - 1],
                steps[n]
            );
            assert!(change < 0.6 * prev, "{interp}: change {change:e} after {prev:e}");
            prev = change;
        }
    }
}

#[test]
fn single_voxel_conserves_mass() {
    // Both interpolants' kernels integrate to one, so the 3D integral of a
    // single voxel v is v sx sy sz, and so is the integral of its projection
    // over the image plane. Measured by the pixel sum times the pixel area;
    // loose bound 2e-3 for the two quadratures: the midpoint rule along the
    // rays crosses the kinks of the tent (trilinear) or of its second
    // derivative (cubic), which costs O(step^2) and does not average out
    // along an axis (~6e-3 at step 0.25 along z, hence step 0.1 here), and
    // pixels of 0.05 world over a support ~3 across.
    let (nx, ny, nz) = (17, 15, 13);
    let v = 5.0f32;
    let mut values = vec![0.0f32; nx * ny * nz];
    values[(6 * ny + 7) * nx + 8] = v; // voxel (8, 7, 6): the centre, at the origin
    let vol = Volume::from_vec([nx, ny, nz], SPACING, values).unwrap();
    let want = v as f64 * vol.voxel_volume();
    let geom = ImageGeometry::new(120, 120, 0.05).unwrap();
    for interp in BOTH {
        for view in [oblique(), View::looking(DVec3::Z).unwrap()] {
            let img = caster(0.1, interp).render_new(&vol, &view, &geom).unwrap();
            let got: f64 = img.data().iter().map(|&x| x as f64).sum::<f64>() * geom.pixel_size * geom.pixel_size;
            let rel = (got - want).abs() / want;
            println!(
                "single voxel, {interp}, view {:?}: mass {got:.6} vs {want:.6}, relative {rel:.3e}",
                rounded(view.direction())
            );
            assert!(rel < 2e-3);
        }
    }
}

#[test]
fn bad_steps_and_sizes_are_errors() {
    let vol = Volume::from_vec([4, 4, 4], [1.0; 3], vec![1.0; 64]).unwrap();
    let view = oblique();
    let geom = ImageGeometry::new(8, 8, 1.0).unwrap();
    for step in [0.0, -0.5, f64::NAN, f64::INFINITY, 1e-9] {
        let err = caster(step, Interpolation::Trilinear)
            .render_new(&vol, &view, &geom)
            .unwrap_err();
        assert!(matches!(err, RaycastError::BadStep(_)), "step {step}: {err}");
        println!("step {step}: {err}");
    }
    let mut wrong = Image::new(8, 7);
    let err = RayCaster::default().render(&vol, &view, &geom, &mut wrong).unwrap_err();
    assert!(matches!(err, RaycastError::ImageSizeMismatch { .. }), "{err}");
    println!("{err}");
}

/// A deliberately naive ray caster: world-to-index per sample, `floor`, and
/// clamped taps read through `Volume::get`. Slow and obviously right.
fn naive(vol: &Volume, view: &View, geom: &ImageGeometry, step: f64, interp: Interpolation) -> Image {
    let [nx, ny, nz] = vol.dims();
    let s = vol.spacing();
    let h = vol.half_extent();
    let step_world = step * s[0].min(s[1]).min(s[2]);
    let tap = |i: i64, j: i64, k: i64| {
        let c = |q: i64, n: usize| q.clamp(0, n as i64 - 1) as usize;
        vol.get(c(i, nx), c(j, ny), c(k, nz)) as f64
    };
    let weights = |t: f64| -> Vec<(i64, f64)> {
        match interp {
            Interpolation::Trilinear => vec![(0, 1.0 - t), (1, t)],
            Interpolation::Tricubic => {
                // Keys' cubic with a = -1/2, evaluated from its definition.
                let k = |x: f64| {
                    let x = x.abs();
                    if x < 1.0 {
                        1.5 * x * x * x - 2.5 * x * x + 1.0
                    } else if x < 2.0 {
                        -0.5 * x * x * x + 2.5 * x * x - 4.0 * x + 2.0
                    } else {
                        0.0
                    }
                };
                (-1..=2).map(|m| (m, k(t - m as f64))).collect()
            }
        }
    };
    let mut out = Image::new(geom.width, geom.height);
    let d = view.direction();
    for r in 0..geom.height {
        for c in 0..geom.width {
            let o = geom.pixel_center(view, c, r);
            let (t0, t1) = box_interval(o, d, h);
            if t1 <= t0 {
                continue;
            }
            let n = ((t1 - t0) / step_world).ceil().max(1.0) as usize;
            let dt = (t1 - t0) / n as f64;
            let mut sum = 0.0;
            for m in 0..n {
                let p = o + (t0 + (m as f64 + 0.5) * dt) * d;
                let u = [
                    p.x / s[0] + (nx as f64 - 1.0) / 2.0,
                    p.y / s[1] + (ny as f64 - 1.0) / 2.0,
                    p.z / s[2] + (nz as f64 - 1.0) / 2.0,
                ];
                let f = u.map(f64::floor);
                let (wx, wy, wz) = (weights(u[0] - f[0]), weights(u[1] - f[1]), weights(u[2] - f[2]));
                let (i, j, k) = (f[0] as i64, f[1] as i64, f[2] as i64);
                for &(dz, az) in &wz {
                    for &(dy, ay) in &wy {
                        for &(dx, ax) in &wx {
                            sum += az * ay * ax * tap(i + dx, j + dy, k + dz);
                        }
                    }
                }
            }
            out.data_mut()[r * geom.width + c] = (sum * dt) as f32;
        }
    }
    out
}

#[test]
fn matches_a_naive_implementation_of_the_contract() {
    // Bound 1e-6 relative max: the two differ only in rounding (positions
    // from a precomputed start vs per sample, the floor trick vs `floor`).
    // Random voxels make clamp-to-edge, the face cells and any index or
    // axis mix-up visible; the image is wider than the box, so rays graze
    // faces and corners.
    let (nx, ny, nz) = (9, 12, 7);
    let mut state = 0x1234_5678u64;
    let values: Vec<f32> = (0..nx * ny * nz)
        .map(|_| {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (state >> 40) as f32 / (1u64 << 24) as f32
        })
        .collect();
    let vol = Volume::from_vec([nx, ny, nz], [1.1, 0.7, 1.6], values).unwrap();
    let geom = ImageGeometry::covering(37, 41, 1.1 * vol.bounding_radius()).unwrap();
    let views = [
        oblique(),
        View::looking(DVec3::new(-1.0, 0.2, 0.05)).unwrap(),
        View::looking(DVec3::Z).unwrap(),
    ];
    for interp in BOTH {
        for view in &views {
            for step in [0.5, 0.3] {
                let fast = caster(step, interp).render_new(&vol, view, &geom).unwrap();
                let slow = naive(&vol, view, &geom, step, interp);
                let err = relative_max_error(fast.data(), slow.data());
                println!(
                    "vs naive, {interp}, step {step}, view {:?}: relative max error {err:.3e}",
                    rounded(view.direction())
                );
                assert!(err < 1e-6);
            }
        }
    }
}

#[test]
fn prepared_and_one_shot_renders_agree() {
    let phantom = smooth_blobs();
    let vol = phantom.sample(DIMS, SPACING, 1);
    let view = oblique();
    let geom = ImageGeometry::covering(33, 31, vol.bounding_radius()).unwrap();
    for interp in BOTH {
        let rc = caster(0.5, interp);
        let prepared = rc.prepare(&vol);
        assert_eq!(prepared.dims(), DIMS);
        let mut a = Image::new(33, 31);
        rc.render_prepared(&prepared, &view, &geom, &mut a).unwrap();
        let mut b = Image::new(33, 31);
        rc.render(&vol, &view, &geom, &mut b).unwrap();
        assert_eq!(a, b);
        assert_eq!(a, rc.render_new(&vol, &view, &geom).unwrap());
    }
    // The sample count follows the stepping rule: ceil(chord / h) per ray.
    let rc = caster(0.7, Interpolation::Trilinear);
    let h = 0.7 * 0.8;
    let mut want = 0u64;
    for r in 0..geom.height {
        for c in 0..geom.width {
            let chord = box_chord(geom.pixel_center(&view, c, r), view.direction(), vol.half_extent());
            if chord > 0.0 {
                want += (chord / h).ceil() as u64;
            }
        }
    }
    let got = rc.sample_count(DIMS, SPACING, &view, &geom).unwrap();
    println!("sample count {got} (by hand {want})");
    assert_eq!(got, want);
}

#[test]
fn interpolation_names_round_trip() {
    for i in BOTH {
        assert_eq!(i.to_string().parse::<Interpolation>().unwrap(), i);
    }
    assert!("nearest".parse::<Interpolation>().is_err());
}

/// The depth-cue weight `g = 1 - C (t + R) / (2R)` at ray parameter `t`
/// (pixel rays start in the image plane through the origin, so `t = view . x`).
fn cue_weight(cue: f64, radius: f64, t: f64) -> f64 {
    1.0 - cue * (t + radius) / (2.0 * radius)
}

#[test]
fn depth_cued_constant_volume_integrates_the_cue_over_the_chord() {
    // g is linear in t, so the integral of c g over the chord [t0, t1] is
    // c (t1 - t0) (g(t0) + g(t1)) / 2, and the midpoint rule is exact for a
    // linear integrand: bound 1e-6 of c x chord per pixel, as for the uncued
    // constant (f64 sums, f32 output).
    let c = 1.5f32;
    let vol = Volume::from_vec(DIMS, SPACING, vec![c; DIMS.iter().product()]).unwrap();
    let (h, radius) = (vol.half_extent(), vol.bounding_radius());
    let geom = ImageGeometry::covering(45, 39, 1.05 * radius).unwrap();
    let views = [
        ("oblique", oblique()),
        ("along -z", View::new(-DVec3::Z, DVec3::Y).unwrap()),
        ("diagonal", View::looking(DVec3::new(1.0, 1.0, 1.0)).unwrap()),
    ];
    for interp in BOTH {
        for cue in [0.5, 1.0] {
            for (name, view) in &views {
                let img = caster(0.5, interp)
                    .with_depth_cue(cue)
                    .render_new(&vol, view, &geom)
                    .unwrap();
                let mut worst = 0.0f64;
                for r in 0..geom.height {
                    for col in 0..geom.width {
                        let o = geom.pixel_center(view, col, r);
                        let (t0, t1) = box_interval(o, view.direction(), h);
                        let got = img.get(col, r) as f64;
                        if t1 > t0 {
                            let chord = c as f64 * (t1 - t0);
                            let want = chord * 0.5 * (cue_weight(cue, radius, t0) + cue_weight(cue, radius, t1));
                            worst = worst.max((got - want).abs() / chord);
                        } else {
                            assert_eq!(got, 0.0, "a ray that misses the box must give 0");
                        }
                    }
                }
                println!("depth cue {cue}, constant {c}, {interp}, {name}: max error {worst:.3e} of c x chord");
                assert!(worst < 1e-6, "{interp} cue {cue} {name}: {worst:e}");
            }
        }
    }
}

#[test]
fn depth_cued_blobs_match_closed_form() {
    // Along o + t d a Gaussian is a 1D Gaussian in t with mean
    // t_bar = -(d . Q (o - c)) / (d . Q d), Q the inverse covariance, so
    // integral (g0 - g1 t) b dt = (g0 - g1 t_bar) integral b dt exactly.
    // Bounds as for the uncued blobs (1e-2 trilinear, 1e-3 tricubic): the
    // cue multiplies the integrand by a smooth weight in [0, 1] and adds no
    // error of its own (measured at step 0.25: trilinear 6.5e-3, tricubic
    // 1.3e-4 to 1.6e-4, as without the cue; the uncued image is 0.33 (C =
    // 0.5) and 1.0 (C = 1) from the cued truth).
    let phantom = smooth_blobs();
    let vol = phantom.sample(DIMS, SPACING, 1);
    let radius = vol.bounding_radius();
    let geom = ImageGeometry::covering(64, 60, radius).unwrap();
    for view in [
        oblique(),
        View::new(DVec3::new(-0.3, 0.8, -0.5), DVec3::new(0.2, 0.1, 1.0)).unwrap(),
    ] {
        let d = view.direction();
        let truth = |cue: f64| {
            let mut img = Image::new(geom.width, geom.height);
            for (i, px) in img.data_mut().iter_mut().enumerate() {
                let o = geom.pixel_center(&view, i % geom.width, i / geom.width);
                let v: f64 = phantom
                    .blobs
                    .iter()
                    .map(|b| {
                        let q = b.covariance().inverse();
                        let t_bar = -d.dot(q * (o - b.center)) / d.dot(q * d);
                        cue_weight(cue, radius, t_bar) * b.line_integral(o, d)
                    })
                    .sum();
                *px = v as f32;
            }
            img
        };
        let plain = caster(0.25, Interpolation::Tricubic)
            .render_new(&vol, &view, &geom)
            .unwrap();
        for cue in [0.5, 1.0] {
            let exact = truth(cue);
            let uncued = relative_rmse(plain.data(), exact.data());
            for (interp, bound) in [(Interpolation::Trilinear, 1e-2), (Interpolation::Tricubic, 1e-3)] {
                let img = caster(0.25, interp)
                    .with_depth_cue(cue)
                    .render_new(&vol, &view, &geom)
                    .unwrap();
                let err = relative_rmse(img.data(), exact.data());
                println!(
                    "depth cue {cue}, view {:?}, {interp}: relative RMSE {err:.3e} (bound {bound:e}; uncued image {uncued:.3e})",
                    rounded(d)
                );
                assert!(err < bound, "{interp} cue {cue}: {err:e}");
                // The cue must matter.
                assert!(uncued > 10.0 * err, "cue {cue} changed little: {uncued:e} vs {err:e}");
            }
        }
    }
}

#[test]
fn depth_cue_zero_changes_nothing_and_bad_cues_are_errors() {
    let phantom = smooth_blobs();
    let vol = phantom.sample(DIMS, SPACING, 1);
    let view = oblique();
    let geom = ImageGeometry::covering(24, 20, vol.bounding_radius()).unwrap();
    let rc = caster(0.5, Interpolation::Tricubic);
    assert_eq!(rc.depth_cue, 0.0);
    assert_eq!(
        rc.render_new(&vol, &view, &geom).unwrap(),
        rc.with_depth_cue(0.0).render_new(&vol, &view, &geom).unwrap()
    );
    for cue in [-0.1, 1.5, f64::NAN, f64::INFINITY] {
        let err = rc.with_depth_cue(cue).render_new(&vol, &view, &geom).unwrap_err();
        assert!(matches!(err, RaycastError::BadDepthCue(_)), "cue {cue}: {err}");
        println!("cue {cue}: {err}");
    }
}
