//! Analytic phantoms: closed forms against independent numerics.
//!
//! Run with `--nocapture` to see the measured errors.

use crate::common;

use common::{gauss_legendre, Rng};
use fvr_core::phantom::{build, Blob, Ellipsoid, Phantom, PhantomKind};
use fvr_core::{DVec3, ImageGeometry, View, Volume};
use glam::DMat3;

/// Composite Gauss-Legendre of `f` over `[a, b]` with `panels` panels.
fn integrate(f: impl Fn(f64) -> f64, a: f64, b: f64, panels: usize, rule: &(Vec<f64>, Vec<f64>)) -> f64 {
    let h = (b - a) / panels as f64;
    let mut sum = 0.0;
    for p in 0..panels {
        let mid = a + (p as f64 + 0.5) * h;
        let mut s = 0.0;
        for (x, w) in rule.0.iter().zip(&rule.1) {
            s += w * f(mid + 0.5 * h * x);
        }
        sum += 0.5 * h * s;
    }
    sum
}

impl Rng {
    fn sym(&mut self, a: f64) -> f64 {
        a * (2.0 * self.unit() - 1.0)
    }
    fn dir(&mut self) -> DVec3 {
        loop {
            let v = DVec3::new(self.sym(1.0), self.sym(1.0), self.sym(1.0));
            let l = v.length();
            if l > 0.1 && l <= 1.0 {
                return v / l;
            }
        }
    }
}

#[test]
fn blob_line_integral_matches_quadrature() {
    // Bound 1e-10 relative: 400 panels of 16-point Gauss-Legendre over
    // +-15 sigma integrate a Gaussian to ~1e-15, so anything above ~1e-13
    // would be an error in the closed form, not in the quadrature.
    let h = [40.0, 30.0, 25.0];
    let phantom = Phantom::blobs(h, 6, 7);
    let rule = gauss_legendre(16);
    let mut rng = Rng(11);
    let mut worst = 0.0f64;
    let mut checked = 0;
    for blob in &phantom.blobs {
        let smax = blob.sigmas.max_element();
        for n in 0..40 {
            let d = rng.dir();
            // Lines passing within ~3 sigma of the centre, origins far along
            // the line; every fourth direction is not unit length.
            let o = blob.center
                + DVec3::new(rng.sym(3.0 * smax), rng.sym(3.0 * smax), rng.sym(3.0 * smax))
                + d * rng.sym(50.0);
            let dir = if n % 4 == 0 { d * 2.7 } else { d };
            let exact = blob.line_integral(o, dir);
            let tc = (blob.center - o).dot(d);
            let quad = integrate(
                |t| blob.value(o + t * d),
                tc - 15.0 * smax,
                tc + 15.0 * smax,
                400,
                &rule,
            );
            let rel = (exact - quad).abs() / quad.abs();
            assert!(quad > 0.0);
            worst = worst.max(rel);
            checked += 1;
        }
    }
    println!("blob line integral vs Gauss-Legendre: {checked} lines, max relative error {worst:.3e}");
    assert!(worst < 1e-10, "blob line integral off by {worst:e}");
}

