// Slice pass of the GPU frame (fvr-gpu): resamples the term spectra on the
// view's slice plane and adds their weighted, phased contributions to the
// complex slice buffer out[k * mv + l].
//
// It mirrors fvr_core::renderer::slice_block: bin (k, l) of the half plane
// k in [0, mu/2], l the FFT index of the signed row ls in [-mv/2, mv/2), is
// the grid point u = u0[k] + ls * step; inside the volume's Nyquist box
// (the per-column range [lo, hi], solved on the CPU in f64) it is the
// term's interpolant there, conjugated through Hermitian symmetry where
// u.x < 0; the term enters as (c + i G (per_k k + per_l ls)) X with X the
// interpolant (or, with the depth cue, a0 I + i a1 J with J its derivative
// along the view, plus G beta I), times the row and column phases; the image
// Nyquist row ls = -mv/2 takes the mean of both sides. One dispatch per
// texture: the first writes the slice, the others add to it.
//
// Two entry points, one per texture layout (fvr_gpu::SpectrumFormat); they
// share everything but the gather, and each binds only what it uses:
//
// * slice_term (Complex32): one rg32float texture per term, read with
//   textureLoad over the kernel's W^3 stencil. Tap weights: the CPU's
//   KernelTable polynomials in z = 2x - 1, x the stencil's fractional
//   position in (0, 1], re-expanded as Chebyshev series (stable in f32) and
//   evaluated by Clenshaw's recurrence: cheb[d * W + t] is the coefficient
//   of T_d for tap t (d = 0..DEG), and cheb[(DEG + 1) * W + d * W + t]
//   (d = 0..DEG-1) that of the tap's derivative with respect to u.
// * slice_pair (PackedHalf, trilinear kernel only): terms term.index and
//   term.index + 1 (when term.count is 2) in one rgba16float texture (re, im,
//   re, im), read with the sampler's hardware trilinear filter: grid point u
//   is texel coordinate u + offset, whose stencil the halo covers. The depth
//   cue's derivative is exact for the trilinear interpolant: per axis, the
//   difference of two filtered samples on the faces of u's cell (six in all;
//   the value is the mix of the two x faces with an f32 weight).

struct Params {
    // Grid step per slice row: up' dv (s_a M_a).
    step: vec3<f32>,
    mv: u32,
    // The view direction in grid units (depth cue).
    dgrid: vec3<f32>,
    ku: u32,
    // Texel of signed grid index 0 per axis (the halo offset).
    offset: vec3<i32>,
    half_v: i32,
    // Depth cue: a0 I + i a1 J.
    a0: f32,
    a1: f32,
    _pad0: u32,
    _pad1: u32,
}

struct Column {
    // Grid coordinates of bin (k, 0).
    u0: vec3<f32>,
    // In-box rows lo..=hi (signed).
    lo: i32,
    phase: vec2<f32>,
    gauss: f32,
    hi: i32,
}

struct Row {
    phase: vec2<f32>,
    gauss: f32,
    _pad: f32,
}

struct Coef {
    constant: f32,
    per_k: f32,
    per_l: f32,
    beta: f32,
}

struct Term {
    // The (first) term of this dispatch's texture.
    index: u32,
    // Nonzero: write the slice; zero: add to it.
    first: u32,
    // Terms in the texture: 1, or 1 or 2 in a packed one.
    count: u32,
    _pad: u32,
}

// Kernel taps per axis, polynomial degree of the tap weights, depth cue on.
override W: u32 = 4u;
override DEG: u32 = 3u;
override DEPTH: bool = false;

const MAX_W: u32 = 16u;

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> columns: array<Column>;
@group(0) @binding(2) var<storage, read> rows: array<Row>;
@group(0) @binding(3) var<storage, read> coefs: array<Coef>;
@group(0) @binding(4) var<storage, read> cheb: array<f32>;
@group(0) @binding(5) var<storage, read_write> out: array<vec2<f32>>;

