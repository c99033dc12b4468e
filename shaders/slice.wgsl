// Slice pass of the GPU frame (fvr-gpu): resamples the term spectra on the
// view's slice plane and adds their weighted, phased contributions to the
// complex slice buffer out[k * mv + l].
//
// It mirrors fvr_core::renderer::slice_block: bin (k, l) of the half plane
// k in [0, mu/2], l the FFT index of the signed row ls in [-mv/2, mv/2), is
// the grid point u = u0[k] + ls * step; inside the volume's Nyquist box
// (the per-column range [lo, hi], solved on the CPU in f64) it is the
// terms' interpolants there, conjugated through Hermitian symmetry where
// u.x < 0; each term enters as (c + i G (per_k k + per_l ls)) X with X its
// interpolant (or, with the depth cue, a0 I + i a1 J with J its derivative
// along the view, plus G beta I), the sum times the row and column phases;
// the image Nyquist row ls = -mv/2 takes the mean of both sides.
//
// Structure: the term textures are bound in groups of up to eight (group
// 1, tex0..tex7), one dispatch per group; the first dispatch writes the
// slice, the others add to it. Per bin and sample point the stencil (first
// texel, tap weights and, with the depth cue, their derivatives) is
// computed once, as the CPU's gather does, and every texture of the group
// is gathered on it, so the weights and the read-modify-write of the bin
// are paid once per group rather than once per term. WGSL indexes textures
// only through binding arrays (not core), so the group's textures are
// function parameters: slice_terms / slice_pairs take eight, gather the
// first NT (an override: the group's texture count) in an `if NT > i`
// chain, and the entry points pass the bound ones. An entry point uses only
// the textures it passes, so slice_terms_4 (2, 1) binds four (two, one):
// smaller groups for devices whose max_sampled_textures_per_shader_stage is
// below eight.
//
// Two gathers, one per texture layout (fvr_gpu::SpectrumFormat); they share
// everything else, and each entry point binds only what it uses:
//
// * slice_terms_* (Complex32): one rg32float texture per term, read with
//   textureLoad over the kernel's W^3 stencil. Tap weights: the CPU's
//   KernelTable polynomials in z = 2x - 1, x the stencil's fractional
//   position in (0, 1], re-expanded as Chebyshev series (stable in f32) and
//   evaluated by Clenshaw's recurrence: cheb[d * W + t] is the coefficient
//   of T_d for tap t (d = 0..DEG), and cheb[(DEG + 1) * W + d * W + t]
//   (d = 0..DEG-1) that of the tap's derivative with respect to u. Texture
//   i of the group holds term group.first + i.
// * slice_pairs_* (PackedHalf, trilinear kernel only): terms 2i and 2i + 1
//   (from group.first) in texture i, rgba16float (re, im, re, im; an odd
//   last term is paired with zeros, and its coefficient slot is zero), read
//   with the sampler's hardware trilinear filter: grid point u is texel
//   coordinate u + offset, whose stencil the halo covers. The depth cue's
//   derivative is exact for the trilinear interpolant: per axis, the
//   difference of two filtered samples on the faces of u's cell (six in
//   all; the value is the mix of the two x faces with an f32 weight).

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
    // 2 / M_a: grid coordinates in units of the volume's Nyquist frequency.
    inv_half: vec3<f32>,
    // The band-edge window is 1 below this (fvr_core::window::PASS).
    pass_band: f32,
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

struct Group {
    // The term in the first channels of the group's first texture.
    first: u32,
    // Nonzero: write the slice; zero: add to it.
    write: u32,
    _pad0: u32,
    _pad1: u32,
}

// Kernel taps per axis, polynomial degree of the tap weights, depth cue on,
// textures in this dispatch's group (1 to the entry point's count).
override W: u32 = 4u;
override DEG: u32 = 3u;
override DEPTH: bool = false;
override NT: u32 = 1u;
// The band-edge taper (fvr_core::window): its centre X_C and 1 / (sqrt(2) SIGMA).
override X_C: f32 = 0.85;
override TAPER_K: f32 = 28.284271;
// The workgroup shape along l and k (fvr_gpu::SliceWorkgroup): one bin per
// invocation, no workgroup memory, so any shape gives the same slice.
override WG_L: u32 = 8u;
override WG_K: u32 = 8u;

