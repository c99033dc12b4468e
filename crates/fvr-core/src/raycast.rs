//! The reference ray caster: the `O(N^3)`-per-image baseline FVR is
//! measured against, in accuracy and in speed.
//!
//! # What it computes
//! The same quantity as FVR, by brute force: the volume is the interpolant
//! of its samples (trilinear or tricubic), extended with clamp-to-edge
//! inside the cell box `[-n s/2, n s/2]` and zero outside; a pixel is the
//! integral of that function over the chord of its ray through the box
//! ([`box_interval`]). The chord is cut into `n = ceil(chord / h)` equal
//! steps (`h` = [`RayCaster::step`] times the smallest spacing) that fill
//! it exactly and summed with the midpoint rule in `f64`, so a constant
//! volume `c` gives `c * chord` to rounding.
//!
//! # Depth cueing
//! With [`RayCaster::depth_cue`] `C > 0` each sample is weighted by
//! `g(x) = 1 - C (view . x + R) / (2R)`, `R` the volume's bounding radius
//! ([`Volume::bounding_radius`]): the front of the bounding sphere counts
//! 1, the back `1 - C`, as in FVR's [`Emission`](crate::renderer::Emission).
//! For a pixel ray `x = p + t d` with `p` in the image plane through the
//! origin, `view . x = t`. `g` is linear along the ray, so the midpoint rule
//! still integrates a constant exactly: `c chord (g(t0) + g(t1)) / 2`.
//!
//! # Cost model
//! A `W x H` image of a volume `N` voxels across costs about
//! `W H N / step` samples (each ray crosses ~`N` voxels;
//! [`RayCaster::sample_count`] gives the exact number), each 8 taps
//! (trilinear) or 64 taps (tricubic): `O(W H N)` per frame against FVR's
//! `O(W H log(W H))` after preprocessing. Bands of image rows go to rayon
//! threads; inside a band, rays are cast in small square tiles so that
//! neighbouring rays, which read the same cache lines, run close together.
//!
//! # Keeping it fast
//! [`PreparedVolume`] copies the samples once into a grid with a
//! two-voxel clamp-to-edge border. A sample point inside the cell box lies
//! in padded index coordinates `[1.5, n + 1.5]`, so all its taps (even the
//! cubic's, at `i - 1 ..= i + 2`) are inside the copy with half a voxel to
//! spare for rounding: the inner loop has no clamping and no branches but
//! the slice bounds checks, which never fail. Per ray the start point and
//! the increment are precomputed in index coordinates, so a sample costs
//! one multiply-add per axis (no matrix), a floor by the `1.5 * 2^52`
//! trick, and contiguous row reads. Measured on one core of a 2.6 GHz
//! Xeon (baseline x86-64, 512^2 image, step 0.5): about 9 ns per trilinear
//! and 40 ns per tricubic sample for a 128^3 volume, 14 and 47 ns for 256^3
//! (out of cache); threads scale it almost linearly.

use std::fmt;
use std::str::FromStr;

use glam::DVec3;
use rayon::prelude::*;
use thiserror::Error;

use crate::geometry::{box_interval, ImageGeometry, View};
use crate::image::Image;
use crate::volume::Volume;

/// How the ray caster reconstructs the volume between samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Interpolation {
    /// Separable linear, 2x2x2 taps: the classic ray caster.
    #[default]
    Trilinear,
    /// Separable Catmull-Rom cubic (Keys, `a = -1/2`), 4x4x4 taps: it
    /// interpolates the samples and is third-order accurate.
    Tricubic,
}

/// An unknown interpolation name.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("unknown interpolation {0:?}: expected trilinear or tricubic")]
pub struct ParseInterpolationError(pub String);

impl FromStr for Interpolation {
    type Err = ParseInterpolationError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "trilinear" | "linear" => Ok(Self::Trilinear),
            "tricubic" | "cubic" | "catmull-rom" => Ok(Self::Tricubic),
            _ => Err(ParseInterpolationError(s.to_string())),
        }
    }
}

impl fmt::Display for Interpolation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Trilinear => "trilinear",
            Self::Tricubic => "tricubic",
        })
    }
}