// rg32float (slice_term) or rgba16float (slice_pair).
@group(1) @binding(0) var spectrum: texture_3d<f32>;
@group(1) @binding(1) var<uniform> term: Term;
// Linear min/mag filter, clamp to edge (slice_pair only).
@group(1) @binding(2) var trilinear: sampler;

struct Taps {
    q0: i32,
    w: array<f32, MAX_W>,
    d: array<f32, MAX_W>,
}

// sum_{d < n} cheb[base + d W + t] T_d(z), by Clenshaw's recurrence.
fn clenshaw(base: u32, n: u32, t: u32, z: f32) -> f32 {
    var b1 = 0.0;
    var b2 = 0.0;
    for (var d = i32(n) - 1; d >= 1; d -= 1) {
        let b0 = 2.0 * z * b1 - b2 + cheb[base + u32(d) * W + t];
        b2 = b1;
        b1 = b0;
    }
    return z * b1 - b2 + cheb[base + t];
}

// First tap and the W weights (and, when `deriv`, their u-derivatives) at
// grid coordinate u, as KernelTable::weights(_and_derivatives).
fn taps(u: f32, deriv: bool) -> Taps {
    var r: Taps;
    let half = f32(W) * 0.5;
    let q0 = ceil(u - half);
    let x = u - q0 - (half - 1.0);
    let z = 2.0 * x - 1.0;
    r.q0 = i32(q0);
    for (var t = 0u; t < W; t += 1u) {
        r.w[t] = clenshaw(0u, DEG + 1u, t, z);
        if deriv {
            r.d[t] = clenshaw((DEG + 1u) * W, DEG, t, z);
        }
    }
    return r;
}

fn cmul(a: vec2<f32>, b: vec2<f32>) -> vec2<f32> {
    return vec2<f32>(a.x * b.x - a.y * b.y, a.x * b.y + a.y * b.x);
}

// i a
fn times_i(a: vec2<f32>) -> vec2<f32> {
    return vec2<f32>(-a.y, a.x);
}

// The term's interpolant at grid point u (Hermitian half: u.x < 0 reads -u, conjugated).
fn gather(u_in: vec3<f32>) -> vec2<f32> {
    let conj = u_in.x < 0.0;
    let u = select(u_in, -u_in, conj);
    let tx = taps(u.x, false);
    let ty = taps(u.y, false);
    let tz = taps(u.z, false);
    let base = vec3<i32>(tx.q0, ty.q0, tz.q0) + params.offset;
    var acc = vec2<f32>(0.0);
    for (var c = 0u; c < W; c += 1u) {
        for (var b = 0u; b < W; b += 1u) {
            var line = vec2<f32>(0.0);
            for (var a = 0u; a < W; a += 1u) {
                let v = textureLoad(spectrum, base + vec3<i32>(i32(a), i32(b), i32(c)), 0).xy;
                line += v * tx.w[a];
            }
            acc += line * (tz.w[c] * ty.w[b]);
        }
    }
    return select(acc, vec2<f32>(acc.x, -acc.y), conj);
}

struct Gathered {
    value: vec2<f32>,
    deriv: vec2<f32>,
}

// The interpolant and its derivative along params.dgrid, on one stencil
// (as fvr_core::slice::gather_with_derivative): F(u) = conj F(-u), so the
// derivative at u is -conj of the derivative at -u.
fn gather_with_derivative(u_in: vec3<f32>) -> Gathered {
    let conj = u_in.x < 0.0;
    let u = select(u_in, -u_in, conj);
    let g = params.dgrid;
    let tx = taps(u.x, true);
    let ty = taps(u.y, true);
    let tz = taps(u.z, true);
    let base = vec3<i32>(tx.q0, ty.q0, tz.q0) + params.offset;
    var acc = vec2<f32>(0.0);
    var dacc = vec2<f32>(0.0);
    for (var c = 0u; c < W; c += 1u) {
        for (var b = 0u; b < W; b += 1u) {
            var r0 = vec2<f32>(0.0);
            var r1 = vec2<f32>(0.0);
            for (var a = 0u; a < W; a += 1u) {
                let v = textureLoad(spectrum, base + vec3<i32>(i32(a), i32(b), i32(c)), 0).xy;
                r0 += v * tx.w[a];
                r1 += v * (tx.d[a] * g.x);
            }
            let wv = tz.w[c] * ty.w[b];
            let w1 = g.y * tz.w[c] * ty.d[b] + g.z * tz.d[c] * ty.w[b];
            acc += r0 * wv;
            dacc += r1 * wv + r0 * w1;
        }
    }
    var r: Gathered;
    if conj {
        r.value = vec2<f32>(acc.x, -acc.y);
        r.deriv = vec2<f32>(-dacc.x, dacc.y);
    } else {
        r.value = acc;
        r.deriv = dacc;
    }
    return r;
}