const MAX_W: u32 = 16u;

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> columns: array<Column>;
@group(0) @binding(2) var<storage, read> rows: array<Row>;
@group(0) @binding(3) var<storage, read> coefs: array<Coef>;
@group(0) @binding(4) var<storage, read> cheb: array<f32>;
@group(0) @binding(5) var<storage, read_write> out: array<vec2<f32>>;

@group(1) @binding(0) var<uniform> group: Group;
// Linear min/mag filter, clamp to edge (slice_pairs_* only).
@group(1) @binding(1) var trilinear: sampler;
// The group's textures: rg32float (slice_terms_*) or rgba16float (slice_pairs_*).
@group(1) @binding(2) var tex0: texture_3d<f32>;
@group(1) @binding(3) var tex1: texture_3d<f32>;
@group(1) @binding(4) var tex2: texture_3d<f32>;
@group(1) @binding(5) var tex3: texture_3d<f32>;
@group(1) @binding(6) var tex4: texture_3d<f32>;
@group(1) @binding(7) var tex5: texture_3d<f32>;
@group(1) @binding(8) var tex6: texture_3d<f32>;
@group(1) @binding(9) var tex7: texture_3d<f32>;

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

// Where a sample lies: column k, signed row ls, the smoothing gs there.
struct Point {
    k: u32,
    ls: i32,
    gs: f32,
}

// The weighted contribution of a term with coefficient c at p, before the
// phases, from its interpolant a and derivative da along the view (da
// unused without the depth cue).
fn combine(c: Coef, p: Point, a: vec2<f32>, da: vec2<f32>) -> vec2<f32> {
    let lin = c.per_k * f32(p.k) + c.per_l * f32(p.ls);
    if DEPTH {
        let b = vec2<f32>(params.a0 * a.x - params.a1 * da.y, params.a0 * a.y + params.a1 * da.x);
        return b * c.constant + (times_i(b * lin) + a * c.beta) * p.gs;
    }
    return a * c.constant + times_i(a * lin) * p.gs;
}

// ---- Complex32: the kernel's stencil, texel by texel ----

// The stencil at grid point u, shared by every texture of the group: the
// Hermitian half (u.x < 0 reads -u, conjugated), the first texel, and the
// tap weights per axis (with their derivatives for the depth cue).
struct Stencil {
    conj: bool,
    base: vec3<i32>,
    x: Taps,
    y: Taps,
    z: Taps,
}

fn stencil(u_in: vec3<f32>) -> Stencil {
    var s: Stencil;
    s.conj = u_in.x < 0.0;
    let u = select(u_in, -u_in, s.conj);
    s.x = taps(u.x, DEPTH);
    s.y = taps(u.y, DEPTH);
    s.z = taps(u.z, DEPTH);
    s.base = vec3<i32>(s.x.q0, s.y.q0, s.z.q0) + params.offset;
    return s;
}

struct Gathered {
    value: vec2<f32>,
    deriv: vec2<f32>,
}

// One term's interpolant on the stencil and, with the depth cue, its
// derivative along params.dgrid on the same texels (as
// fvr_core::slice::gather_with_derivative: F(u) = conj F(-u), so the
// derivative at u is -conj of the derivative at -u).
fn gather(tex: texture_3d<f32>, s: ptr<function, Stencil>) -> Gathered {
    let g = params.dgrid;
    var acc = vec2<f32>(0.0);
    var dacc = vec2<f32>(0.0);
    for (var c = 0u; c < W; c += 1u) {
        for (var b = 0u; b < W; b += 1u) {
            var r0 = vec2<f32>(0.0);
            var r1 = vec2<f32>(0.0);
            for (var a = 0u; a < W; a += 1u) {
                let v = textureLoad(tex, (*s).base + vec3<i32>(i32(a), i32(b), i32(c)), 0).xy;
                r0 += v * (*s).x.w[a];
                if DEPTH {
                    r1 += v * ((*s).x.d[a] * g.x);
                }
            }
            let wv = (*s).z.w[c] * (*s).y.w[b];
            acc += r0 * wv;
            if DEPTH {
                let w1 = g.y * (*s).z.w[c] * (*s).y.d[b] + g.z * (*s).z.d[c] * (*s).y.w[b];
                dacc += r1 * wv + r0 * w1;
            }
        }
    }
    var r: Gathered;
    if (*s).conj {
        r.value = vec2<f32>(acc.x, -acc.y);
        r.deriv = vec2<f32>(-dacc.x, dacc.y);
    } else {
        r.value = acc;
        r.deriv = dacc;
    }
    return r;
}

