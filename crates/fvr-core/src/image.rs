//! A rendered projection: `f32` values, row 0 on top, x fastest.

/// A projection image: `width * height` values in world length units times
/// the volume's value unit, row-major with row 0 the top row.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    width: usize,
    height: usize,
    data: Vec<f32>,
}

impl Image {
    /// A zero image.
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            data: vec![0.0; width * height],
        }
    }

    /// Wraps row-major values.
    ///
    /// # Panics
    /// If `data.len() != width * height`.
    pub fn from_vec(width: usize, height: usize, data: Vec<f32>) -> Self {
        assert_eq!(data.len(), width * height, "image data length must be width * height");
        Self { width, height, data }
    }

    /// Columns.
    pub fn width(&self) -> usize {
        self.width
    }
    /// Rows.
    pub fn height(&self) -> usize {
        self.height
    }
    /// Row-major values, row 0 on top.
    pub fn data(&self) -> &[f32] {
        &self.data
    }
    /// Mutable row-major values.
    pub fn data_mut(&mut self) -> &mut [f32] {
        &mut self.data
    }
    /// Value at column `c`, row `r`.
    ///
    /// # Panics
    /// If out of range.
    pub fn get(&self, c: usize, r: usize) -> f32 {
        self.data[r * self.width + c]
    }
    /// Smallest and largest finite value.
    pub fn value_range(&self) -> (f32, f32) {
        self.data
            .iter()
            .filter(|v| v.is_finite())
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| {
                (lo.min(v), hi.max(v))
            })
    }
}

/// Relative RMSE of `a` against the reference `b`: `||a - b||_2 / ||b||_2`,
/// accumulated in f64.
///
/// # Panics
/// If the lengths differ.
pub fn relative_rmse(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len(), "relative_rmse needs equal lengths");
    let mut num = 0.0f64;
    let mut den = 0.0f64;
    for (&x, &y) in a.iter().zip(b) {
        let d = x as f64 - y as f64;
        num += d * d;
        den += (y as f64) * (y as f64);
    }
    if den == 0.0 {
        num.sqrt()
    } else {
        (num / den).sqrt()
    }
}

/// Largest absolute difference divided by the largest absolute reference value.
///
/// # Panics
/// If the lengths differ.
pub fn relative_max_error(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len(), "relative_max_error needs equal lengths");
    let mut m = 0.0f64;
    let mut r = 0.0f64;
    for (&x, &y) in a.iter().zip(b) {
        m = m.max((x as f64 - y as f64).abs());
        r = r.max((y as f64).abs());
    }
    if r == 0.0 {
        m
    } else {
        m / r
    }
}
