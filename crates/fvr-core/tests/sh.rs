//! Shading building blocks: real spherical harmonics and SH lighting,
//! environment maps (EXR), analytic smoothed blob gradients, and the
//! spatial-domain emission projector.
//!
//! Run with `--nocapture` to see the measured figures.

use std::f64::consts::PI;
use std::path::PathBuf;

use crate::common;

use common::{gauss_legendre, Rng};
use fvr_core::image::relative_rmse;
use fvr_core::io::{load_env_map, EnvMap, EnvMapError};
use fvr_core::phantom::{Blob, Ellipsoid, Phantom};
use fvr_core::reference::{project_emission, project_emission_f64};
use fvr_core::sh::{
    clamped_cosine_band, coefficient_count, eval_basis, project_environment, ShError, ShLighting, MAX_ORDER,
};
use fvr_core::{DVec3, ImageGeometry, View};
use glam::{DMat3, DQuat};

// ---------------------------------------------------------------- helpers

impl Rng {
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    /// Uniform on the sphere.
    fn direction(&mut self) -> DVec3 {
        let z = self.range(-1.0, 1.0);
        let phi = self.range(0.0, 2.0 * PI);
        let s = (1.0 - z * z).sqrt();
        DVec3::new(s * phi.cos(), s * phi.sin(), z)
    }

    fn rotation(&mut self) -> DMat3 {
        let axis = self.direction();
        DMat3::from_quat(DQuat::from_axis_angle(axis, self.range(0.0, 2.0 * PI)))
    }
}

fn basis(order: usize, n: DVec3) -> Vec<f64> {
    let mut y = vec![0.0; coefficient_count(order)];
    eval_basis(order, n, &mut y);
    y
}

/// Legendre polynomial `P_l(t)`.
fn legendre(l: usize, t: f64) -> f64 {
    let (mut p0, mut p1) = (1.0, t);
    if l == 0 {
        return 1.0;
    }
    for k in 2..=l {
        let k = k as f64;
        let p2 = ((2.0 * k - 1.0) * t * p1 - (k - 1.0) * p0) / k;
        p0 = p1;
        p1 = p2;
    }
    p1
}

/// Associated Legendre `P_l^m(t)`, `m >= 0`, without the Condon-Shortley phase.
fn assoc_legendre(l: usize, m: usize, t: f64) -> f64 {
    let s = (1.0 - t * t).max(0.0).sqrt();
    let mut pmm = 1.0;
    for k in 0..m {
        pmm *= (2 * k + 1) as f64 * s;
    }
    if l == m {
        return pmm;
    }
    let mut p0 = pmm;
    let mut p1 = t * (2 * m + 1) as f64 * pmm;
    for ll in m + 2..=l {
        let p2 = ((2 * ll - 1) as f64 * t * p1 - (ll + m - 1) as f64 * p0) / (ll - m) as f64;
        p0 = p1;
        p1 = p2;
    }
    p1
}

/// The textbook real SH by trigonometry (Entezari et al. eq. 12 with the
/// `sqrt 2` of the real orthonormal form for `m != 0`): an independent
/// check of the polynomial constants and signs.
fn y_trig(l: usize, m: isize, n: DVec3) -> f64 {
    let theta = n.z.clamp(-1.0, 1.0).acos();
    let phi = n.y.atan2(n.x);
    let am = m.unsigned_abs();
    let fact = |k: usize| (1..=k).map(|i| i as f64).product::<f64>();
    let k = ((2 * l + 1) as f64 / (4.0 * PI) * fact(l - am) / fact(l + am)).sqrt();
    let p = assoc_legendre(l, am, theta.cos());
    match m {
        0 => k * p,
        m if m > 0 => 2f64.sqrt() * k * p * (am as f64 * phi).cos(),
        _ => 2f64.sqrt() * k * p * (am as f64 * phi).sin(),
    }
}

