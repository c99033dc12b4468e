//! The per-frame tables of the slice pass: the CPU renderer's own
//! `fvr_core::renderer::SliceConstants` (phases, term coefficients, depth
//! cue, gradient smoothing, the in-box row range of every column), computed
//! in f64 and rounded to f32 for upload, so both paths slice the same frame.

use bytemuck::{Pod, Zeroable};
use fvr_core::renderer::{Emission, FrameGrid, RenderError, SliceConstants};
use fvr_core::View;
use num_complex::Complex;

use crate::spectrum::SpectrumInfo;

/// `Params` of `shaders/slice.wgsl` (a uniform, 80 bytes).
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
    /// `2 / M_a`: grid coordinates in units of the Nyquist frequency (the window's volume factor).
    pub inv_half: [f32; 3],
    /// `fvr_core::window::PASS`.
    pub pass: f32,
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

/// `Group` of `shaders/slice.wgsl` (a uniform per dispatch, 16 bytes): the
/// term in the first channels of the group's first texture, and whether
/// this dispatch writes the slice rather than adds to it (the first does).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, Pod, Zeroable)]
pub(crate) struct GroupUniform {
    pub first: u32,
    pub write: u32,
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

fn c32(c: Complex<f64>) -> [f32; 2] {
    [c.re as f32, c.im as f32]
}

impl SliceFrame {
    /// Tables for `grid` with `slots` term coefficients: the term count, or
    /// for packed textures the channel pairs (an odd last term's partner
    /// keeps a zero coefficient, so the shader needs no count).
    pub(crate) fn new(grid: &FrameGrid, slots: usize) -> Self {
        let ku = grid.mu / 2 + 1;
        Self {
            params: Params::default(),
            columns: vec![Column::default(); ku],
            rows: vec![Row::default(); grid.mv + 1],
            coefs: vec![Coef::default(); slots],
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
        let weights = emission.weights;
        let facts = info.facts();
        let sc = SliceConstants::new(&facts, grid, view, emission);
        let (mv, ku, half_v) = (grid.mv, grid.mu / 2 + 1, sc.half_v);
        for (t, (w, c)) in weights.iter().zip(self.coefs.iter_mut()).enumerate() {
            // The texture holds the term times storage_scales[t] (a power of
            // two, f16 range): every part of the coefficient is linear in
            // the term's scale, so dividing that scale by it undoes it exactly.
            let tc = sc.term_coef(w, info.terms[t].scale / info.storage_scales[t]);
            *c = Coef {
                constant: tc.constant as f32,
                per_k: tc.per_k as f32,
                per_l: tc.per_l as f32,
                beta: tc.beta as f32,
            };
        }
        for (k, col) in self.columns.iter_mut().enumerate().take(ku) {
            let (u0, lo, hi) = sc.column(k);
            *col = Column {
                u0: u0.map(|v| v as f32),
                lo: lo as i32,
                phase: c32(sc.phase_u(k)),
                gauss: sc.gauss_u(k) as f32,
                hi: hi as i32,
            };
        }
        for (i, row) in self.rows.iter_mut().enumerate() {
            let l = i as i64 - half_v;
            *row = Row {
                phase: c32(sc.phase_v(l)),
                gauss: sc.gauss_v(l) as f32,
                _pad: 0.0,
            };
        }
        let (step, dgrid) = (sc.step, sc.dgrid);
        let off = info.shape.offset;
        self.params = Params {
            step: step.map(|v| v as f32),
            mv: mv as u32,
            dgrid: dgrid.map(|v| v as f32),
            ku: ku as u32,
            offset: off.map(|v| v as i32),
            half_v: half_v as i32,
            a0: sc.a0 as f32,
            a1: sc.a1 as f32,
            _pad: [0; 2],
            inv_half: sc.inv_half.map(|v| v as f32),
            pass: fvr_core::window::PASS as f32,
        };
        self.depth = sc.depth_cue;
        Ok(())
    }
}
