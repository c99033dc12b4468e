//! Analytic phantoms whose projections are known in closed form.
//!
//! A phantom is a sum of ellipsoids (constant density inside) and
//! anisotropic Gaussian blobs. Both have exact line integrals, so a
//! phantom gives the ground truth a renderer is measured against:
//! [`Phantom::sample`] makes the [`Volume`] the renderer sees and
//! [`Phantom::project`] the image it should produce.
//!
//! Ellipsoids have sharp edges, so their sampled volumes alias; blobs are
//! smooth (band-limited to working precision when their widths are a few
//! voxels), so on them the remaining error is the renderer's own.

use std::fmt;
use std::str::FromStr;

use glam::{DMat3, DQuat, DVec3};
use rayon::prelude::*;
use thiserror::Error;

use crate::geometry::{ImageGeometry, View};
use crate::image::Image;
use crate::volume::Volume;

/// A solid ellipsoid of constant density.
///
/// World point `p` maps to the ellipsoid frame by `R^T (p - center)`, where
/// the columns of `rotation` (`R`) are the ellipsoid's axes in world space;
/// in that frame it is `(x/a)^2 + (y/b)^2 + (z/c)^2 <= 1`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ellipsoid {
    /// Centre in world units.
    pub center: DVec3,
    /// Semi-axes `(a, b, c)` along the rotated x, y, z axes, world units.
    pub semi_axes: DVec3,
    /// Orthonormal matrix whose columns are the ellipsoid's axes.
    pub rotation: DMat3,
    /// Value inside (additive: overlapping ellipsoids sum).
    pub density: f64,
}

impl Ellipsoid {
    /// An axis-aligned-then-rotated ellipsoid.
    pub fn new(center: DVec3, semi_axes: DVec3, rotation: DMat3, density: f64) -> Self {
        Self {
            center,
            semi_axes,
            rotation,
            density,
        }
    }

    /// A sphere.
    pub fn sphere(center: DVec3, radius: f64, density: f64) -> Self {
        Self::new(center, DVec3::splat(radius), DMat3::IDENTITY, density)
    }

    /// `p` in the frame where the ellipsoid is the unit sphere.
    #[inline]
    fn in_unit_frame(&self, p: DVec3) -> DVec3 {
        self.rotation.transpose() * (p - self.center) / self.semi_axes
    }

    /// Whether `p` is inside or on the surface.
    pub fn contains(&self, p: DVec3) -> bool {
        self.in_unit_frame(p).length_squared() <= 1.0
    }

    /// The density at `p` (zero outside).
    pub fn value(&self, p: DVec3) -> f64 {
        if self.contains(p) {
            self.density
        } else {
            0.0
        }
    }

    /// Length of the chord of the line `origin + t dir` through the ellipsoid
    /// (`dir` need not be unit; the length is in world units).
    ///
    /// In the unit-sphere frame the line is `p + t v`; the roots of
    /// `|p + t v|^2 = 1` are `t = (-p.v +- sqrt(D)) / v.v` with
    /// `D = (p.v)^2 - v.v (p.p - 1) = v.v - |p x v|^2` (Lagrange's identity),
    /// the form that does not cancel when the origin is far away.
    pub fn chord(&self, origin: DVec3, dir: DVec3) -> f64 {
        let len = dir.length();
        if len.is_nan() || len <= 0.0 {
            return 0.0;
        }
        let rt = self.rotation.transpose();
        let p = rt * (origin - self.center) / self.semi_axes;
        let v = rt * (dir / len) / self.semi_axes;
        let vv = v.length_squared();
        let disc = vv - p.cross(v).length_squared();
        if disc <= 0.0 {
            0.0
        } else {
            2.0 * disc.sqrt() / vv
        }
    }

    /// Exact line integral of the density along the infinite line
    /// `origin + t dir` (arc length; `dir` need not be unit).
    pub fn line_integral(&self, origin: DVec3, dir: DVec3) -> f64 {
        self.density * self.chord(origin, dir)
    }

    /// Integral over space: `4/3 pi a b c` times the density.
    pub fn mass(&self) -> f64 {
        4.0 / 3.0 * std::f64::consts::PI * self.semi_axes.x * self.semi_axes.y * self.semi_axes.z * self.density
    }

