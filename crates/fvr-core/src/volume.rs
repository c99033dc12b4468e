//! A scalar volume on a regular grid, with voxel spacing, centred at the origin.

use std::sync::OnceLock;

use ndarray::Array3;
use rayon::prelude::*;
use thiserror::Error;
use xxhash_rust::xxh3::{xxh3_128, Xxh3};

/// Errors from constructing or checking a [`Volume`].
#[derive(Debug, Error, Clone, PartialEq)]
pub enum VolumeError {
    /// A dimension is zero.
    #[error("volume dimensions {0}x{1}x{2} contain a zero")]
    EmptyDimension(usize, usize, usize),
    /// The number of values does not match the dimensions.
    #[error("volume has {got} values but dimensions {nx}x{ny}x{nz} need {want}")]
    LengthMismatch {
        /// Values given.
        got: usize,
        /// Values needed.
        want: usize,
        /// x dimension.
        nx: usize,
        /// y dimension.
        ny: usize,
        /// z dimension.
        nz: usize,
    },
    /// A voxel spacing is not a positive finite number.
    #[error("voxel spacing {0:?} must be positive and finite on every axis")]
    BadSpacing([f64; 3]),
    /// A voxel holds NaN or an infinity.
    #[error("voxel (i={i}, j={j}, k={k}) is {value}: the volume must hold finite values")]
    NonFinite {
        /// x index.
        i: usize,
        /// y index.
        j: usize,
        /// z index.
        k: usize,
        /// The offending value.
        value: f32,
    },
}

/// A scalar volume: `f32` samples on a regular grid with spacing in world
/// units (millimetres for medical data).
///
/// Storage is an [`Array3`] of shape `(nz, ny, nx)` in C order, so `i` (x)
/// is the fastest index, as in NIfTI and raw files. Sample `(i, j, k)` sits
/// at world position `((i - (nx-1)/2) sx, (j - (ny-1)/2) sy, (k - (nz-1)/2) sz)`:
/// the grid is centred at the origin. Each sample stands for a cell of size
/// `sx * sy * sz`, so the volume occupies the box `[-nx sx/2, nx sx/2] x ...`.
#[derive(Debug, Clone)]
pub struct Volume {
    data: Array3<f32>,
    spacing: [f64; 3],
    /// The one read every check and statistic comes from, made on first use.
    summary: OnceLock<VolumeSummary>,
}

impl PartialEq for Volume {
    /// Equal samples and spacing (whether a summary was made does not count).
    fn eq(&self, other: &Self) -> bool {
        self.spacing == other.spacing && self.data == other.data
    }
}

/// Everything preprocessing asks of a volume's samples, from one parallel
/// read of them ([`Volume::summary`]): the finiteness check, the range and
/// sum, the border's median and spread, and the content hash the spectral
/// cache keys on. The loader, the gradient, the noise floor, kd auto, the
/// spectrum's per-term constants and the cache key all read it here
/// instead of making a pass of their own.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VolumeSummary {
    /// The first voxel (in storage order) that is NaN or infinite: its
    /// index in [`Volume::as_slice`] and value.
    pub first_non_finite: Option<(usize, f32)>,
    /// Smallest value (NaN ignored).
    pub min: f32,
    /// Largest value (NaN ignored).
    pub max: f32,
    /// Sum of the values, in f64.
    pub sum: f64,
    /// The median of the voxels on the six faces ([`Volume::background`]).
    pub background: f64,
    /// The median absolute deviation of the face voxels from
    /// [`VolumeSummary::background`].
    pub border_mad: f64,
    /// xxh3-128 of the per-plane xxh3-128 digests of every sample's
    /// little-endian bits, z plane by z plane (a tree hash, so the planes
    /// hash in parallel).
    pub content_hash: u128,
}