// The weighted contribution of a term with coefficient c at signed row ls
// of column k, before the phases, from its interpolant a and derivative da
// along the view (da unused without the depth cue); gs: the smoothing.
fn combine(c: Coef, k: u32, ls: i32, gs: f32, a: vec2<f32>, da: vec2<f32>) -> vec2<f32> {
    let lin = c.per_k * f32(k) + c.per_l * f32(ls);
    if DEPTH {
        let b = vec2<f32>(params.a0 * a.x - params.a1 * da.y, params.a0 * a.y + params.a1 * da.x);
        return b * c.constant + (times_i(b * lin) + a * c.beta) * gs;
    }
    return a * c.constant + times_i(a * lin) * gs;
}

// The term's weighted contribution at signed row ls of column k, with the row phase.
fn sample(col: Column, k: u32, ls: i32) -> vec2<f32> {
    let row = rows[u32(ls + params.half_v)];
    let u = col.u0 + f32(ls) * params.step;
    let gs = col.gauss * row.gauss;
    var v: vec2<f32>;
    if DEPTH {
        let g = gather_with_derivative(u);
        v = combine(coefs[term.index], k, ls, gs, g.value, g.deriv);
    } else {
        v = combine(coefs[term.index], k, ls, gs, gather(u), vec2<f32>(0.0));
    }
    return cmul(v, row.phase);
}

// The packed texture, filtered at texel coordinate p (texel i's centre at
// p = i): both terms' trilinear interpolants (re, im, re, im).
fn filtered(p: vec3<f32>) -> vec4<f32> {
    let size = vec3<f32>(textureDimensions(spectrum));
    return textureSampleLevel(spectrum, trilinear, (p + 0.5) / size, 0.0);
}

// Both terms' interpolants at grid point u (Hermitian half as in gather).
fn gather_pair(u_in: vec3<f32>) -> vec4<f32> {
    let conj = u_in.x < 0.0;
    let u = select(u_in, -u_in, conj);
    let v = filtered(u + vec3<f32>(params.offset));
    return select(v, v * vec4<f32>(1.0, -1.0, 1.0, -1.0), conj);
}

struct GatheredPair {
    value: vec4<f32>,
    deriv: vec4<f32>,
}

// Both terms' interpolants and their derivatives along params.dgrid. The
// trilinear interpolant's derivative along x is the difference of its values
// on the x faces of u's cell (each bilinear in y, z: one filtered sample at
// the face's texel centre), and likewise along y and z; the cell is the
// CPU's (first tap ceil(p) - 1, fraction in (0, 1]), so on a cell boundary
// (an axis view's u.z = 0) the one-sided derivative is the CPU's too.
fn gather_pair_with_derivative(u_in: vec3<f32>) -> GatheredPair {
    let conj = u_in.x < 0.0;
    let u = select(u_in, -u_in, conj);
    let g = params.dgrid;
    let p = u + vec3<f32>(params.offset);
    let q = ceil(p) - 1.0;
    let x0 = filtered(vec3<f32>(q.x, p.y, p.z));
    let x1 = filtered(vec3<f32>(q.x + 1.0, p.y, p.z));
    let y0 = filtered(vec3<f32>(p.x, q.y, p.z));
    let y1 = filtered(vec3<f32>(p.x, q.y + 1.0, p.z));
    let z0 = filtered(vec3<f32>(p.x, p.y, q.z));
    let z1 = filtered(vec3<f32>(p.x, p.y, q.z + 1.0));
    var r: GatheredPair;
    r.value = mix(x0, x1, p.x - q.x);
    r.deriv = (x1 - x0) * g.x + (y1 - y0) * g.y + (z1 - z0) * g.z;
    if conj {
        r.value *= vec4<f32>(1.0, -1.0, 1.0, -1.0);
        r.deriv *= vec4<f32>(-1.0, 1.0, -1.0, 1.0);
    }
    return r;
}