    /// Half-widths of the axis-aligned box around the ellipsoid.
    fn aabb_half(&self) -> DVec3 {
        // Extent along world axis i: sqrt(sum_j (R_ij s_j)^2).
        let m = self.rotation;
        let s = self.semi_axes;
        let row = |i: usize| DVec3::new(m.x_axis[i] * s.x, m.y_axis[i] * s.y, m.z_axis[i] * s.z).length();
        DVec3::new(row(0), row(1), row(2))
    }
}

/// An anisotropic Gaussian `a exp(-1/2 (x-c)^T Sigma^-1 (x-c))` with
/// `Sigma = R diag(sigmas^2) R^T`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Blob {
    /// Centre in world units.
    pub center: DVec3,
    /// Standard deviations along the rotated axes, world units.
    pub sigmas: DVec3,
    /// Orthonormal matrix whose columns are the principal axes.
    pub rotation: DMat3,
    /// Peak value.
    pub amplitude: f64,
}

impl Blob {
    /// A Gaussian blob.
    pub fn new(center: DVec3, sigmas: DVec3, rotation: DMat3, amplitude: f64) -> Self {
        Self {
            center,
            sigmas,
            rotation,
            amplitude,
        }
    }

    /// The covariance matrix `R diag(sigmas^2) R^T`.
    pub fn covariance(&self) -> DMat3 {
        self.rotation * DMat3::from_diagonal(self.sigmas * self.sigmas) * self.rotation.transpose()
    }

    /// Whitened offset `diag(1/sigmas) R^T (p - c)`: the Mahalanobis vector.
    #[inline]
    fn whiten(&self, p: DVec3) -> DVec3 {
        self.rotation.transpose() * (p - self.center) / self.sigmas
    }

    /// Value at `p`.
    pub fn value(&self, p: DVec3) -> f64 {
        self.amplitude * (-0.5 * self.whiten(p).length_squared()).exp()
    }

    /// [`Blob::value`], but zero beyond [`BLOB_CUTOFF_SIGMAS`] (Mahalanobis),
    /// so sampled volumes hold no far-tail values of ~1e-50 (f32 subnormals).
    #[inline]
    fn value_cut(&self, p: DVec3) -> f64 {
        let m2 = self.whiten(p).length_squared();
        if m2 > BLOB_CUTOFF_SIGMAS * BLOB_CUTOFF_SIGMAS {
            0.0
        } else {
            self.amplitude * (-0.5 * m2).exp()
        }
    }

    /// Exact integral along the infinite line `origin + t dir` (arc length;
    /// `dir` need not be unit).
    ///
    /// With unit `d`, whitened origin `u = W (o - c)` and direction `w = W d`
    /// (`W = diag(1/sigmas) R^T`, so `W^T W = Sigma^-1`), the exponent is
    /// `-1/2 |u + t w|^2`; completing the square in `t` gives
    /// `a sqrt(2 pi / |w|^2) exp(-1/2 (|u|^2 - (u.w)^2/|w|^2))`, and
    /// `|u|^2 - (u.w)^2/|w|^2 = |u x w|^2 / |w|^2` (no cancellation).
    pub fn line_integral(&self, origin: DVec3, dir: DVec3) -> f64 {
        let len = dir.length();
        if len.is_nan() || len <= 0.0 {
            return 0.0;
        }
        let u = self.whiten(origin);
        let w = self.rotation.transpose() * (dir / len) / self.sigmas;
        let ww = w.length_squared();
        let m2 = u.cross(w).length_squared() / ww;
        self.amplitude * (std::f64::consts::TAU / ww).sqrt() * (-0.5 * m2).exp()
    }

    /// Integral over space: `a (2 pi)^{3/2} sqrt(det Sigma)`.
    pub fn mass(&self) -> f64 {
        self.amplitude * std::f64::consts::TAU.powf(1.5) * self.sigmas.x * self.sigmas.y * self.sigmas.z
    }

    /// Gradient of [`Blob::value`] at `p`: `-value(p) Sigma^-1 (p - c)`.
    pub fn gradient(&self, p: DVec3) -> DVec3 {
        let u = self.whiten(p);
        // Sigma^-1 (p - c) = R diag(1/sigmas) u.
        -self.amplitude * (-0.5 * u.length_squared()).exp() * (self.rotation * (u / self.sigmas))
    }