#[test]
fn ellipsoid_chord_matches_sphere_and_bisection() {
    // Sphere: 2 sqrt(r^2 - d^2) for a line at distance d from the centre.
    let c = DVec3::new(1.5, -2.0, 0.7);
    let r = 3.0;
    let sphere = Ellipsoid::sphere(c, r, 2.5);
    let mut rng = Rng(3);
    let mut worst = 0.0f64;
    for n in 0..200 {
        let d = rng.dir();
        let mut perp = d.cross(rng.dir());
        perp /= perp.length();
        let dist = 1.2 * r * n as f64 / 200.0;
        let o = c + dist * perp + rng.sym(20.0) * d;
        let want = 2.0 * (r * r - dist * dist).max(0.0).sqrt() * 2.5;
        let got = sphere.line_integral(o, d);
        worst = worst.max((got - want).abs());
    }
    println!("sphere chord: max abs error {worst:.3e} (radius {r})");
    // Bound 1e-12 absolute: the closed forms differ only by rounding.
    assert!(worst < 1e-12);

    // Rotated ellipsoid: the chord against the entry/exit points found by
    // bisection on `contains`, which shares no algebra with `chord`.
    let rot = DMat3::from_rotation_z(0.7) * DMat3::from_rotation_x(-0.4);
    let e = Ellipsoid::new(DVec3::new(0.3, 0.2, -0.5), DVec3::new(2.0, 0.9, 1.4), rot, 1.0);
    let mut worst = 0.0f64;
    for _ in 0..100 {
        let d = rng.dir();
        let o = e.center + DVec3::new(rng.sym(1.0), rng.sym(1.0), rng.sym(1.0));
        if !e.contains(o) {
            continue;
        }
        let bisect = |sign: f64| {
            let (mut lo, mut hi) = (0.0, 10.0);
            for _ in 0..200 {
                let mid = 0.5 * (lo + hi);
                if e.contains(o + sign * mid * d) {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            lo
        };
        let want = bisect(1.0) + bisect(-1.0);
        worst = worst.max((e.chord(o, d) - want).abs());
    }
    println!("rotated ellipsoid chord vs bisection: max abs error {worst:.3e}");
    assert!(worst < 1e-10);
    assert_eq!(e.chord(e.center + DVec3::new(0.0, 0.0, 5.0), DVec3::X), 0.0);
}

#[test]
fn sampled_blob_mass_matches_closed_form() {
    // Bound 1e-6: point sums of a Gaussian at least ~1 sample wide are exact
    // to ~exp(-2 pi^2 sigma^2) (Poisson summation), the tails beyond the box
    // are < 1e-9 of the peak, and the f32 samples add ~1e-7 of rounding.
    let dims = [72, 64, 56];
    let spacing = [1.0, 1.1, 0.9];
    let v = Volume::from_vec(dims, spacing, vec![0.0; 72 * 64 * 56]).unwrap();
    let phantom = Phantom::blobs(v.half_extent(), 6, 42);
    let vol = phantom.sample(dims, spacing, 1);
    let sum: f64 = vol.as_slice().iter().map(|&x| x as f64).sum::<f64>() * vol.voxel_volume();
    let mass = phantom.mass();
    let rel = (sum - mass).abs() / mass;
    println!("blob mass: sampled {sum:.9} analytic {mass:.9} relative error {rel:.3e}");
    assert!(rel < 1e-6);

    // The sum of a single blob's mass formula against its covariance.
    let b: &Blob = &phantom.blobs[0];
    let det = b.covariance().determinant();
    let m2 = b.amplitude * std::f64::consts::TAU.powf(1.5) * det.sqrt();
    assert!((m2 - b.mass()).abs() < 1e-12 * m2);
}

#[test]
fn generated_blobs_vanish_on_the_faces() {
    for seed in 0..4 {
        let h = [20.0, 26.0, 23.4];
        let phantom = Phantom::blobs(h, 10, seed);
        assert_eq!(phantom, Phantom::blobs(h, 10, seed), "blobs must be reproducible");
        for b in &phantom.blobs {
            // Maximum over each face plane: exp(-1/2 (h_a - |c_a|)^2 / Sigma_aa).
            let cov = b.covariance();
            for (a, &ha) in h.iter().enumerate() {
                let var = cov.col(a)[a];
                let c = b.center.to_array()[a];
                let rel = (-0.5 * (ha - c.abs()).powi(2) / var).exp();
                assert!(rel < 1e-9, "seed {seed}: blob face value {rel:e} of peak");
            }
            let voxel = 2.0 * 20.0 / 128.0;
            assert!(b.sigmas.min_element() >= 2.5 * voxel - 1e-12);
            assert!(b.sigmas.max_element() <= 6.0 * voxel + 1e-12);
        }
    }
}

#[test]
fn axis_projection_of_sampled_blobs_matches_closed_form() {
    // Bound 1e-6 relative RMSE: pixel centres sit on voxel columns, so the
    // only approximation is the midpoint sum along z of a Gaussian at least
    // ~2 samples wide (exact to ~1e-15) plus f32 rounding of the samples.
    let (nx, ny, nz) = (48, 40, 44);
    let spacing = [0.7, 0.7, 1.2];
    let h = [nx as f64 * 0.35, ny as f64 * 0.35, nz as f64 * 0.6];
    // Wide blobs: 2 to 4 in-plane voxels.
    let phantom = Phantom::blobs_with_sigmas(h, 5, 9, [1.4, 2.8]);
    let vol = phantom.sample([nx, ny, nz], spacing, 1);
    // Looking down -z with +y up: column c is voxel i, row r is j = ny-1-r.
    let view = View::new(-DVec3::Z, DVec3::Y).unwrap();
    let geom = ImageGeometry::new(nx, ny, spacing[0]).unwrap();
    let img = phantom.project(&view, &geom);
    let mut summed = vec![0.0f32; nx * ny];
    for r in 0..ny {
        for c in 0..nx {
            let j = ny - 1 - r;
            let s: f64 = (0..nz).map(|k| vol.get(c, j, k) as f64).sum();
            summed[r * nx + c] = (s * spacing[2]) as f32;
        }
    }
    let err = fvr_core::image::relative_rmse(&summed, img.data());
    println!("axis projection of sampled blobs vs closed form: relative RMSE {err:.3e}");
    assert!(err < 1e-6);
}

#[test]
fn ellipsoid_phantoms_sample_to_their_mass() {
    // Bound 1e-3 (measured ~1e-4 on 64^3): 2x2x2 supersampling leaves a
    // partial-volume error at the surfaces that mostly cancels over them.
    for kind in [PhantomKind::Spheres, PhantomKind::SheppLogan] {
        let dims = [64, 64, 64];
        let spacing = [1.0, 1.0, 1.0];
        let (phantom, vol) = build(kind, dims, spacing);
        let sum: f64 = vol.as_slice().iter().map(|&x| x as f64).sum::<f64>() * vol.voxel_volume();
        let mass = phantom.mass();
        let rel = (sum - mass).abs() / mass.abs();
        println!("{kind}: sampled mass {sum:.4} analytic {mass:.4} relative error {rel:.3e}");
        assert!(rel < 1e-3);
    }
    // The head: skull density 2, brain 2 - 0.98.
    let sl = Phantom::shepp_logan([1.0, 1.0, 1.0]);
    assert!((sl.value(DVec3::new(0.0, 0.0, 0.9)) - 2.0).abs() < 1e-12);
    assert!((sl.value(DVec3::new(0.0, -0.3, 0.0)) - 1.02).abs() < 1e-12);
    assert_eq!(sl.ellipsoids.len(), 10);
    let hc = Phantom::shepp_logan_high_contrast([1.0, 1.0, 1.0]);
    assert!((hc.value(DVec3::new(0.0, -0.3, 0.0)) - 0.2).abs() < 1e-12);
}

#[test]
fn closed_form_projection_of_spheres() {
    // Two spheres: each pixel is the sum of the two chords.
    let r = 10.0;
    let p = Phantom::spheres(r);
    let view = View::looking(DVec3::new(1.0, 0.5, -0.3)).unwrap();
    let geom = ImageGeometry::new(33, 29, 0.7).unwrap();
    let img = p.project(&view, &geom);
    let mut worst = 0.0f64;
    for row in 0..29 {
        for col in 0..33 {
            let q = geom.pixel_center(&view, col, row);
            let mut want = 0.0;
            for e in &p.ellipsoids {
                let rad = e.semi_axes.x;
                let off = e.center - q;
                let dist2 = off.length_squared() - off.dot(view.direction()).powi(2);
                want += e.density * 2.0 * (rad * rad - dist2).max(0.0).sqrt();
            }
            worst = worst.max((img.get(col, row) as f64 - want).abs());
        }
    }
    println!("spheres projection: max abs error {worst:.3e}");
    assert!(worst < 1e-5);
}

#[test]
fn phantom_kind_names_round_trip() {
    for k in PhantomKind::ALL {
        assert_eq!(k.to_string().parse::<PhantomKind>().unwrap(), k);
    }
    assert_eq!("Shepp_Logan".parse::<PhantomKind>().unwrap(), PhantomKind::SheppLogan);
    assert!("cube".parse::<PhantomKind>().is_err());
}