impl Volume {
    /// Wraps an array of shape `(nz, ny, nx)` with spacing `(sx, sy, sz)`.
    pub fn new(data: Array3<f32>, spacing: [f64; 3]) -> Result<Self, VolumeError> {
        let (nz, ny, nx) = data.dim();
        if nx == 0 || ny == 0 || nz == 0 {
            return Err(VolumeError::EmptyDimension(nx, ny, nz));
        }
        if spacing.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(VolumeError::BadSpacing(spacing));
        }
        let data = if data.is_standard_layout() {
            data
        } else {
            data.as_standard_layout().to_owned()
        };
        Ok(Self {
            data,
            spacing,
            summary: OnceLock::new(),
        })
    }

    /// Builds a volume from values in x-fastest order.
    pub fn from_vec(dims: [usize; 3], spacing: [f64; 3], values: Vec<f32>) -> Result<Self, VolumeError> {
        let [nx, ny, nz] = dims;
        if nx == 0 || ny == 0 || nz == 0 {
            return Err(VolumeError::EmptyDimension(nx, ny, nz));
        }
        let want = nx.checked_mul(ny).and_then(|v| v.checked_mul(nz)).unwrap_or(usize::MAX);
        if values.len() != want {
            return Err(VolumeError::LengthMismatch {
                got: values.len(),
                want,
                nx,
                ny,
                nz,
            });
        }
        let data = Array3::from_shape_vec((nz, ny, nx), values).expect("length checked above");
        Self::new(data, spacing)
    }

    /// Builds a volume by evaluating `f(x, y, z)` at every sample's world position.
    pub fn from_fn(
        dims: [usize; 3],
        spacing: [f64; 3],
        mut f: impl FnMut(f64, f64, f64) -> f64,
    ) -> Result<Self, VolumeError> {
        let [nx, ny, nz] = dims;
        let mut values = Vec::with_capacity(nx.saturating_mul(ny).saturating_mul(nz));
        let c = [
            (nx as f64 - 1.0) / 2.0,
            (ny as f64 - 1.0) / 2.0,
            (nz as f64 - 1.0) / 2.0,
        ];
        for k in 0..nz {
            let z = (k as f64 - c[2]) * spacing[2];
            for j in 0..ny {
                let y = (j as f64 - c[1]) * spacing[1];
                for i in 0..nx {
                    let x = (i as f64 - c[0]) * spacing[0];
                    values.push(f(x, y, z) as f32);
                }
            }
        }
        Self::from_vec(dims, spacing, values)
    }

    /// The volume resampled onto `dims` samples covering the same box
    /// (spacing `n_i s_i / dims_i`), by trilinear interpolation of the
    /// samples, clamped at the border: a stand-in of another size for
    /// benchmarks (the paper's 256^3 brain from the bundled head).
    pub fn resampled(&self, dims: [usize; 3]) -> Result<Self, VolumeError> {
        let old = self.dims();
        let spacing = [0, 1, 2].map(|a| old[a] as f64 * self.spacing[a] / dims[a].max(1) as f64);
        // Per axis and output index: the lower source index and its weight.
        let taps = |a: usize| -> Vec<(usize, f32)> {
            (0..dims[a])
                .map(|i| {
                    let x = (i as f64 - (dims[a] as f64 - 1.0) / 2.0) * spacing[a];
                    let f = (x / self.spacing[a] + (old[a] as f64 - 1.0) / 2.0).clamp(0.0, (old[a] - 1) as f64);
                    let lo = (f.floor() as usize).min(old[a].saturating_sub(2));
                    (lo, (f - lo as f64) as f32)
                })
                .collect()
        };
        let (tx, ty, tz) = (taps(0), taps(1), taps(2));
        let at = |i: usize, j: usize, k: usize| self.get(i.min(old[0] - 1), j.min(old[1] - 1), k.min(old[2] - 1));
        let lerp = |a: f32, b: f32, w: f32| a + (b - a) * w;
        let mut values = Vec::with_capacity(dims.iter().product());
        for &(k, wz) in &tz {
            for &(j, wy) in &ty {
                for &(i, wx) in &tx {
                    let plane = |k: usize| {
                        let row = |j: usize| lerp(at(i, j, k), at(i + 1, j, k), wx);
                        lerp(row(j), row(j + 1), wy)
                    };
                    values.push(lerp(plane(k), plane(k + 1), wz));
                }
            }
        }
        Self::from_vec(dims, spacing, values)
    }

    /// `(nx, ny, nz)`.
    pub fn dims(&self) -> [usize; 3] {
        let (nz, ny, nx) = self.data.dim();
        [nx, ny, nz]
    }

    /// Voxel spacing `(sx, sy, sz)` in world units.
    pub fn spacing(&self) -> [f64; 3] {
        self.spacing
    }

    /// The samples, shape `(nz, ny, nx)`, standard (C) layout.
    pub fn data(&self) -> &Array3<f32> {
        &self.data
    }

    /// The samples as one x-fastest slice.
    pub fn as_slice(&self) -> &[f32] {
        self.data
            .as_slice()
            .expect("standard layout is enforced on construction")
    }

    /// Number of voxels.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// Always false: a volume has at least one voxel.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Sample value at `(i, j, k)`.
    ///
    /// # Panics
    /// If an index is out of range.
    pub fn get(&self, i: usize, j: usize, k: usize) -> f32 {
        self.data[[k, j, i]]
    }

    /// World position of sample `(i, j, k)` (indices may be fractional).
    pub fn world_position(&self, i: f64, j: f64, k: f64) -> [f64; 3] {
        let [nx, ny, nz] = self.dims();
        [
            (i - (nx as f64 - 1.0) / 2.0) * self.spacing[0],
            (j - (ny as f64 - 1.0) / 2.0) * self.spacing[1],
            (k - (nz as f64 - 1.0) / 2.0) * self.spacing[2],
        ]
    }

    /// Half-extent of the box the voxel cells occupy, per axis: `n_i s_i / 2`.
    pub fn half_extent(&self) -> [f64; 3] {
        let d = self.dims();
        [
            d[0] as f64 * self.spacing[0] / 2.0,
            d[1] as f64 * self.spacing[1] / 2.0,
            d[2] as f64 * self.spacing[2] / 2.0,
        ]
    }

    /// Radius of the sphere around the origin that holds the whole volume box.
    pub fn bounding_radius(&self) -> f64 {
        let h = self.half_extent();
        (h[0] * h[0] + h[1] * h[1] + h[2] * h[2]).sqrt()
    }

    /// Volume of one voxel cell, `sx sy sz`.
    pub fn voxel_volume(&self) -> f64 {
        self.spacing[0] * self.spacing[1] * self.spacing[2]
    }

    /// The volume's [`VolumeSummary`]: made by one parallel read of the
    /// samples on the first call, then kept.
    pub fn summary(&self) -> &VolumeSummary {
        self.summary.get_or_init(|| summarize(self.as_slice(), self.dims()))
    }

    /// The first voxel (in storage order) that is NaN or infinite, as an error.
    pub fn check_finite(&self) -> Result<(), VolumeError> {
        let [nx, ny, _] = self.dims();
        match self.summary().first_non_finite {
            None => Ok(()),
            Some((p, value)) => Err(VolumeError::NonFinite {
                i: p % nx,
                j: (p / nx) % ny,
                k: p / (nx * ny),
                value,
            }),
        }
    }

    /// The background: the median of the voxels on the six faces of the
    /// grid, in f64.
    ///
    /// Preprocessing subtracts it (and adds it back analytically), so a
    /// non-zero background does not wrap around, and the smoothed gradient
    /// takes the volume to continue at it beyond its box. The median, not
    /// the mean: a scan cut through the body (a head's neck on the bottom
    /// face) keeps the air's value, where the mean would put a step at
    /// every face of air and light the box's faces in shaded images.
    pub fn background(&self) -> f64 {
        self.summary().background
    }

    /// Smallest and largest value.
    pub fn value_range(&self) -> (f32, f32) {
        let s = self.summary();
        (s.min, s.max)
    }

    /// Largest absolute value, in f64.
    pub fn max_abs(&self) -> f64 {
        let s = self.summary();
        (s.min as f64).abs().max((s.max as f64).abs())
    }
}