    /// The blob convolved with the isotropic Gaussian of standard deviation
    /// `s` (world units) normalised to unit mass: covariance `Sigma + s^2 I`
    /// (same axes, `sigmas^2 + s^2`), amplitude scaled so that
    /// [`Blob::mass`] is unchanged. `s = 0` returns the blob itself.
    ///
    /// # Panics
    /// If `s` is negative or not finite.
    pub fn smoothed(&self, s: f64) -> Blob {
        assert!(
            s.is_finite() && s >= 0.0,
            "smoothing standard deviation {s} must be finite and non-negative"
        );
        let sigmas = (self.sigmas * self.sigmas + DVec3::splat(s * s)).sqrt();
        let ratio = (self.sigmas / sigmas).to_array();
        Blob {
            sigmas,
            amplitude: self.amplitude * ratio[0] * ratio[1] * ratio[2],
            ..*self
        }
    }

    /// Half-widths of the axis-aligned box outside which the blob is below
    /// `exp(-BLOB_CUTOFF_SIGMAS^2 / 2)` of its peak (about 3e-18).
    fn aabb_half(&self) -> DVec3 {
        let cov = self.covariance();
        DVec3::new(cov.x_axis.x, cov.y_axis.y, cov.z_axis.z)
            .max(DVec3::ZERO)
            .sqrt()
            * BLOB_CUTOFF_SIGMAS
    }
}

/// Sampling treats a blob as zero beyond this many (directional) standard
/// deviations: `exp(-81/2)` is far below f32 resolution of the peak, and the
/// cut keeps [`Phantom::sample`] linear in the blobs actually nearby.
const BLOB_CUTOFF_SIGMAS: f64 = 9.0;

/// Margin between a generated blob's centre and each box face, in
/// directional standard deviations: `exp(-6.5^2/2) = 6.8e-10 < 1e-9`.
const BLOB_FACE_SIGMAS: f64 = 6.5;

/// A sum of ellipsoids and Gaussian blobs.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Phantom {
    /// Constant-density ellipsoids (values add where they overlap).
    pub ellipsoids: Vec<Ellipsoid>,
    /// Gaussian blobs (values add).
    pub blobs: Vec<Blob>,
}

/// Kak & Slaney's 3D head phantom (Principles of Computerized Tomographic
/// Imaging, 1988, p. 102, with the book's errata applied), in units of the
/// phantom's half-size: `(a, b, c, x0, y0, z0, rotation about z in degrees,
/// density)`.
const KAK_SLANEY: [[f64; 8]; 10] = [
    [0.6900, 0.920, 0.900, 0.00, 0.000, 0.000, 0.0, 2.00],
    [0.6624, 0.874, 0.880, 0.00, 0.000, 0.000, 0.0, -0.98],
    [0.4100, 0.160, 0.210, -0.22, 0.000, -0.250, 108.0, -0.02],
    [0.3100, 0.110, 0.220, 0.22, 0.000, -0.250, 72.0, -0.02],
    [0.2100, 0.250, 0.500, 0.00, 0.350, -0.250, 0.0, 0.02],
    [0.0460, 0.046, 0.046, 0.00, 0.100, -0.250, 0.0, 0.02],
    [0.0460, 0.023, 0.020, -0.08, -0.650, -0.250, 0.0, 0.01],
    [0.0460, 0.023, 0.020, 0.06, -0.650, -0.250, 90.0, 0.01],
    [0.0560, 0.040, 0.100, 0.06, -0.105, 0.625, 90.0, 0.02],
    [0.0560, 0.056, 0.100, 0.00, 0.100, 0.625, 0.0, -0.02],
];

/// Yu, Ye & Wang's higher-contrast densities for the same ellipsoids
/// (SPIE 5535, 2004), which make the inner structures visible.
const YU_YE_WANG_DENSITIES: [f64; 10] = [1.0, -0.8, -0.2, -0.2, 0.2, 0.2, 0.1, 0.1, 0.2, -0.2];