// The contribution of texture i of the group (term group.first + i).
fn term(i: u32, p: Point, g: Gathered) -> vec2<f32> {
    return combine(coefs[group.first + i], p, g.value, g.deriv);
}

// ---- PackedHalf: two terms per texture, the hardware trilinear filter ----

// The packed texture, filtered at texel coordinate p (texel i's centre at
// p = i): both terms' trilinear interpolants (re, im, re, im).
fn filtered(tex: texture_3d<f32>, p: vec3<f32>) -> vec4<f32> {
    let size = vec3<f32>(textureDimensions(tex));
    return textureSampleLevel(tex, trilinear, (p + 0.5) / size, 0.0);
}

// Grid point u in texel coordinates p (Hermitian half as in stencil), and
// its cell's first texel q: the CPU's (first tap ceil(p) - 1, fraction in
// (0, 1]), so on a cell boundary (an axis view's u.z = 0) the depth cue's
// one-sided derivative is the CPU's too.
struct Cell {
    conj: bool,
    p: vec3<f32>,
    q: vec3<f32>,
}

fn cell(u_in: vec3<f32>) -> Cell {
    var s: Cell;
    s.conj = u_in.x < 0.0;
    let u = select(u_in, -u_in, s.conj);
    s.p = u + vec3<f32>(params.offset);
    s.q = ceil(s.p) - 1.0;
    return s;
}

struct GatheredPair {
    value: vec4<f32>,
    deriv: vec4<f32>,
}

// Both terms' interpolants in tex and, with the depth cue, their
// derivatives along params.dgrid: the trilinear interpolant's derivative
// along x is the difference of its values on the x faces of the cell (each
// bilinear in y, z: one filtered sample at the face's texel centre), and
// likewise along y and z.
fn gather_pair(tex: texture_3d<f32>, s: Cell) -> GatheredPair {
    var r: GatheredPair;
    let p = s.p;
    let q = s.q;
    if DEPTH {
        let g = params.dgrid;
        let x0 = filtered(tex, vec3<f32>(q.x, p.y, p.z));
        let x1 = filtered(tex, vec3<f32>(q.x + 1.0, p.y, p.z));
        let y0 = filtered(tex, vec3<f32>(p.x, q.y, p.z));
        let y1 = filtered(tex, vec3<f32>(p.x, q.y + 1.0, p.z));
        let z0 = filtered(tex, vec3<f32>(p.x, p.y, q.z));
        let z1 = filtered(tex, vec3<f32>(p.x, p.y, q.z + 1.0));
        r.value = mix(x0, x1, p.x - q.x);
        r.deriv = (x1 - x0) * g.x + (y1 - y0) * g.y + (z1 - z0) * g.z;
    } else {
        r.value = filtered(tex, p);
        r.deriv = vec4<f32>(0.0);
    }
    if s.conj {
        r.value *= vec4<f32>(1.0, -1.0, 1.0, -1.0);
        r.deriv *= vec4<f32>(-1.0, 1.0, -1.0, 1.0);
    }
    return r;
}

// The contribution of texture i of the group (terms group.first + 2i and
// the next; an odd last term's partner has a zero coefficient and texels).
fn pair(i: u32, p: Point, g: GatheredPair) -> vec2<f32> {
    let t = group.first + 2u * i;
    return combine(coefs[t], p, g.value.xy, g.deriv.xy) + combine(coefs[t + 1u], p, g.value.zw, g.deriv.zw);
}