/// One plane's share of a [`VolumeSummary`].
struct PlaneSummary {
    first_non_finite: Option<(usize, f32)>,
    min: f32,
    max: f32,
    sum: f64,
    border: Vec<f32>,
    hash: u128,
}

/// The summary of `samples` (x fastest, `dims`), its z planes read in
/// parallel, each once.
fn summarize(samples: &[f32], dims: [usize; 3]) -> VolumeSummary {
    let [nx, ny, nz] = dims;
    let plane_len = nx * ny;
    let planes: Vec<PlaneSummary> = samples
        .par_chunks(plane_len)
        .enumerate()
        .map(|(k, plane)| {
            let (mut min, mut max, mut sum) = (f32::INFINITY, f32::NEG_INFINITY, 0.0f64);
            let mut first_non_finite = None;
            let mut border = Vec::new();
            for (j, row) in plane.chunks_exact(nx).enumerate() {
                let mut row_sum = 0.0f64;
                for (i, &v) in row.iter().enumerate() {
                    min = min.min(v);
                    max = max.max(v);
                    row_sum += v as f64;
                    if first_non_finite.is_none() && !v.is_finite() {
                        first_non_finite = Some((k * plane_len + j * nx + i, v));
                    }
                }
                sum += row_sum;
                push_border_of_row(row, j, k, ny, nz, &mut border);
            }
            let hash = if cfg!(target_endian = "little") {
                // The samples' memory is their little-endian bits.
                xxh3_128(bytemuck::cast_slice(plane))
            } else {
                let bytes: Vec<u8> = plane.iter().flat_map(|x| x.to_bits().to_le_bytes()).collect();
                xxh3_128(&bytes)
            };
            PlaneSummary {
                first_non_finite,
                min,
                max,
                sum,
                border,
                hash,
            }
        })
        .collect();
    let mut tree = Xxh3::new();
    tree.update(&(planes.len() as u64).to_le_bytes());
    let mut border = Vec::with_capacity(border_count(dims));
    let (mut min, mut max, mut sum) = (f32::INFINITY, f32::NEG_INFINITY, 0.0f64);
    let mut first_non_finite = None;
    for p in &planes {
        tree.update(&p.hash.to_le_bytes());
        min = min.min(p.min);
        max = max.max(p.max);
        sum += p.sum;
        first_non_finite = first_non_finite.or(p.first_non_finite);
        border.extend_from_slice(&p.border);
    }
    drop(planes);
    let background = median(&mut border);
    border
        .iter_mut()
        .for_each(|v| *v = (*v as f64 - background).abs() as f32);
    let border_mad = median(&mut border);
    VolumeSummary {
        first_non_finite,
        min,
        max,
        sum,
        background,
        border_mad,
        content_hash: tree.digest128(),
    }
}