impl Phantom {
    /// The paper's two-sphere dataset: a sphere of radius `0.8 R` and
    /// density 1 holding a smaller sphere of radius `0.35 R` that adds 1 more,
    /// off centre so that shading shows its shape. `R` is usually the
    /// volume's smallest half-extent.
    pub fn spheres(radius_world: f64) -> Self {
        let r = radius_world;
        Self {
            ellipsoids: vec![
                Ellipsoid::sphere(DVec3::ZERO, 0.8 * r, 1.0),
                Ellipsoid::sphere(DVec3::new(0.18, -0.12, 0.10) * r, 0.35 * r, 1.0),
            ],
            blobs: Vec::new(),
        }
    }

    /// The 3D Shepp-Logan head phantom of Kak & Slaney with their original
    /// densities (2, -0.98, -0.02, -0.02, 0.02, 0.02, 0.01, 0.01, 0.02,
    /// -0.02: a low-contrast brain inside a bright skull, as in CT).
    ///
    /// The table's unit cube is scaled uniformly by the smallest half-extent,
    /// so the head keeps its shape and fits inside the box (its largest
    /// semi-axis is 0.92).
    pub fn shepp_logan(half_extent: [f64; 3]) -> Self {
        Self::shepp_logan_with(half_extent, None)
    }

    /// [`Phantom::shepp_logan`] with the higher-contrast densities of Yu, Ye
    /// and Wang (1, -0.8, -0.2, -0.2, 0.2, 0.2, 0.1, 0.1, 0.2, -0.2).
    pub fn shepp_logan_high_contrast(half_extent: [f64; 3]) -> Self {
        Self::shepp_logan_with(half_extent, Some(&YU_YE_WANG_DENSITIES))
    }

    fn shepp_logan_with(half_extent: [f64; 3], densities: Option<&[f64; 10]>) -> Self {
        let s = half_extent[0].min(half_extent[1]).min(half_extent[2]);
        let ellipsoids = KAK_SLANEY
            .iter()
            .enumerate()
            .map(|(n, &[a, b, c, x, y, z, deg, rho])| {
                Ellipsoid::new(
                    DVec3::new(x, y, z) * s,
                    DVec3::new(a, b, c) * s,
                    DMat3::from_rotation_z(deg.to_radians()),
                    densities.map_or(rho, |d| d[n]),
                )
            })
            .collect();
        Self {
            ellipsoids,
            blobs: Vec::new(),
        }
    }

    /// `count` rotated anisotropic Gaussians, reproducible from `seed`.
    ///
    /// Standard deviations lie between 2.5 and 6 "voxels" of a 128-voxel grid
    /// over the smallest box side (wide enough to be band-limited on such a
    /// grid), amplitudes between 0.5 and 1, and every centre is at least 6.5
    /// directional standard deviations from each face, so each blob's value
    /// on the box faces is below 1e-9 of its peak.
    pub fn blobs(half_extent: [f64; 3], count: usize, seed: u64) -> Self {
        let voxel = 2.0 * half_extent[0].min(half_extent[1]).min(half_extent[2]) / 128.0;
        Self::blobs_with_sigmas(half_extent, count, seed, [2.5 * voxel, 6.0 * voxel])
    }

    /// Like [`Phantom::blobs`] with standard deviations drawn from
    /// `sigma_range` (world units). Centres keep the 6.5-sigma margin from
    /// the faces where the box allows; where a blob is too wide for that its
    /// centre coordinate is 0 and the face bound does not hold.
    pub fn blobs_with_sigmas(half_extent: [f64; 3], count: usize, seed: u64, sigma_range: [f64; 2]) -> Self {
        let mut rng = SplitMix64(seed);
        let h = DVec3::from_array(half_extent);
        let blobs = (0..count)
            .map(|_| {
                let sigmas = DVec3::new(
                    rng.range(sigma_range[0], sigma_range[1]),
                    rng.range(sigma_range[0], sigma_range[1]),
                    rng.range(sigma_range[0], sigma_range[1]),
                );
                let rotation = DMat3::from_quat(rng.rotation());
                let amplitude = rng.range(0.5, 1.0);
                let mut blob = Blob::new(DVec3::ZERO, sigmas, rotation, amplitude);
                // The value on the face x_a = h_a peaks at Mahalanobis distance
                // (h_a - c_a) / sqrt(Sigma_aa) from the centre.
                let cov = blob.covariance();
                let dir_sigma = DVec3::new(cov.x_axis.x, cov.y_axis.y, cov.z_axis.z).sqrt();
                let room = (h - BLOB_FACE_SIGMAS * dir_sigma).max(DVec3::ZERO);
                blob.center = DVec3::new(
                    rng.range(-room.x, room.x),
                    rng.range(-room.y, room.y),
                    rng.range(-room.z, room.z),
                );
                blob
            })
            .collect();
        Self {
            ellipsoids: Vec::new(),
            blobs,
        }
    }