/// Errors from [`RayCaster`].
#[derive(Debug, Error, Clone, PartialEq)]
pub enum RaycastError {
    /// The step is not finite or below [`RayCaster::MIN_STEP`].
    #[error("ray step {0} must be finite and at least {min} voxels", min = RayCaster::MIN_STEP)]
    BadStep(f64),
    /// The depth cue is not in `[0, 1]`.
    #[error("depth cue {0} must be between 0 and 1")]
    BadDepthCue(f64),
    /// The output image does not have the geometry's size.
    #[error("output image is {got_width}x{got_height} but the geometry is {width}x{height}")]
    ImageSizeMismatch {
        /// Geometry width.
        width: usize,
        /// Geometry height.
        height: usize,
        /// Image width.
        got_width: usize,
        /// Image height.
        got_height: usize,
    },
}

/// Border, in voxels, of clamp-to-edge copies around a [`PreparedVolume`]:
/// enough for the cubic's taps at `floor(u) - 1 ..= floor(u) + 2` when `u`
/// is anywhere in the cell box.
const PAD: usize = 2;

/// Side of the square pixel tiles cast together (and rows per parallel
/// band): neighbouring rays read the same cache lines, so casting them
/// close together in time keeps those lines in cache.
const TILE: usize = 8;

/// A volume laid out for ray casting: the samples with a two-voxel
/// clamp-to-edge border, so that no tap needs clamping, and subnormal
/// values flushed to zero (they would put the inner loop on a slow path).
///
/// Making one costs a copy of the volume (about `(n+4)^3` floats); reuse it
/// with [`RayCaster::render_prepared`] when rendering many views.
#[derive(Debug, Clone)]
pub struct PreparedVolume {
    data: Vec<f32>,
    dims: [usize; 3],
    padded: [usize; 3],
    spacing: [f64; 3],
}

impl PreparedVolume {
    /// Copies `volume` into the padded layout (in parallel over z).
    pub fn new(volume: &Volume) -> Self {
        let dims = volume.dims();
        let [nx, ny, nz] = dims;
        let padded = [nx + 2 * PAD, ny + 2 * PAD, nz + 2 * PAD];
        let [px, py, _] = padded;
        let src = volume.as_slice();
        let clamp = |q: usize, n: usize| q.saturating_sub(PAD).min(n - 1);
        let mut data = vec![0.0f32; px * py * padded[2]];
        data.par_chunks_mut(px * py).enumerate().for_each(|(kp, slab)| {
            let k = clamp(kp, nz);
            for (jp, row) in slab.chunks_mut(px).enumerate() {
                let j = clamp(jp, ny);
                let line = &src[(k * ny + j) * nx..][..nx];
                for (dst, &v) in row[PAD..PAD + nx].iter_mut().zip(line) {
                    *dst = flush_subnormal(v);
                }
                let (first, last) = (row[PAD], row[PAD + nx - 1]);
                row[..PAD].fill(first);
                row[PAD + nx..].fill(last);
            }
        });
        Self {
            data,
            dims,
            padded,
            spacing: volume.spacing(),
        }
    }

    /// Dimensions `(nx, ny, nz)` of the original volume.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// Voxel spacing of the original volume.
    pub fn spacing(&self) -> [f64; 3] {
        self.spacing
    }

    /// Half-extent of the cell box, `n s / 2` per axis.
    pub fn half_extent(&self) -> [f64; 3] {
        [
            self.dims[0] as f64 * self.spacing[0] / 2.0,
            self.dims[1] as f64 * self.spacing[1] / 2.0,
            self.dims[2] as f64 * self.spacing[2] / 2.0,
        ]
    }

    /// Radius of the sphere around the origin holding the cell box (as
    /// [`Volume::bounding_radius`]): the depth cue's `R`.
    pub fn bounding_radius(&self) -> f64 {
        let h = self.half_extent();
        (h[0] * h[0] + h[1] * h[1] + h[2] * h[2]).sqrt()
    }
}

/// Zero for subnormal `v` (below `1.2e-38` in magnitude). Arithmetic on
/// subnormals takes a slow microcode path on x86 (about 100 cycles), and a
/// volume with a few percent of them (the far tails of a Gaussian) renders
/// several times slower; the change is below any representable signal.
#[inline]
fn flush_subnormal(v: f32) -> f32 {
    if v.is_subnormal() {
        0.0
    } else {
        v
    }
}