/// Appends the border voxels in x row `(j, k)` of a volume with `ny` rows
/// and `nz` planes to `out`: the whole row on a y or z face, else its two
/// ends (one when `nx == 1`).
fn push_border_of_row(row: &[f32], j: usize, k: usize, ny: usize, nz: usize, out: &mut Vec<f32>) {
    if k == 0 || k == nz - 1 || j == 0 || j == ny - 1 {
        out.extend_from_slice(row);
    } else if row.len() > 1 {
        out.extend([row[0], row[row.len() - 1]]);
    } else {
        out.push(row[0]);
    }
}

/// How many voxels lie on the faces of a `dims` grid.
fn border_count([nx, ny, nz]: [usize; 3]) -> usize {
    let inner = |n: usize| n.saturating_sub(2);
    nx * ny * nz - inner(nx) * inner(ny) * inner(nz)
}

/// The median of `values` (the mean of the two middle ones for an even
/// count), reordering them; 0 for none.
pub(crate) fn median(values: &mut [f32]) -> f64 {
    let n = values.len();
    if n == 0 {
        return 0.0;
    }
    let (lower, &mut mid, _) = values.select_nth_unstable_by(n / 2, f32::total_cmp);
    if n % 2 == 1 {
        mid as f64
    } else {
        let below = lower.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        0.5 * (below as f64 + mid as f64)
    }
}