    /// Value at world point `p`.
    pub fn value(&self, p: DVec3) -> f64 {
        self.ellipsoids.iter().map(|e| e.value(p)).sum::<f64>() + self.blobs.iter().map(|b| b.value(p)).sum::<f64>()
    }

    /// Gradient of [`Phantom::value`] at `p`, the sum of the blobs'
    /// [`Blob::gradient`]; `None` when the phantom has ellipsoids, whose
    /// constant-density interiors have no classical gradient (it is a
    /// surface delta on their boundaries).
    pub fn gradient(&self, p: DVec3) -> Option<DVec3> {
        if !self.ellipsoids.is_empty() {
            return None;
        }
        Some(self.blobs.iter().map(|b| b.gradient(p)).sum())
    }

    /// The phantom convolved with the unit-mass isotropic Gaussian of
    /// standard deviation `s` (world units): every blob [`Blob::smoothed`].
    /// `None` when the phantom has ellipsoids (a smoothed ellipsoid has no
    /// closed form here).
    ///
    /// # Panics
    /// If `s` is negative or not finite.
    pub fn smoothed_blobs(&self, s: f64) -> Option<Phantom> {
        assert!(
            s.is_finite() && s >= 0.0,
            "smoothing standard deviation {s} must be finite and non-negative"
        );
        if !self.ellipsoids.is_empty() {
            return None;
        }
        Some(Phantom {
            ellipsoids: Vec::new(),
            blobs: self.blobs.iter().map(|b| b.smoothed(s)).collect(),
        })
    }

    /// Integral over all space (ellipsoids and blobs in full, not cut to a box).
    pub fn mass(&self) -> f64 {
        self.ellipsoids.iter().map(Ellipsoid::mass).sum::<f64>() + self.blobs.iter().map(Blob::mass).sum::<f64>()
    }

    /// Exact integral along the infinite line `origin + t dir_unit`.
    ///
    /// This is the whole line, not its chord through a volume box: the
    /// phantoms built here lie inside their box (blobs up to < 1e-9 of their
    /// peak), so the two agree.
    pub fn line_integral(&self, origin: DVec3, dir_unit: DVec3) -> f64 {
        self.ellipsoids
            .iter()
            .map(|e| e.line_integral(origin, dir_unit))
            .sum::<f64>()
            + self
                .blobs
                .iter()
                .map(|b| b.line_integral(origin, dir_unit))
                .sum::<f64>()
    }

    /// The closed-form projection: each pixel is the line integral along
    /// `view.direction()` through [`ImageGeometry::pixel_center`].
    pub fn project(&self, view: &View, geom: &ImageGeometry) -> Image {
        let mut img = Image::new(geom.width, geom.height);
        let d = view.direction();
        img.data_mut()
            .par_chunks_mut(geom.width)
            .enumerate()
            .for_each(|(r, row)| {
                for (c, px) in row.iter_mut().enumerate() {
                    *px = self.line_integral(geom.pixel_center(view, c, r), d) as f32;
                }
            });
        img
    }