/// The brute-force renderer: march every ray through the volume.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayCaster {
    /// Sampling step in voxels of the smallest spacing (0.5: two samples
    /// per voxel, the usual Nyquist-minded default).
    pub step: f64,
    /// Reconstruction between samples.
    pub interpolation: Interpolation,
    /// Depth-cue strength `C` in `[0, 1]` (see the module docs); 0, the
    /// default, turns it off.
    pub depth_cue: f64,
}

impl Default for RayCaster {
    fn default() -> Self {
        Self {
            step: 0.5,
            interpolation: Interpolation::Trilinear,
            depth_cue: 0.0,
        }
    }
}

/// Per-render constants of the index-space mapping.
struct Frame<'a> {
    data: &'a [f32],
    /// Strides of y and z in the padded grid.
    sy: usize,
    sz: usize,
    half: [f64; 3],
    /// World-to-index scale `1 / s` per axis.
    inv_s: DVec3,
    /// Padded index of the world origin: `(n - 1)/2 + PAD`.
    offset: DVec3,
    step_world: f64,
    /// Depth cue `g(t) = g0 - g1 (view . x)`: `g0 = 1 - C/2`, `g1 = C / (2R)`;
    /// `None` when `C = 0`.
    cue: Option<(f64, f64)>,
}

impl RayCaster {
    /// Smallest accepted step, in voxels: below it a ray would take
    /// millions of samples for no gain.
    pub const MIN_STEP: f64 = 1e-4;

    /// A ray caster with `step` (voxels of the smallest spacing) and
    /// `interpolation`.
    pub fn new(step: f64, interpolation: Interpolation) -> Self {
        Self {
            step,
            interpolation,
            depth_cue: 0.0,
        }
    }

    /// The same ray caster with depth-cue strength `c` (checked when rendering).
    pub fn with_depth_cue(self, c: f64) -> Self {
        Self { depth_cue: c, ..self }
    }

    fn check(&self) -> Result<(), RaycastError> {
        if !(self.step.is_finite() && self.step >= Self::MIN_STEP) {
            return Err(RaycastError::BadStep(self.step));
        }
        if !(0.0..=1.0).contains(&self.depth_cue) {
            return Err(RaycastError::BadDepthCue(self.depth_cue));
        }
        Ok(())
    }

    /// Renders `volume` into `out` (which must match `geom`'s size).
    ///
    /// Prepares the padded copy on every call; use [`RayCaster::prepare`]
    /// and [`RayCaster::render_prepared`] to pay that once for many views.
    pub fn render(
        &self,
        volume: &Volume,
        view: &View,
        geom: &ImageGeometry,
        out: &mut Image,
    ) -> Result<(), RaycastError> {
        self.check()?;
        check_size(geom, out)?;
        self.render_prepared(&PreparedVolume::new(volume), view, geom, out)
    }

    /// [`RayCaster::render`] into a new image.
    pub fn render_new(&self, volume: &Volume, view: &View, geom: &ImageGeometry) -> Result<Image, RaycastError> {
        let mut out = Image::new(geom.width, geom.height);
        self.render(volume, view, geom, &mut out)?;
        Ok(out)
    }

    /// The exact number of samples a render of a `dims` volume with
    /// `spacing` takes (the cost model's `W H N / step`, counted ray by ray),
    /// for reporting time per sample.
    pub fn sample_count(
        &self,
        dims: [usize; 3],
        spacing: [f64; 3],
        view: &View,
        geom: &ImageGeometry,
    ) -> Result<u64, RaycastError> {
        self.check()?;
        let half = [0, 1, 2].map(|a| dims[a] as f64 * spacing[a] / 2.0);
        let step_world = self.step * spacing[0].min(spacing[1]).min(spacing[2]);
        let d = view.direction();
        let count = (0..geom.height)
            .into_par_iter()
            .map(|r| {
                (0..geom.width)
                    .map(|c| {
                        let (t0, t1) = box_interval(geom.pixel_center(view, c, r), d, half);
                        ray_steps(t1 - t0, step_world).map_or(0, |n| n as u64)
                    })
                    .sum::<u64>()
            })
            .sum();
        Ok(count)
    }