/// What preprocessing needs to know of a volume before transforming it:
/// the background (the median of the border voxels) and the range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaneStats {
    /// The median of the voxels on the six faces ([`Volume::background`]).
    pub background: f64,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
}

impl PlaneStats {
    /// The largest absolute deviation from the background.
    pub fn max_deviation(&self) -> f64 {
        (self.max - self.background)
            .abs()
            .max((self.min - self.background).abs())
    }
}

/// A volume read one z plane at a time (x fastest in a plane), so that
/// preprocessing can stream a volume too large to hold: the spectrum is
/// built plane by plane and only the band an image needs is kept.
///
/// [`Volume`] is one; a synthetic volume evaluated per plane is another
/// (see the big-volume tests). `plane` may be called from several threads
/// and more than once per plane.
pub trait PlaneSource: Sync {
    /// `(nx, ny, nz)`.
    fn dims(&self) -> [usize; 3];
    /// Voxel spacing, world units.
    fn spacing(&self) -> [f64; 3];
    /// Writes plane `k` (`nx * ny` values, x fastest) into `out`.
    fn plane(&self, k: usize, out: &mut [f32]);

    /// The background and range, checking that every value is finite
    /// (the first non-finite voxel in storage order is the error).
    fn stats(&self) -> Result<PlaneStats, VolumeError> {
        let [nx, ny, nz] = self.dims();
        let mut buf = vec![0.0f32; nx * ny];
        let mut border = Vec::with_capacity(border_count([nx, ny, nz]));
        let (mut min, mut max) = (f64::INFINITY, f64::NEG_INFINITY);
        for k in 0..nz {
            self.plane(k, &mut buf);
            if let Some(p) = buf.iter().position(|v| !v.is_finite()) {
                return Err(VolumeError::NonFinite {
                    i: p % nx,
                    j: p / nx,
                    k,
                    value: buf[p],
                });
            }
            for (j, row) in buf.chunks_exact(nx).enumerate() {
                for &v in row {
                    min = min.min(v as f64);
                    max = max.max(v as f64);
                }
                push_border_of_row(row, j, k, ny, nz, &mut border);
            }
        }
        Ok(PlaneStats {
            background: median(&mut border),
            min,
            max,
        })
    }
}