    /// Samples the phantom on a grid centred at the origin (the [`Volume`]
    /// placement), in parallel over z slices.
    ///
    /// `supersample = 1` point-samples voxel centres (right for blobs, which
    /// are smooth); `n > 1` averages an `n x n x n` grid of sub-samples per
    /// voxel cell, a box-filter that tames the aliasing of ellipsoid edges.
    /// `0` is taken as 1. Blobs are cut to zero beyond 9 standard deviations
    /// (Mahalanobis; 2.6e-18 of the peak) and no sample is an f32 subnormal.
    ///
    /// # Panics
    /// If a dimension is zero or a spacing is not positive and finite.
    pub fn sample(&self, dims: [usize; 3], spacing: [f64; 3], supersample: usize) -> Volume {
        let [nx, ny, nz] = dims;
        assert!(
            nx > 0 && ny > 0 && nz > 0,
            "phantom sample dimensions {dims:?} contain a zero"
        );
        let ss = supersample.max(1);
        let s = DVec3::from_array(spacing);
        // Sub-sample offsets in units of the spacing, centred on the voxel.
        let sub: Vec<f64> = (0..ss).map(|m| (m as f64 + 0.5) / ss as f64 - 0.5).collect();
        let weight = 1.0 / (ss * ss * ss) as f64;
        let centre = DVec3::new(
            (nx as f64 - 1.0) / 2.0,
            (ny as f64 - 1.0) / 2.0,
            (nz as f64 - 1.0) / 2.0,
        );
        let ell_box: Vec<DVec3> = self.ellipsoids.iter().map(Ellipsoid::aabb_half).collect();
        let blob_box: Vec<DVec3> = self.blobs.iter().map(Blob::aabb_half).collect();
        let mut values = vec![0.0f32; nx * ny * nz];
        values.par_chunks_mut(nx * ny).enumerate().for_each(|(k, slice)| {
            let z = (k as f64 - centre.z) * s.z;
            // Components whose bounding box meets this slab (z +- sz/2).
            let near = |c: f64, hz: f64| (c - z).abs() <= hz + 0.5 * s.z;
            let ells: Vec<usize> = (0..self.ellipsoids.len())
                .filter(|&n| near(self.ellipsoids[n].center.z, ell_box[n].z))
                .collect();
            let blobs: Vec<usize> = (0..self.blobs.len())
                .filter(|&n| near(self.blobs[n].center.z, blob_box[n].z))
                .collect();
            let mut row_ells = Vec::with_capacity(ells.len());
            let mut row_blobs = Vec::with_capacity(blobs.len());
            for (j, row) in slice.chunks_mut(nx).enumerate() {
                let y = (j as f64 - centre.y) * s.y;
                let near_y = |c: f64, hy: f64| (c - y).abs() <= hy + 0.5 * s.y;
                row_ells.clear();
                row_ells.extend(
                    ells.iter()
                        .copied()
                        .filter(|&n| near_y(self.ellipsoids[n].center.y, ell_box[n].y)),
                );
                row_blobs.clear();
                row_blobs.extend(
                    blobs
                        .iter()
                        .copied()
                        .filter(|&n| near_y(self.blobs[n].center.y, blob_box[n].y)),
                );
                if row_ells.is_empty() && row_blobs.is_empty() {
                    continue;
                }
                for (i, out) in row.iter_mut().enumerate() {
                    let x = (i as f64 - centre.x) * s.x;
                    let p0 = DVec3::new(x, y, z);
                    let mut acc = 0.0f64;
                    for &n in &row_ells {
                        if (self.ellipsoids[n].center.x - x).abs() > ell_box[n].x + 0.5 * s.x {
                            continue;
                        }
                        let e = &self.ellipsoids[n];
                        let mut inside = 0usize;
                        for &oz in &sub {
                            for &oy in &sub {
                                for &ox in &sub {
                                    inside += usize::from(e.contains(p0 + DVec3::new(ox, oy, oz) * s));
                                }
                            }
                        }
                        acc += e.density * inside as f64 * weight;
                    }
                    for &n in &row_blobs {
                        if (self.blobs[n].center.x - x).abs() > blob_box[n].x + 0.5 * s.x {
                            continue;
                        }
                        let b = &self.blobs[n];
                        if ss == 1 {
                            acc += b.value_cut(p0);
                        } else {
                            let mut sum = 0.0;
                            for &oz in &sub {
                                for &oy in &sub {
                                    for &ox in &sub {
                                        sum += b.value_cut(p0 + DVec3::new(ox, oy, oz) * s);
                                    }
                                }
                            }
                            acc += sum * weight;
                        }
                    }
                    // No subnormals: they are meaningless here and make
                    // arithmetic on the volume (in any renderer) crawl.
                    let v = acc as f32;
                    *out = if v.abs() < f32::MIN_POSITIVE { 0.0 } else { v };
                }
            }
        });
        Volume::from_vec(dims, spacing, values).expect("phantom sample: spacing must be positive and finite")
    }
}