// Both terms' weighted contributions at signed row ls of column k, with the row phase.
fn sample_pair(col: Column, k: u32, ls: i32) -> vec2<f32> {
    let row = rows[u32(ls + params.half_v)];
    let u = col.u0 + f32(ls) * params.step;
    let gs = col.gauss * row.gauss;
    var a: vec4<f32>;
    var da = vec4<f32>(0.0);
    if DEPTH {
        let g = gather_pair_with_derivative(u);
        a = g.value;
        da = g.deriv;
    } else {
        a = gather_pair(u);
    }
    var v = combine(coefs[term.index], k, ls, gs, a.xy, da.xy);
    if term.count > 1u {
        v += combine(coefs[term.index + 1u], k, ls, gs, a.zw, da.zw);
    }
    return cmul(v, row.phase);
}

// Bin (k, l) of the invocation, its signed row, and whether it is in the slice.
struct Bin {
    k: u32,
    l: u32,
    ls: i32,
    inside: bool,
}

fn locate(gid: vec3<u32>) -> Bin {
    var b: Bin;
    b.l = gid.x;
    b.k = gid.y;
    b.inside = b.l < params.mv && b.k < params.ku;
    b.ls = i32(b.l);
    if b.ls >= params.half_v {
        b.ls -= i32(params.mv);
    }
    return b;
}

fn in_box(col: Column, ls: i32) -> bool {
    return ls >= col.lo && ls <= col.hi;
}

// Applies the column phase and writes (first dispatch) or adds v.
fn store(b: Bin, col: Column, v: vec2<f32>) {
    let w = cmul(v, col.phase);
    let idx = b.k * params.mv + b.l;
    if term.first != 0u {
        out[idx] = w;
    } else {
        out[idx] += w;
    }
}

// The two entry points differ only in sample / sample_pair (WGSL has no
// function parameters of function type, and a shared body calling both
// would make each entry point use the other's bindings).

@compute @workgroup_size(8, 8, 1)
fn slice_term(@builtin(global_invocation_id) gid: vec3<u32>) {
    let b = locate(gid);
    if !b.inside {
        return;
    }
    let col = columns[b.k];
    var v = vec2<f32>(0.0);
    if in_box(col, b.ls) {
        v = sample(col, b.k, b.ls);
    }
    if b.ls == -params.half_v {
        // Image Nyquist row: the mean of both sides.
        var vp = vec2<f32>(0.0);
        if in_box(col, params.half_v) {
            vp = sample(col, b.k, params.half_v);
        }
        v = (v + vp) * 0.5;
    }
    store(b, col, v);
}

@compute @workgroup_size(8, 8, 1)
fn slice_pair(@builtin(global_invocation_id) gid: vec3<u32>) {
    let b = locate(gid);
    if !b.inside {
        return;
    }
    let col = columns[b.k];
    var v = vec2<f32>(0.0);
    if in_box(col, b.ls) {
        v = sample_pair(col, b.k, b.ls);
    }
    if b.ls == -params.half_v {
        // Image Nyquist row: the mean of both sides.
        var vp = vec2<f32>(0.0);
        if in_box(col, params.half_v) {
            vp = sample_pair(col, b.k, params.half_v);
        }
        v = (v + vp) * 0.5;
    }
    store(b, col, v);
}