    /// The padded copy [`RayCaster::render_prepared`] reads.
    pub fn prepare(&self, volume: &Volume) -> PreparedVolume {
        PreparedVolume::new(volume)
    }

    /// Renders a prepared volume into `out`.
    pub fn render_prepared(
        &self,
        volume: &PreparedVolume,
        view: &View,
        geom: &ImageGeometry,
        out: &mut Image,
    ) -> Result<(), RaycastError> {
        self.check()?;
        check_size(geom, out)?;
        let s = DVec3::from_array(volume.spacing);
        let n = DVec3::new(volume.dims[0] as f64, volume.dims[1] as f64, volume.dims[2] as f64);
        let pad = PAD as f64;
        let frame = Frame {
            data: &volume.data,
            sy: volume.padded[0],
            sz: volume.padded[0] * volume.padded[1],
            half: volume.half_extent(),
            inv_s: s.recip(),
            offset: (n - 1.0) * 0.5 + pad,
            step_world: self.step * s.min_element(),
            cue: (self.depth_cue > 0.0).then(|| {
                let r = volume.bounding_radius();
                (1.0 - self.depth_cue / 2.0, self.depth_cue / (2.0 * r))
            }),
        };
        let width = geom.width;
        match self.interpolation {
            Interpolation::Trilinear => render_with(&frame, view, geom, width, out, trilinear),
            Interpolation::Tricubic => render_with(&frame, view, geom, width, out, tricubic),
        }
        Ok(())
    }
}

fn check_size(geom: &ImageGeometry, out: &Image) -> Result<(), RaycastError> {
    if out.width() == geom.width && out.height() == geom.height {
        Ok(())
    } else {
        Err(RaycastError::ImageSizeMismatch {
            width: geom.width,
            height: geom.height,
            got_width: out.width(),
            got_height: out.height(),
        })
    }
}