/// Which built-in phantom to make.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PhantomKind {
    /// [`Phantom::spheres`]: the paper's dataset.
    Spheres,
    /// [`Phantom::shepp_logan`]: the Kak-Slaney head.
    SheppLogan,
    /// [`Phantom::blobs`]: smooth Gaussians, for accuracy measurements.
    Blobs,
}

/// An unknown phantom name.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("unknown phantom {0:?}: expected spheres, shepp-logan or blobs")]
pub struct ParsePhantomKindError(pub String);

impl FromStr for PhantomKind {
    type Err = ParsePhantomKindError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().replace('_', "-").as_str() {
            "spheres" => Ok(Self::Spheres),
            "shepp-logan" | "shepplogan" => Ok(Self::SheppLogan),
            "blobs" => Ok(Self::Blobs),
            _ => Err(ParsePhantomKindError(s.to_string())),
        }
    }
}

impl fmt::Display for PhantomKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Spheres => "spheres",
            Self::SheppLogan => "shepp-logan",
            Self::Blobs => "blobs",
        })
    }
}

impl PhantomKind {
    /// Every kind, for listings and loops.
    pub const ALL: [PhantomKind; 3] = [Self::Spheres, Self::SheppLogan, Self::Blobs];

    /// The paper's grid size, 128^3.
    pub const DEFAULT_DIMS: [usize; 3] = [128, 128, 128];

    /// Number of blobs [`build`] makes.
    pub const DEFAULT_BLOB_COUNT: usize = 8;

    /// Seed [`build`] uses for blobs, so every run sees the same phantom.
    pub const DEFAULT_SEED: u64 = 0x5eed_f00d;

    /// Sub-samples per axis [`build`] uses: 2 for ellipsoids (anti-aliased
    /// edges), 1 for blobs (smooth, so point samples are exact).
    pub fn default_supersample(self) -> usize {
        match self {
            Self::Spheres | Self::SheppLogan => 2,
            Self::Blobs => 1,
        }
    }

    /// The phantom sized to the box of a `dims` grid with `spacing`.
    pub fn phantom(self, dims: [usize; 3], spacing: [f64; 3]) -> Phantom {
        let h = [
            dims[0] as f64 * spacing[0] / 2.0,
            dims[1] as f64 * spacing[1] / 2.0,
            dims[2] as f64 * spacing[2] / 2.0,
        ];
        match self {
            Self::Spheres => Phantom::spheres(h[0].min(h[1]).min(h[2])),
            Self::SheppLogan => Phantom::shepp_logan(h),
            Self::Blobs => Phantom::blobs(h, Self::DEFAULT_BLOB_COUNT, Self::DEFAULT_SEED),
        }
    }
}

/// Builds a phantom of `kind` sized to the grid's box and samples it with
/// the kind's default supersampling.
///
/// # Panics
/// If a dimension is zero or a spacing is not positive and finite.
pub fn build(kind: PhantomKind, dims: [usize; 3], spacing: [f64; 3]) -> (Phantom, Volume) {
    let phantom = kind.phantom(dims, spacing);
    let volume = phantom.sample(dims, spacing, kind.default_supersample());
    (phantom, volume)
}

/// splitmix64 (Steele, Lea & Flood 2014): tiny, fast, and enough for
/// reproducible test scenes without a `rand` dependency.
struct SplitMix64(u64);

impl SplitMix64 {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)` with 53 random bits.
    fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    /// A uniformly distributed rotation (Shoemake's subgroup algorithm).
    fn rotation(&mut self) -> DQuat {
        let (u1, u2, u3) = (self.unit(), self.unit(), self.unit());
        let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
        let (t2, t3) = (std::f64::consts::TAU * u2, std::f64::consts::TAU * u3);
        DQuat::from_xyzw(a * t2.sin(), a * t2.cos(), b * t3.sin(), b * t3.cos()).normalize()
    }
}
