//! The per-frame constants of the slice pass, computed on the CPU in f64
//! exactly as `fvr_core::renderer::Renderer::render_emission` computes
//! them (phases, term coefficients, depth cue, gradient smoothing, the
//! in-box row range of every column), then rounded to f32 for upload.

use bytemuck::{Pod, Zeroable};
use fvr_core::renderer::{Emission, FrameGrid, RenderError};
use fvr_core::View;
use glam::DVec3;
use num_complex::Complex;

use crate::spectrum::SpectrumInfo;

/// `Params` of `shaders/slice.wgsl` (a uniform, 64 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, Pod, Zeroable)]
pub(crate) struct Params {
    pub step: [f32; 3],
    pub mv: u32,
    pub dgrid: [f32; 3],
    pub ku: u32,
    pub offset: [i32; 3],
    pub half_v: i32,
    pub a0: f32,
    pub a1: f32,
    pub _pad: [u32; 2],
}

/// `Column` of `shaders/slice.wgsl` (32 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, Pod, Zeroable)]
pub(crate) struct Column {
    pub u0: [f32; 3],
    pub lo: i32,
    pub phase: [f32; 2],
    pub gauss: f32,
    pub hi: i32,
}

/// `Row` of `shaders/slice.wgsl` (16 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, Pod, Zeroable)]
pub(crate) struct Row {
    pub phase: [f32; 2],
    pub gauss: f32,
    pub _pad: f32,
}

/// `Coef` of `shaders/slice.wgsl`: the term's `constant + i G (per_k k + per_l l)` and `beta`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, Pod, Zeroable)]
pub(crate) struct Coef {
    pub constant: f32,
    pub per_k: f32,
    pub per_l: f32,
    pub beta: f32,
}

/// `Term` of `shaders/slice.wgsl` (a uniform per term, 16 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, Pod, Zeroable)]
pub(crate) struct TermUniform {
    pub index: u32,
    pub first: u32,
    pub _pad: [u32; 2],
}

/// One frame's slice constants, kept between frames (no allocation per frame).
#[derive(Debug, Clone)]
pub(crate) struct SliceFrame {
    pub params: Params,
    pub columns: Vec<Column>,
    pub rows: Vec<Row>,
    pub coefs: Vec<Coef>,
    /// Whether the depth cue is on (the derivative pipeline).
    pub depth: bool,
}

/// The signed range `[lo, hi]` of `l` for which `u0 + l step` stays in the
/// Nyquist box `|u_a| <= M_a / 2`, clipped to `[-half, half]` (as the CPU's).
pub(crate) fn inside_range(u0: [f64; 3], step: [f64; 3], half_grid: [f64; 3], half: i64) -> (i64, i64) {
    let mut lo = -half as f64;
    let mut hi = half as f64;
    for a in 0..3 {
        let lim = half_grid[a] * (1.0 + 1e-12);
        if step[a].abs() < 1e-300 {
            if u0[a].abs() > lim {
                return (1, 0);
            }
        } else {
            let t1 = (-lim - u0[a]) / step[a];
            let t2 = (lim - u0[a]) / step[a];
            lo = lo.max(t1.min(t2));
            hi = hi.min(t1.max(t2));
        }
    }
    (lo.ceil() as i64, hi.floor() as i64)
}

fn c32(c: Complex<f64>) -> [f32; 2] {
    [c.re as f32, c.im as f32]
}

impl SliceFrame {
    pub(crate) fn new(grid: &FrameGrid, terms: usize) -> Self {
        let ku = grid.mu / 2 + 1;
        Self {
            params: Params::default(),
            columns: vec![Column::default(); ku],
            rows: vec![Row::default(); grid.mv + 1],
            coefs: vec![Coef::default(); terms],
            depth: false,
        }
    }