fn temp_dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("fvr-sh-test-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

// ------------------------------------------------------ spherical harmonics

#[test]
fn basis_matches_trigonometric_definition() {
    let mut rng = Rng(1);
    let mut worst = 0.0f64;
    for _ in 0..500 {
        let n = rng.direction();
        let y = basis(MAX_ORDER, n);
        for l in 0..=MAX_ORDER {
            for m in -(l as isize)..=l as isize {
                let i = (l * l + l) as isize + m;
                worst = worst.max((y[i as usize] - y_trig(l, m, n)).abs());
            }
        }
    }
    println!("max |Y_poly - Y_trig| over 500 directions, l <= 4: {worst:.2e}");
    // Both are O(1) sums of O(1) terms in f64: a few ulps, far below 1e-12.
    assert!(worst < 1e-12, "{worst}");
    // The convention stated in the brief, spelled out.
    let c = (3.0 / (4.0 * PI)).sqrt();
    let y = basis(1, DVec3::new(0.6, 0.0, 0.8));
    assert!((y[0] - 0.5 / PI.sqrt()).abs() < 1e-16);
    assert!(y[1].abs() < 1e-16 && (y[2] - c * 0.8).abs() < 1e-16 && (y[3] - c * 0.6).abs() < 1e-16);
}

#[test]
fn basis_is_orthonormal() {
    // Products of two harmonics of band <= 4 are band <= 8: 16 Gauss-Legendre
    // nodes in cos(theta) (exact to degree 31) and 32 equispaced azimuths
    // (exact for trigonometric degree < 32) integrate them exactly.
    let (ts, ws) = gauss_legendre(16);
    let nphi = 32;
    let count = coefficient_count(MAX_ORDER);
    let mut gram = vec![0.0; count * count];
    for (&t, &w) in ts.iter().zip(&ws) {
        let s = (1.0 - t * t).sqrt();
        for k in 0..nphi {
            let phi = 2.0 * PI * k as f64 / nphi as f64;
            let y = basis(MAX_ORDER, DVec3::new(s * phi.cos(), s * phi.sin(), t));
            let wt = w * 2.0 * PI / nphi as f64;
            for i in 0..count {
                for j in 0..count {
                    gram[i * count + j] += wt * y[i] * y[j];
                }
            }
        }
    }
    let mut worst = 0.0f64;
    for i in 0..count {
        for j in 0..count {
            let delta = if i == j { 1.0 } else { 0.0 };
            worst = worst.max((gram[i * count + j] - delta).abs());
        }
    }
    println!("max |<Y_i, Y_j> - delta_ij| (25 x 25): {worst:.2e}");
    assert!(worst < 1e-10, "{worst}");
}

#[test]
#[should_panic(expected = "needs 9 outputs")]
fn eval_basis_panics_on_short_output() {
    eval_basis(2, DVec3::Z, &mut [0.0; 8]);
}

#[test]
fn clamped_cosine_series_error() {
    // Light along +z, so the kink of max(0, t) sits at t = 0 and splitting the
    // cos(theta) integral there makes Gauss-Legendre exact per half
    // (the series is a polynomial of degree <= 4 in t on each side).
    let (gx, gw) = gauss_legendre(24);
    let halves: Vec<(f64, f64)> = [(-1.0, 0.0), (0.0, 1.0)]
        .iter()
        .flat_map(|&(a, b)| {
            gx.iter()
                .zip(&gw)
                .map(move |(&x, &w)| (0.5 * (a + b) + 0.5 * (b - a) * x, 0.5 * (b - a) * w))
        })
        .collect();
    let mut errors = Vec::new();
    for order in 0..=MAX_ORDER {
        let light = ShLighting::directional(order, DVec3::Z, 1.0).unwrap();
        let (mut num, mut den, mut max_err) = (0.0, 0.0, 0.0f64);
        for &(t, w) in &halves {
            let s = (1.0 - t * t).sqrt();
            // Several azimuths: the irradiance of a zonal light must not depend on them.
            for k in 0..7 {
                let phi = 2.0 * PI * k as f64 / 7.0;
                let e = light.irradiance(DVec3::new(s * phi.cos(), s * phi.sin(), t));
                let f = t.max(0.0);
                num += w * (e - f) * (e - f) / 7.0;
                den += w * f * f / 7.0;
                max_err = max_err.max((e - f).abs());
            }
        }
        let rel = (num / den).sqrt();
        println!("order {order}: relative L2 error of the truncated clamped cosine {rel:.6}, max |error| {max_err:.5}");
        errors.push(rel);
    }
    // Closed forms from the Legendre series max(0,t) = 1/4 + t/2 + 5/16 P_2 - 3/32 P_4 + ...:
    // ||f||^2 = 1/3 on [-1,1]; the residual energy after band 2 is 1/384 and
    // after band 4 is 1/1536, so the relative L2 errors are sqrt(1/128) =
    // 0.08839 and sqrt(1/512) = 0.04419 (order 2 captures 99.2% of the energy).
    assert!((errors[2] - (1.0f64 / 128.0).sqrt()).abs() < 1e-12, "{}", errors[2]);
    assert!((errors[4] - (1.0f64 / 512.0).sqrt()).abs() < 1e-12, "{}", errors[4]);
    // Bounds just above the measured 0.0884 and 0.0442.
    assert!(errors[2] < 0.089, "order 2 relative L2 error {}", errors[2]);
    assert!(errors[4] < 0.045, "order 4 relative L2 error {}", errors[4]);
    assert!(errors[4] < errors[2]);
    // Band 3 has A_3 = 0: order 3 is no better than order 2.
    assert!((errors[3] - errors[2]).abs() < 1e-12);
}

#[test]
fn irradiance_depends_only_on_cosine() {
    // The zonal series sum_l A_l (2l+1)/(4 pi) P_l(N.L) (addition theorem).
    let zonal = |order: usize, t: f64| -> f64 {
        (0..=order)
            .map(|l| clamped_cosine_band(l) * (2 * l + 1) as f64 / (4.0 * PI) * legendre(l, t))
            .sum()
    };
    let mut rng = Rng(7);
    let mut worst = 0.0f64;
    for order in 0..=MAX_ORDER {
        for _ in 0..200 {
            let (l, n) = (rng.direction(), rng.direction());
            let rot = rng.rotation();
            let e = ShLighting::directional(order, l * 3.7, 1.0).unwrap().irradiance(n);
            let e_rot = ShLighting::directional(order, rot * l, 1.0)
                .unwrap()
                .irradiance(rot * n);
            worst = worst.max((e - zonal(order, n.dot(l))).abs()).max((e - e_rot).abs());
        }
    }
    println!("max |E(L, N) - g(N.L)| and rotated pairs over 1000 cases: {worst:.2e}");
    // f64 sums of 25 O(1) products: rounding only.
    assert!(worst < 1e-13, "{worst}");
}

#[test]
fn lighting_superposes_and_scales() {
    let mut rng = Rng(11);
    let (a, b) = (rng.direction(), rng.direction());
    let mut sum = ShLighting::directional(4, a, 2.0).unwrap();
    sum.add(&ShLighting::directional(2, b, 0.5).unwrap());
    let n = rng.direction();
    let la = ShLighting::directional(4, a, 1.0).unwrap();
    let lb = ShLighting::directional(2, b, 1.0).unwrap();
    let expect = 2.0 * la.irradiance(n) + 0.5 * lb.irradiance(n);
    assert!((sum.irradiance(n) - expect).abs() < 1e-14);
    // Adding a higher order to a lower one extends it.
    let mut low = ShLighting::zero(1).unwrap();
    low.add(&la);
    assert_eq!(low.order(), 4);
    assert_eq!(low.coefficients(), la.coefficients());
    // E_lm = A_l L_lm.
    let e = la.irradiance_coefficients();
    assert!((e[0] - PI * la.coefficients()[0]).abs() < 1e-15);
    assert!((e[20] + PI / 24.0 * la.coefficients()[20]).abs() < 1e-15);
}

#[test]
fn bad_lights_and_orders_are_errors() {
    for dir in [
        DVec3::ZERO,
        DVec3::new(f64::NAN, 0.0, 1.0),
        DVec3::new(f64::INFINITY, 0.0, 0.0),
    ] {
        let e = ShLighting::directional(2, dir, 1.0).unwrap_err();
        println!("{e}");
        assert!(matches!(e, ShError::BadDirection(_)));
        assert!(e.to_string().contains("must be finite and non-zero"));
    }
    assert!(matches!(
        ShLighting::directional(2, DVec3::Z, f64::NAN),
        Err(ShError::BadIntensity(_))
    ));
    assert_eq!(ShLighting::directional(5, DVec3::Z, 1.0), Err(ShError::BadOrder(5)));
    assert_eq!(ShLighting::zero(5), Err(ShError::BadOrder(5)));
    assert!(matches!(
        ShLighting::from_coefficients(2, vec![0.0; 8]),
        Err(ShError::CoefficientCount {
            expected: 9,
            found: 8,
            ..
        })
    ));
    assert!(matches!(
        ShLighting::from_coefficients(0, vec![f64::NAN]),
        Err(ShError::NonFinite { index: 0, .. })
    ));
    let env = EnvMap::from_fn(8, 4, |_| 1.0);
    assert_eq!(project_environment(&env, 5), Err(ShError::BadOrder(5)));
}

// --------------------------------------------------------- environment maps

#[test]
fn environment_projection_recovers_sh_function() {
    let mut rng = Rng(42);
    let truth: Vec<f64> = (0..coefficient_count(4)).map(|_| rng.range(-1.0, 1.0)).collect();
    let f = |d: DVec3| -> f64 { basis(4, d).iter().zip(&truth).map(|(y, c)| y * c).sum() };
    let env = EnvMap::from_fn(256, 128, f);
    let got = project_environment(&env, 4).unwrap();
    let worst = got
        .coefficients()
        .iter()
        .zip(&truth)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    // For comparison: plain pixel-area weights (cos theta0 - cos theta1) dphi.
    let (w, h) = (env.width(), env.height());
    let mut area = vec![0.0; truth.len()];
    for v in 0..h {
        let (t0, t1) = (PI * v as f64 / h as f64, PI * (v + 1) as f64 / h as f64);
        let wt = (t0.cos() - t1.cos()) * 2.0 * PI / w as f64;
        for u in 0..w {
            let y = basis(4, env.direction(u, v));
            for (a, b) in area.iter_mut().zip(&y) {
                *a += wt * env.get(u, v) as f64 * b;
            }
        }
    }
    let worst_area = area.iter().zip(&truth).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    println!("256x128 map of an order-4 SH function: max coefficient error {worst:.2e} (Fejer weights), {worst_area:.2e} (pixel-area weights)");
    // Fejer's rule is exact here; what remains is the map's f32 rounding (~1e-7).
    assert!(worst < 1e-4, "{worst}");
    assert!(worst < 1e-6, "{worst}");
    // Lower-order projection of the same map: the first 9 coefficients (orthogonality).
    let low = project_environment(&env, 2).unwrap();
    for (a, b) in low.coefficients().iter().zip(&truth) {
        assert!((a - b).abs() < 1e-6);
    }
}

#[test]
fn uniform_sky_gives_irradiance_pi() {
    // A uniform radiance 1 over the sphere: E(n) = integral max(0, n.w) dw = pi.
    let env = EnvMap::from_fn(64, 32, |_| 1.0);
    let light = project_environment(&env, 4).unwrap();
    let mut rng = Rng(3);
    for _ in 0..20 {
        let e = light.irradiance(rng.direction());
        assert!((e - PI).abs() < 1e-12, "{e}");
    }
    assert!((light.coefficients()[0] - 2.0 * PI.sqrt()).abs() < 1e-12);
    // Direction convention: row 0 is the +z pole, column 0 just after +x towards +y.
    let d = env.direction(0, 0);
    assert!(d.z > 0.99 && d.x > 0.0 && d.y > 0.0, "{d}");
    let d = env.direction(16, 16);
    assert!(d.y > 0.99, "{d}");
}

#[test]
fn exr_environment_round_trip() {
    let dir = temp_dir();
    let (w, h) = (32usize, 16usize);
    let rgb = |x: usize, y: usize| (0.1 + x as f32 * 0.5, 2.0 + y as f32, 0.25 * (x + y) as f32);
    let path = dir.join("sky.exr");
    exr::prelude::write_rgb_file(&path, w, h, rgb).unwrap();
    let env = load_env_map(&path).unwrap();
    assert_eq!((env.width(), env.height()), (w, h));
    let mut worst = 0.0f64;
    for v in 0..h {
        for u in 0..w {
            let (r, g, b) = rgb(u, v);
            let expect = 0.2126 * r as f64 + 0.7152 * g as f64 + 0.0722 * b as f64;
            worst = worst.max((env.get(u, v) as f64 - expect).abs() / expect);
        }
    }
    println!("EXR RGB round trip: max relative luminance error {worst:.2e}");
    // f32 samples and an f32 weighted sum: a few ulps.
    assert!(worst < 1e-6, "{worst}");

    // RGBA: alpha is ignored.
    let path = dir.join("sky_rgba.exr");
    exr::prelude::write_rgba_file(&path, w, h, |x, y| {
        let (r, g, b) = rgb(x, y);
        (r, g, b, 0.5f32)
    })
    .unwrap();
    assert_eq!(load_env_map(&path).unwrap(), env);

    // A single-channel Y image, as fvr's own save_image writes.
    let img = fvr_core::Image::from_vec(w, h, (0..w * h).map(|i| i as f32 * 0.1).collect());
    let path = dir.join("lum.exr");
    fvr_core::io::save_image(&img, &path, &Default::default()).unwrap();
    let y = load_env_map(&path).unwrap();
    assert_eq!(y.luminance(), img.data());

    // A negative and a NaN pixel are refused, naming the pixel and the file.
    for (bad, text) in [(-1.0f32, "-1"), (f32::NAN, "NaN")] {
        let path = dir.join("bad.exr");
        exr::prelude::write_rgb_file(
            &path,
            w,
            h,
            |x, y| if (x, y) == (5, 3) { (1.0, bad, 1.0) } else { rgb(x, y) },
        )
        .unwrap();
        let e = load_env_map(&path).unwrap_err();
        let msg = e.to_string();
        println!("{msg}");
        assert!(matches!(e, EnvMapError::BadPixel { u: 5, v: 3, .. }), "{msg}");
        assert!(
            msg.contains("bad.exr") && msg.contains("(u=5, v=3)") && msg.contains(text),
            "{msg}"
        );
    }

    // Garbage and missing files name the path.
    let path = dir.join("garbage.exr");
    std::fs::write(&path, b"this is not an OpenEXR file at all").unwrap();
    let e = load_env_map(&path).unwrap_err();
    println!("{e}");
    assert!(matches!(e, EnvMapError::NotExr { .. }), "{e}");
    assert!(e.to_string().contains("garbage.exr"));
    let path = dir.join("missing.exr");
    let e = load_env_map(&path).unwrap_err();
    println!("{e}");
    assert!(matches!(e, EnvMapError::Io { .. }), "{e}");
    assert!(e.to_string().contains("missing.exr"));
    let e = load_env_map(&dir).unwrap_err();
    assert!(e.to_string().contains("directory"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

// ------------------------------------------------ smoothed blob gradients

fn test_blob(rng: &mut Rng) -> Blob {
    Blob::new(
        DVec3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)),
        DVec3::new(rng.range(0.5, 2.0), rng.range(0.5, 2.0), rng.range(0.5, 2.0)),
        rng.rotation(),
        rng.range(0.5, 1.5),
    )
}

#[test]
fn blob_gradient_matches_finite_differences() {
    let mut rng = Rng(5);
    let mut worst = 0.0f64;
    let mut phantom = Phantom::default();
    for _ in 0..6 {
        phantom.blobs.push(test_blob(&mut rng));
    }
    for _ in 0..200 {
        let p = DVec3::new(rng.range(-3.0, 3.0), rng.range(-3.0, 3.0), rng.range(-3.0, 3.0));
        let g = phantom.gradient(p).unwrap();
        let h = 1e-5;
        let fd = DVec3::new(
            phantom.value(p + DVec3::X * h) - phantom.value(p - DVec3::X * h),
            phantom.value(p + DVec3::Y * h) - phantom.value(p - DVec3::Y * h),
            phantom.value(p + DVec3::Z * h) - phantom.value(p - DVec3::Z * h),
        ) / (2.0 * h);
        worst = worst.max((g - fd).length() / g.length().max(1e-3));
    }
    println!("blob gradient vs central differences (h = 1e-5): max relative error {worst:.2e}");
    // Central differences: O(h^2 f''') ~ 1e-10 truncation plus eps/h ~ 1e-11 rounding.
    assert!(worst < 1e-7, "{worst}");
    phantom.ellipsoids.push(Ellipsoid::sphere(DVec3::ZERO, 1.0, 1.0));
    assert!(phantom.gradient(DVec3::ZERO).is_none());
    assert!(phantom.smoothed_blobs(0.5).is_none());
}

#[test]
fn smoothed_blob_is_the_gaussian_convolution() {
    let mut rng = Rng(9);
    let blob = test_blob(&mut rng);
    let s = 0.7;
    let sm = blob.smoothed(s);
    // Mass conserved, covariance grows by s^2 I, the identity at s = 0.
    let rel_mass = (sm.mass() - blob.mass()).abs() / blob.mass();
    let dcov = sm.covariance() - blob.covariance() - DMat3::from_diagonal(DVec3::splat(s * s));
    let cov_err = dcov
        .x_axis
        .abs()
        .max(dcov.y_axis.abs())
        .max(dcov.z_axis.abs())
        .max_element();
    assert!(rel_mass < 1e-14 && cov_err < 1e-14, "{rel_mass} {cov_err}");
    assert_eq!(blob.smoothed(0.0), blob);
    // Direct numeric convolution (f * G_s)(p) = E[f(p + s z)], z ~ N(0, I), by
    // the trapezoid rule on [-8, 8]^3 (spectrally accurate for Gaussians).
    let n = 49;
    let step = 16.0 / (n - 1) as f64;
    let g1: Vec<(f64, f64)> = (0..n)
        .map(|i| {
            let z = -8.0 + i as f64 * step;
            (z, step * (-0.5 * z * z).exp() / (2.0 * PI).sqrt())
        })
        .collect();
    let mut worst = 0.0f64;
    for _ in 0..5 {
        let p = blob.center + DVec3::new(rng.range(-2.0, 2.0), rng.range(-2.0, 2.0), rng.range(-2.0, 2.0));
        let mut conv = 0.0;
        for &(zx, wx) in &g1 {
            for &(zy, wy) in &g1 {
                for &(zz, wz) in &g1 {
                    conv += wx * wy * wz * blob.value(p + s * DVec3::new(zx, zy, zz));
                }
            }
        }
        worst = worst.max((conv - sm.value(p)).abs() / sm.amplitude);
    }
    println!("smoothed blob vs numeric 3D convolution: max error {worst:.2e} of the peak; mass error {rel_mass:.1e}");
    // Trapezoid on a 49^3 grid of step 1/3 for a Gaussian integrand: ~1e-13.
    assert!(worst < 1e-10, "{worst}");
}

// ----------------------------------------------------- emission projector

#[test]
fn emission_projector_matches_closed_form_line_integrals() {
    let h = [64.0, 56.0, 48.0];
    let phantom = Phantom::blobs(h, 8, 0x5eed);
    let view = View::looking(DVec3::new(0.8, -0.45, 0.35)).unwrap();
    let geom = ImageGeometry::covering(64, 48, (h[0] * h[0] + h[1] * h[1] + h[2] * h[2]).sqrt()).unwrap();
    let exact: Vec<f64> = (0..geom.height)
        .flat_map(|r| (0..geom.width).map(move |c| (r, c)))
        .map(|(r, c)| phantom.line_integral(geom.pixel_center(&view, c, r), view.direction()))
        .collect();
    let rel = |a: &[f64]| -> f64 {
        let num: f64 = a.iter().zip(&exact).map(|(x, y)| (x - y) * (x - y)).sum();
        let den: f64 = exact.iter().map(|y| y * y).sum();
        (num / den).sqrt()
    };
    let mut errs = Vec::new();
    // The blobs' sigmas are 2.5-6 "voxels" of 1 world unit here.
    for spu in [0.25, 0.5, 1.0] {
        let got = project_emission_f64(&view, &geom, h, |p| phantom.value(p), spu);
        let e = rel(&got);
        println!("project_emission_f64, {spu} panels per unit (4 GL nodes each): relative RMSE {e:.2e}");
        errs.push(e);
    }
    // One panel per unit is 10 Gauss nodes per smallest sigma (2.5): the
    // quadrature error is far below what clipping the rays to the box costs
    // (the blobs are < 1e-9 of their peak on the faces); measured 6.9e-12.
    assert!(errs[2] < 1e-9, "{}", errs[2]);
    // In a box 1.5 times larger the clipped tails are ~exp(-(1.5*6.5)^2/2)
    // and what remains is the quadrature and rounding error alone.
    let big = h.map(|x| 1.5 * x);
    let e_big = rel(&project_emission_f64(&view, &geom, big, |p| phantom.value(p), 1.0));
    println!("project_emission_f64 in a 1.5x box, 1 panel per unit: relative RMSE {e_big:.2e}");
    assert!(e_big < 1e-13, "{e_big}");
    let img = project_emission(&view, &geom, h, |p| phantom.value(p), 1.0);
    let closed = phantom.project(&view, &geom);
    let e32 = relative_rmse(img.data(), closed.data());
    println!("project_emission (f32 image) vs Phantom::project: relative RMSE {e32:.2e}");
    // Both round the same f64 values (7e-12 apart) to f32, so they mostly
    // agree exactly; the bound allows an f32 ulp (6e-8) everywhere.
    assert!(e32 < 1e-7, "{e32}");
}