/// Runs `sample` (the interpolant at a padded index position) along every
/// ray; generic so each interpolation gets its own inlined loop.
fn render_with<F>(frame: &Frame<'_>, view: &View, geom: &ImageGeometry, width: usize, out: &mut Image, sample: F)
where
    F: Fn(&Frame<'_>, DVec3) -> f64 + Sync,
{
    let d = view.direction();
    let (right, up) = (view.right(), view.up());
    // Bands of TILE rows in parallel; inside a band, TILE x TILE tiles, so
    // rays that run side by side (and read the same cache lines) are cast
    // close together in time.
    out.data_mut()
        .par_chunks_mut(TILE * width)
        .enumerate()
        .for_each(|(band, rows)| {
            let r0 = band * TILE;
            let band_rows = rows.len() / width;
            for c0 in (0..width).step_by(TILE) {
                for dr in 0..band_rows {
                    let row = &mut rows[dr * width..][..width];
                    for (c, px) in row.iter_mut().enumerate().skip(c0).take(TILE) {
                        let (a, b) = geom.pixel_offset(c as f64, (r0 + dr) as f64);
                        *px = march(frame, a * right + b * up, d, &sample) as f32;
                    }
                }
            }
        });
}

/// The midpoint-rule integral along one ray through `origin` (unit `dir`).
#[inline(always)]
fn march<F>(frame: &Frame<'_>, origin: DVec3, dir: DVec3, sample: &F) -> f64
where
    F: Fn(&Frame<'_>, DVec3) -> f64,
{
    let (t0, t1) = box_interval(origin, dir, frame.half);
    let chord = t1 - t0;
    let Some(steps) = ray_steps(chord, frame.step_world) else {
        return 0.0;
    };
    let dt = chord / steps;
    let start = (origin + (t0 + 0.5 * dt) * dir) * frame.inv_s + frame.offset;
    let inc = dir * dt * frame.inv_s;
    let mut sum = 0.0f64;
    let mut kf = 0.0f64;
    match frame.cue {
        None => {
            for _ in 0..steps as usize {
                // From the start each time: no drift over long rays.
                sum += sample(frame, start + inc * kf);
                kf += 1.0;
            }
        }
        Some((g0, g1)) => {
            // g at sample k: g0 - g1 (view . x_k), linear in k.
            let ga = g0 - g1 * (dir.dot(origin) + t0 + 0.5 * dt);
            let gb = g1 * dt;
            for _ in 0..steps as usize {
                sum += sample(frame, start + inc * kf) * (ga - gb * kf);
                kf += 1.0;
            }
        }
    }
    sum * dt
}

/// Number of equal steps (at least 1) that fill a chord with steps no longer
/// than `step_world`, as an `f64`; `None` when the ray misses.
#[inline(always)]
fn ray_steps(chord: f64, step_world: f64) -> Option<f64> {
    if chord.is_nan() || chord <= 0.0 {
        None
    } else {
        Some((chord / step_world).ceil().max(1.0))
    }
}

/// `1.5 * 2^52`: adding it rounds an `f64` of magnitude below `2^51` to an
/// integer and leaves that integer in the low mantissa bits.
const ROUND_MAGIC: f64 = 6_755_399_441_055_744.0;

/// Cell index and fraction of index coordinate `x >= 1/2`: `i` is `x - 1/2`
/// rounded to nearest, so it is `floor(x)` (or `x - 1` when `x` is an
/// integer) and the fraction `x - i` lies in `[0, 1]`, valid for either
/// interpolant. Cheaper than `floor` plus two conversions on baseline x86-64.
#[inline(always)]
fn split(x: f64) -> (usize, f64) {
    let r = (x - 0.5) + ROUND_MAGIC;
    (r.to_bits() as u32 as usize, x - (r - ROUND_MAGIC))
}

/// Trilinear interpolation at padded index `u` (inside the cell box).
#[inline(always)]
fn trilinear(f: &Frame<'_>, u: DVec3) -> f64 {
    let ((i, wx), (j, wy), (k, wz)) = (split(u.x), split(u.y), split(u.z));
    let base = i + j * f.sy + k * f.sz;
    let (sy, sz) = (f.sy, f.sz);
    // Two 2x2 patches: one slice range each, then fixed offsets inside it.
    let lower = &f.data[base..base + sy + 2];
    let upper = &f.data[base + sz..base + sz + sy + 2];
    let lerp = |a: f32, b: f32| a as f64 + wx * (b as f64 - a as f64);
    let c00 = lerp(lower[0], lower[1]);
    let c10 = lerp(lower[sy], lower[sy + 1]);
    let c01 = lerp(upper[0], upper[1]);
    let c11 = lerp(upper[sy], upper[sy + 1]);
    let c0 = c00 + wy * (c10 - c00);
    let c1 = c01 + wy * (c11 - c01);
    c0 + wz * (c1 - c0)
}

/// Catmull-Rom weights for taps `-1, 0, 1, 2` at fraction `t` in `[0, 1]`.
#[inline(always)]
fn catmull_rom(t: f64) -> [f64; 4] {
    let t2 = t * t;
    let t3 = t2 * t;
    [
        0.5 * (-t3 + 2.0 * t2 - t),
        0.5 * (3.0 * t3 - 5.0 * t2 + 2.0),
        0.5 * (-3.0 * t3 + 4.0 * t2 + t),
        0.5 * (t3 - t2),
    ]
}

/// Separable Catmull-Rom interpolation at padded index `u`.
#[inline(always)]
fn tricubic(f: &Frame<'_>, u: DVec3) -> f64 {
    let ((i, fx), (j, fy), (k, fz)) = (split(u.x), split(u.y), split(u.z));
    let (wx, wy, wz) = (catmull_rom(fx), catmull_rom(fy), catmull_rom(fz));
    // Taps start one voxel before (i, j, k); PAD >= 2 keeps them in range.
    let base = (i - 1) + (j - 1) * f.sy + (k - 1) * f.sz;
    let mut acc = 0.0;
    for (dz, &wzv) in wz.iter().enumerate() {
        let mut plane = 0.0;
        for (dy, &wyv) in wy.iter().enumerate() {
            let at = base + dz * f.sz + dy * f.sy;
            let row: &[f32; 4] = f.data[at..at + 4].try_into().expect("a 4-tap row");
            let line = wx[0] * row[0] as f64 + wx[1] * row[1] as f64 + wx[2] * row[2] as f64 + wx[3] * row[3] as f64;
            plane += wyv * line;
        }
        acc += wzv * plane;
    }
    acc
}
