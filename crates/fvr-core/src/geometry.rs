//! The geometry contract shared by every renderer (FVR and the ray caster).
//!
//! * The volume is centred at the origin in world units (see [`crate::Volume`]).
//! * [`View::direction`] is the unit direction rays travel; the image basis is
//!   `right = normalize(view x up)`, `up' = right x view`.
//! * Pixel `(column c, row r)` of a `W x H` image with pixel size `P` has its
//!   centre at `(c - (W-1)/2) P right + ((H-1)/2 - r) P up'`; row 0 is the top.
//! * A pixel's value is the line integral of the volume along the ray through
//!   its centre, in world length units.

use glam::DVec3;
use thiserror::Error;

/// Errors in view or image geometry.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum GeometryError {
    /// The view direction is zero or not finite.
    #[error("view direction {0:?} must be a non-zero finite vector")]
    BadDirection([f64; 3]),
    /// The up vector is zero, not finite, or parallel to the view direction.
    #[error("up vector {up:?} must be non-zero and not parallel to the view direction {view:?}")]
    BadUp {
        /// The up vector given.
        up: [f64; 3],
        /// The view direction given.
        view: [f64; 3],
    },
    /// Image width or height is zero or too large.
    #[error("image size {0}x{1} is invalid: each side must be between 1 and {MAX_IMAGE_SIDE}")]
    BadImageSize(usize, usize),
    /// Pixel size is not a positive finite number.
    #[error("pixel size {0} must be positive and finite")]
    BadPixelSize(f64),
}

/// Largest image side accepted (the inverse FFT and the buffers scale with it).
pub const MAX_IMAGE_SIDE: usize = 16384;

/// A parallel-projection view: the ray direction and an up hint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    direction: DVec3,
    up: DVec3,
    right: DVec3,
}

impl View {
    /// A view along `direction` (rays travel this way) with `up` as the hint
    /// for the image's vertical axis.
    pub fn new(direction: DVec3, up: DVec3) -> Result<Self, GeometryError> {
        let len = direction.length();
        if !(len.is_finite() && len > 0.0) {
            return Err(GeometryError::BadDirection(direction.to_array()));
        }
        let d = direction / len;
        let bad_up = || GeometryError::BadUp {
            up: up.to_array(),
            view: direction.to_array(),
        };
        let ulen = up.length();
        if !(ulen.is_finite() && ulen > 0.0) {
            return Err(bad_up());
        }
        let r = d.cross(up / ulen);
        let rl = r.length();
        if rl < 1e-9 {
            return Err(bad_up());
        }
        let right = r / rl;
        let up = right.cross(d);
        Ok(Self {
            direction: d,
            up,
            right,
        })
    }

    /// A view along `direction` with a default up hint: +z, or +y when the
    /// direction is (nearly) parallel to z.
    pub fn looking(direction: DVec3) -> Result<Self, GeometryError> {
        let len = direction.length();
        if !(len.is_finite() && len > 0.0) {
            return Err(GeometryError::BadDirection(direction.to_array()));
        }
        let d = direction / len;
        let up = if d.z.abs() > 0.99 { DVec3::Y } else { DVec3::Z };
        Self::new(d, up)
    }

    /// Unit direction rays travel.
    pub fn direction(&self) -> DVec3 {
        self.direction
    }
    /// Unit image-right axis.
    pub fn right(&self) -> DVec3 {
        self.right
    }
    /// Unit image-up axis (orthogonal to `right` and the direction).
    pub fn up(&self) -> DVec3 {
        self.up
    }
}

/// The image raster: size and pixel size in world units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImageGeometry {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Pixel size in world units (the same in both directions).
    pub pixel_size: f64,
}

impl ImageGeometry {
    /// Checks and builds an image geometry.
    pub fn new(width: usize, height: usize, pixel_size: f64) -> Result<Self, GeometryError> {
        if width == 0 || height == 0 || width > MAX_IMAGE_SIDE || height > MAX_IMAGE_SIDE {
            return Err(GeometryError::BadImageSize(width, height));
        }
        if !(pixel_size.is_finite() && pixel_size > 0.0) {
            return Err(GeometryError::BadPixelSize(pixel_size));
        }
        Ok(Self {
            width,
            height,
            pixel_size,
        })
    }

    /// The pixel size at which a circle of `radius` fits the smaller image side.
    pub fn covering(width: usize, height: usize, radius: f64) -> Result<Self, GeometryError> {
        let side = width.min(height).max(1) as f64;
        Self::new(width, height, 2.0 * radius / side)
    }

    /// Offset of pixel `(c, r)`'s centre along (`right`, `up'`) in world units.
    pub fn pixel_offset(&self, c: f64, r: f64) -> (f64, f64) {
        (
            (c - (self.width as f64 - 1.0) / 2.0) * self.pixel_size,
            ((self.height as f64 - 1.0) / 2.0 - r) * self.pixel_size,
        )
    }

    /// World position of pixel `(c, r)`'s centre on the plane through the origin.
    pub fn pixel_center(&self, view: &View, c: usize, r: usize) -> DVec3 {
        let (a, b) = self.pixel_offset(c as f64, r as f64);
        a * view.right() + b * view.up()
    }

    /// Number of pixels.
    pub fn len(&self) -> usize {
        self.width * self.height
    }

    /// Always false (an image has at least one pixel).
    pub fn is_empty(&self) -> bool {
        false
    }
}

/// Length of the chord of the ray `origin + t dir` through the axis-aligned
/// box `[-h, h]` (a slab intersection), 0 when it misses.
pub fn box_chord(origin: DVec3, dir: DVec3, h: [f64; 3]) -> f64 {
    let (t0, t1) = box_interval(origin, dir, h);
    (t1 - t0).max(0.0) * dir.length()
}

/// The parameter interval `[t0, t1]` where `origin + t dir` is inside the box
/// `[-h, h]`; empty (`t1 <= t0`) when it misses.
pub fn box_interval(origin: DVec3, dir: DVec3, h: [f64; 3]) -> (f64, f64) {
    let o = origin.to_array();
    let d = dir.to_array();
    let mut t0 = f64::NEG_INFINITY;
    let mut t1 = f64::INFINITY;
    for a in 0..3 {
        if d[a].abs() < 1e-300 {
            if o[a].abs() > h[a] {
                return (0.0, 0.0);
            }
        } else {
            let ta = (-h[a] - o[a]) / d[a];
            let tb = (h[a] - o[a]) / d[a];
            t0 = t0.max(ta.min(tb));
            t1 = t1.min(ta.max(tb));
        }
    }
    (t0, t1)
}