// ---- The bin: both gathers' frame ----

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

// Sample rows of bin b: its own, and at the image Nyquist row ls = -mv/2
// also +mv/2 (the trapezoid rule: the mean of both sides).
fn samples(b: Bin) -> u32 {
    return select(1u, 2u, b.ls == -params.half_v);
}

fn sample_row(b: Bin, j: u32) -> i32 {
    return select(b.ls, params.half_v, j == 1u);
}

fn in_box(col: Column, ls: i32) -> bool {
    return ls >= col.lo && ls <= col.hi;
}

// erfc to a relative error below 1.2e-7 for every x (the Chebyshev fit of
// Numerical Recipes' erfcc): below f32 rounding of the window it feeds.
fn erfc_f32(x: f32) -> f32 {
    let z = abs(x);
    let t = 1.0 / (1.0 + 0.5 * z);
    let p = -1.26551223 + t * (1.00002368 + t * (0.37409196 + t * (0.09678418 + t * (-0.18628806
        + t * (0.27886807 + t * (-1.13520398 + t * (1.48851587 + t * (-0.82215223 + t * 0.17087277))))))));
    let r = t * exp(-z * z + p);
    return select(2.0 - r, r, x >= 0.0);
}

// The band-edge window's volume factor at grid coordinates u, as
// fvr_core::window::volume_factor: the product over axes of the taper
// T(x) = erfc((|x| - X_C) TAPER_K) / 2 beyond the pass band (its second
// erfc term, erfc(> 42), is below the f32 range), 1 inside.
fn volume_window(u: vec3<f32>) -> f32 {
    let x = abs(u * params.inv_half);
    var w = 1.0;
    for (var a = 0u; a < 3u; a += 1u) {
        if x[a] > params.pass_band {
            w *= select(0.5 * erfc_f32((x[a] - X_C) * TAPER_K), 0.0, x[a] > 1.0);
        }
    }
    return w;
}

// Halves a Nyquist bin's two-sided sum, applies the column phase, and
// writes (the group's first dispatch) or adds it.
fn store(b: Bin, col: Column, sum: vec2<f32>) {
    var v = sum;
    if samples(b) == 2u {
        v *= 0.5;
    }
    let w = cmul(v, col.phase);
    let idx = b.k * params.mv + b.l;
    if group.write != 0u {
        out[idx] = w;
    } else {
        out[idx] += w;
    }
}

// The bin of gid for the group's first NT textures among t0..t7 (one
// term each): the stencil once per sample point, every texture on it.
fn slice_terms(
    gid: vec3<u32>,
    t0: texture_3d<f32>,
    t1: texture_3d<f32>,
    t2: texture_3d<f32>,
    t3: texture_3d<f32>,
    t4: texture_3d<f32>,
    t5: texture_3d<f32>,
    t6: texture_3d<f32>,
    t7: texture_3d<f32>,
) {
    let b = locate(gid);
    if !b.inside {
        return;
    }
    let col = columns[b.k];
    var sum = vec2<f32>(0.0);
    for (var j = 0u; j < samples(b); j += 1u) {
        let ls = sample_row(b, j);
        if in_box(col, ls) {
            let row = rows[u32(ls + params.half_v)];
            let p = Point(b.k, ls, col.gauss * row.gauss);
            let u = col.u0 + f32(ls) * params.step;
            var s = stencil(u);
            var v = term(0u, p, gather(t0, &s));
            if NT > 1u { v += term(1u, p, gather(t1, &s)); }
            if NT > 2u { v += term(2u, p, gather(t2, &s)); }
            if NT > 3u { v += term(3u, p, gather(t3, &s)); }
            if NT > 4u { v += term(4u, p, gather(t4, &s)); }
            if NT > 5u { v += term(5u, p, gather(t5, &s)); }
            if NT > 6u { v += term(6u, p, gather(t6, &s)); }
            if NT > 7u { v += term(7u, p, gather(t7, &s)); }
            sum += cmul(v, row.phase) * volume_window(u);
        }
    }
    store(b, col, sum);
}