    /// Fills the tables for `view` and `emission`, with the CPU renderer's checks.
    pub(crate) fn update(
        &mut self,
        info: &SpectrumInfo,
        grid: &FrameGrid,
        view: &View,
        emission: &Emission<'_>,
    ) -> Result<(), RenderError> {
        let nt = info.shape.terms;
        emission.validate(nt)?;
        let (weights, cue, smooth) = (emission.weights, emission.depth_cue, emission.gradient_smoothing);
        let img = grid.image;
        let (mu, mv) = (grid.mu, grid.mv);
        let ku = mu / 2 + 1;
        let p = img.pixel_size;
        let du = 1.0 / (mu as f64 * p);
        let dv = 1.0 / (mv as f64 * p);
        let (right, up, dir) = (view.right(), view.up(), view.direction());
        let tau = 2.0 * std::f64::consts::PI;

        let eps = info.center_shift;
        let s = info.spacing;
        let shift = DVec3::new(eps[0] * s[0], eps[1] * s[1], eps[2] * s[2]);
        let delta_u = if img.width.is_multiple_of(2) { 0.5 } else { 0.0 };
        let delta_v = if img.height.is_multiple_of(2) { 0.5 } else { 0.0 };
        let theta_u = delta_u / mu as f64 - du * right.dot(shift);
        let theta_v = delta_v / mv as f64 - dv * up.dot(shift);
        let half_v = (mv / 2) as i64;

        let depth = 2.0 * info.bounding_radius;
        let a0 = 1.0 - cue / 2.0 - cue * dir.dot(shift) / depth;
        let a1 = -cue / (tau * depth);
        let scale_ref = info.terms.iter().fold(0.0f64, |m, t| m.max(t.scale));
        for (t, (w, c)) in weights.iter().zip(self.coefs.iter_mut()).enumerate() {
            let r = info.terms[t].scale / scale_ref;
            let g = w.gradient * (tau * r);
            *c = Coef {
                constant: (w.constant * r) as f32,
                per_k: (g.dot(right) * du) as f32,
                per_l: (g.dot(up) * dv) as f32,
                beta: (cue * (w.gradient * r).dot(dir) / depth) as f32,
            };
        }
        let gauss = |f: f64| (-2.0 * std::f64::consts::PI.powi(2) * smooth * smooth * f * f).exp();

        let gr = info.shape.grid;
        let to_grid = [s[0] * gr[0] as f64, s[1] * gr[1] as f64, s[2] * gr[2] as f64];
        let half_grid = gr.map(|m| m as f64 / 2.0);
        let step_w = up * dv;
        let step = [step_w.x * to_grid[0], step_w.y * to_grid[1], step_w.z * to_grid[2]];
        for (k, col) in self.columns.iter_mut().enumerate().take(ku) {
            let wk = right * (k as f64 * du);
            let u0 = [wk.x * to_grid[0], wk.y * to_grid[1], wk.z * to_grid[2]];
            let (lo, hi) = inside_range(u0, step, half_grid, half_v);
            *col = Column {
                u0: u0.map(|v| v as f32),
                lo: lo as i32,
                phase: c32(Complex::from_polar(1.0, tau * k as f64 * theta_u)),
                gauss: gauss(k as f64 * du) as f32,
                hi: hi as i32,
            };
        }
        for (i, row) in self.rows.iter_mut().enumerate() {
            let l = i as i64 - half_v;
            *row = Row {
                phase: c32(Complex::from_polar(1.0, tau * l as f64 * theta_v)),
                gauss: gauss(l as f64 * dv) as f32,
                _pad: 0.0,
            };
        }
        let off = info.shape.offset;
        self.params = Params {
            step: step.map(|v| v as f32),
            mv: mv as u32,
            dgrid: [
                (dir.x * to_grid[0]) as f32,
                (dir.y * to_grid[1]) as f32,
                (dir.z * to_grid[2]) as f32,
            ],
            ku: ku as u32,
            offset: off.map(|v| v as i32),
            half_v: half_v as i32,
            a0: a0 as f32,
            a1: a1 as f32,
            _pad: [0; 2],
        };
        self.depth = cue > 0.0;
        Ok(())
    }
}