impl PlaneSource for Volume {
    fn dims(&self) -> [usize; 3] {
        Volume::dims(self)
    }
    fn spacing(&self) -> [f64; 3] {
        Volume::spacing(self)
    }
    fn plane(&self, k: usize, out: &mut [f32]) {
        let [nx, ny, _] = Volume::dims(self);
        out.copy_from_slice(&self.as_slice()[k * nx * ny..(k + 1) * nx * ny]);
    }
    fn stats(&self) -> Result<PlaneStats, VolumeError> {
        self.check_finite()?;
        let s = self.summary();
        Ok(PlaneStats {
            background: s.background,
            min: s.min as f64,
            max: s.max as f64,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The median by sorting a copy (not the selection `median` uses).
    fn sorted_median(mut v: Vec<f64>) -> f64 {
        v.sort_by(f64::total_cmp);
        let n = v.len();
        if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        }
    }

    #[test]
    fn the_summary_matches_direct_sums_and_medians() {
        // Unequal sides, one of them 2 (no interior along y), a value pattern
        // with a background of 3 on most faces.
        for dims in [[7usize, 5, 6], [4, 2, 9], [1, 3, 3], [9, 8, 1]] {
            let [nx, ny, nz] = dims;
            let mut values = Vec::new();
            let mut border = Vec::new();
            for k in 0..nz {
                for j in 0..ny {
                    for i in 0..nx {
                        let v = 3.0 + ((i * 7 + j * 13 + k * 29) % 11) as f32 * 0.25 - if i == 0 { 1.0 } else { 0.0 };
                        values.push(v);
                        let face = i == 0 || i == nx - 1 || j == 0 || j == ny - 1 || k == 0 || k == nz - 1;
                        if face {
                            border.push(v as f64);
                        }
                    }
                }
            }
            let vol = Volume::from_vec(dims, [1.0, 2.0, 0.5], values.clone()).unwrap();
            let s = *vol.summary();
            let background = sorted_median(border.clone());
            let mad = sorted_median(border.iter().map(|v| (v - background).abs()).collect());
            let sum: f64 = values.iter().map(|&v| v as f64).sum();
            let (lo, hi) = values
                .iter()
                .fold((f32::MAX, f32::MIN), |(a, b), &v| (a.min(v), b.max(v)));
            assert_eq!(s.first_non_finite, None);
            assert_eq!((s.min, s.max), (lo, hi), "{dims:?}");
            assert!((s.sum - sum).abs() <= 1e-12 * sum.abs(), "{dims:?}: {} vs {sum}", s.sum);
            assert_eq!(s.background, background, "{dims:?}");
            assert!((s.border_mad - mad).abs() < 1e-6, "{dims:?}: {} vs {mad}", s.border_mad);
            assert_eq!(border_count(dims), border.len());
            // The hash follows the content: one changed sample changes it,
            // an equal volume (and a clone, which keeps the summary) agrees.
            let same = Volume::from_vec(dims, [1.0, 2.0, 0.5], values.clone()).unwrap();
            assert_eq!(same.summary().content_hash, s.content_hash);
            assert_eq!(vol.clone().summary(), vol.summary());
            let mut changed = values.clone();
            let last = changed.len() - 1;
            changed[last] += 1e-3;
            let other = Volume::from_vec(dims, [1.0, 2.0, 0.5], changed).unwrap();
            assert_ne!(other.summary().content_hash, s.content_hash, "{dims:?}");
        }
    }

    #[test]
    fn the_first_non_finite_voxel_in_storage_order_is_reported() {
        let dims = [5, 4, 6];
        let mut values = vec![1.0f32; 120];
        // Later planes first in the list: the parallel read must still
        // report the earliest in storage order.
        for (p, v) in [(117, f32::NAN), (61, f32::NEG_INFINITY), (43, f32::INFINITY)] {
            values[p] = v;
        }
        let vol = Volume::from_vec(dims, [1.0; 3], values).unwrap();
        assert_eq!(vol.summary().first_non_finite, Some((43, f32::INFINITY)));
        let err = vol.check_finite().unwrap_err();
        assert_eq!(
            err,
            VolumeError::NonFinite {
                i: 43 % 5,
                j: (43 / 5) % 4,
                k: 43 / 20,
                value: f32::INFINITY
            }
        );
        // NaN is ignored by the range, as by f32::min and max.
        assert_eq!(vol.value_range(), (f32::NEG_INFINITY, f32::INFINITY));
    }

    #[test]
    fn resampling_keeps_the_box_and_linear_functions() {
        let f = |x: f64, y: f64, z: f64| 0.5 * x - 0.25 * y + 0.125 * z + 3.0;
        let v = Volume::from_fn([9, 7, 5], [1.0, 1.5, 2.0], f).unwrap();
        let r = v.resampled([13, 11, 6]).unwrap();
        assert_eq!(r.dims(), [13, 11, 6]);
        for a in 0..3 {
            assert!((r.half_extent()[a] - v.half_extent()[a]).abs() < 1e-12);
        }
        // Inside the hull of the old samples (|x| <= 4, |y| <= 4.5,
        // |z| <= 4), trilinear interpolation of a linear function is exact
        // but for f32 rounding.
        let mut worst = 0.0f64;
        let mut inside = 0;
        for k in 0..6 {
            for j in 0..11 {
                for i in 0..13 {
                    let [x, y, z] = r.world_position(i as f64, j as f64, k as f64);
                    if x.abs() <= 4.0 && y.abs() <= 4.5 && z.abs() <= 4.0 {
                        inside += 1;
                        worst = worst.max((f64::from(r.get(i, j, k)) - f(x, y, z)).abs());
                    }
                }
            }
        }
        assert!(inside > 300, "{inside}");
        assert!(worst < 1e-5, "{worst}");
        // The same size is the identity.
        let same = v.resampled([9, 7, 5]).unwrap();
        assert_eq!(same.as_slice(), v.as_slice());
    }
}