// As slice_terms for packed textures (two terms each), on one cell.
fn slice_pairs(
    gid: vec3<u32>,
    t0: texture_3d<f32>,
    t1: texture_3d<f32>,
    t2: texture_3d<f32>,
    t3: texture_3d<f32>,
    t4: texture_3d<f32>,
    t5: texture_3d<f32>,
    t6: texture_3d<f32>,
    t7: texture_3d<f32>,
) {
    let b = locate(gid);
    if !b.inside {
        return;
    }
    let col = columns[b.k];
    var sum = vec2<f32>(0.0);
    for (var j = 0u; j < samples(b); j += 1u) {
        let ls = sample_row(b, j);
        if in_box(col, ls) {
            let row = rows[u32(ls + params.half_v)];
            let p = Point(b.k, ls, col.gauss * row.gauss);
            let u = col.u0 + f32(ls) * params.step;
            let s = cell(u);
            var v = pair(0u, p, gather_pair(t0, s));
            if NT > 1u { v += pair(1u, p, gather_pair(t1, s)); }
            if NT > 2u { v += pair(2u, p, gather_pair(t2, s)); }
            if NT > 3u { v += pair(3u, p, gather_pair(t3, s)); }
            if NT > 4u { v += pair(4u, p, gather_pair(t4, s)); }
            if NT > 5u { v += pair(5u, p, gather_pair(t5, s)); }
            if NT > 6u { v += pair(6u, p, gather_pair(t6, s)); }
            if NT > 7u { v += pair(7u, p, gather_pair(t7, s)); }
            sum += cmul(v, row.phase) * volume_window(u);
        }
    }
    store(b, col, sum);
}

// Entry points by group size: each binds (and so needs the layout to hold)
// only the textures it passes; the unused parameters repeat tex0 and are
// never read (NT is at most the group size).

@compute @workgroup_size(WG_L, WG_K, 1)
fn slice_terms_8(@builtin(global_invocation_id) gid: vec3<u32>) {
    slice_terms(gid, tex0, tex1, tex2, tex3, tex4, tex5, tex6, tex7);
}

@compute @workgroup_size(WG_L, WG_K, 1)
fn slice_terms_4(@builtin(global_invocation_id) gid: vec3<u32>) {
    slice_terms(gid, tex0, tex1, tex2, tex3, tex0, tex0, tex0, tex0);
}

@compute @workgroup_size(WG_L, WG_K, 1)
fn slice_terms_2(@builtin(global_invocation_id) gid: vec3<u32>) {
    slice_terms(gid, tex0, tex1, tex0, tex0, tex0, tex0, tex0, tex0);
}

@compute @workgroup_size(WG_L, WG_K, 1)
fn slice_terms_1(@builtin(global_invocation_id) gid: vec3<u32>) {
    slice_terms(gid, tex0, tex0, tex0, tex0, tex0, tex0, tex0, tex0);
}

@compute @workgroup_size(WG_L, WG_K, 1)
fn slice_pairs_8(@builtin(global_invocation_id) gid: vec3<u32>) {
    slice_pairs(gid, tex0, tex1, tex2, tex3, tex4, tex5, tex6, tex7);
}

@compute @workgroup_size(WG_L, WG_K, 1)
fn slice_pairs_4(@builtin(global_invocation_id) gid: vec3<u32>) {
    slice_pairs(gid, tex0, tex1, tex2, tex3, tex0, tex0, tex0, tex0);
}

@compute @workgroup_size(WG_L, WG_K, 1)
fn slice_pairs_2(@builtin(global_invocation_id) gid: vec3<u32>) {
    slice_pairs(gid, tex0, tex1, tex0, tex0, tex0, tex0, tex0, tex0);
}

@compute @workgroup_size(WG_L, WG_K, 1)
fn slice_pairs_1(@builtin(global_invocation_id) gid: vec3<u32>) {
    slice_pairs(gid, tex0, tex0, tex0, tex0, tex0, tex0, tex0, tex0);
}
