// Batched 1D FFTs of length 2^a 3^b 5^c (fvr-gpu, crates/fvr-gpu/src/fft.rs).
// Unnormalised: out[m] = sum_j x[j] exp(SIGN 2 pi i j m / n), SIGN = +1 for
// the inverse the frame needs.
//
// The kernel: one workgroup transforms G lines of length N in workgroup
// memory, mixed-radix Stockham (autosort, no bit reversal), ping-ponging
// between the two halves of `buf`; point i of line s sits at buf[i G + s]
// (the lines interleaved, so adjacent invocations touch adjacent words).
// Stage with radix r after stages of product ns: item j in [0, N/r) of
// each line reads x[j + q N/r] (q < r), multiplies by the twiddles
// exp(SIGN 2 pi i (j mod ns) q / (ns r)), takes the r-point DFT and writes
// y[(j / ns) ns r + (j mod ns) + q ns]. The radices are 15, 9 (3 x 5 and
// 3 x 3 in registers), 8, 5, 4, 3, 2, chosen on the CPU for the fewest
// stages: every stage is a round trip through workgroup memory and a
// barrier. The stage counts are override constants, so a pipeline holds
// only the butterflies its length uses, in loops with constant trip
// counts and no branch on the radix. The first stage (every twiddle 1)
// multiplies by none, it reads its inputs straight from global memory
// (fetch; not for the packed complex-to-real load, which reads its pairs
// into buf first), and the last stage writes its outputs straight to
// global memory (emit): two round trips fewer.
//
// Lines longer than one workgroup holds run in two passes through global
// memory (Bailey's four-step on h = n1 n2 points, h = n or n/2 packed;
// j = n2 j1 + j2, k = k1 + n1 k2): pass 1 (N = n1, OTHER = n2) transforms
// each j2's strided subsequence over j1, multiplies by
// exp(SIGN 2 pi i j2 k1 / h) and writes scratch
// [line][k1][j2]; pass 2 (N = n2, OTHER = n1) transforms each k1's row over
// j2 and writes X[k1 + n1 k2] in place (the transpose is in the store).
// Each workgroup of these passes takes G consecutive subsequences (G divides
// OTHER), so that its loads and stores run over G adjacent values: few,
// fuller workgroups and coalesced memory access.
//
// Complex-to-real lines (even length n) are packed: z[m] = x[2m] + i x[2m+1]
// is the length-h = n/2 transform of
// Z[k] = (X[k] + X[k+h]) + i (X[k] - X[k+h]) exp(SIGN 2 pi i k / n),
// X[k+h] = conj(X[h-k]), so the loads build Z from the half spectrum and the
// stores write the real pairs: half the length, half the work of a complex
// line of n.
//
// The workgroup index is wid.x + wid.y * num_workgroups.x (2D dispatches
// for more than max_compute_workgroups_per_dimension workgroups); surplus
// workgroups of the last row return at once.
//
// Entry points (line b, element i of `data` at b * batch_stride + i * elem_stride),
// each with its KIND:
// * fft_lines (0): one pass, in place on `data` (the frame's v pass:
//   columns of the [k][l] slice, batch_stride = mv, elem_stride = 1).
// * c2r_packed (1): one pass of the packed half length N = n/2 of the
//   complex-to-real inverse of a Hermitian half spectrum (elements
//   a <= n/2; imaginary part dropped at a = 0 and a = n/2, the trapezoid
//   rule at the image Nyquist) into real_out (line b's value a at
//   b n + a; the frame's u pass: elem_stride = mv, batch_stride = 1).
// * four_step (2 and 3): the two passes of a long line, complex (in place
//   on `data`) or PACKED complex-to-real (into real_out).

struct FftParams {
    batch: u32,
    batch_stride: u32,
    elem_stride: u32,
    _pad: u32,
}

// This pipeline's transform length, the exponent's sign, and the spacing
// of this length's twiddles in `tw`.
override N: u32 = 64u;
override SIGN: f32 = 1.0;
override TW_STRIDE: u32 = 1u;
// The entry point (see the header): where fetch and emit go.
override KIND: u32 = 0u;
// Four-step: the other factor (subsequences per line), and PACKED: the
// passes work on the packed half of a complex-to-real line.
override OTHER: u32 = 1u;
override PACKED: bool = false;
// Lines (one pass) or subsequences (four-step) per workgroup.
override G: u32 = 1u;
// The workgroup buffer: two halves of G N.
override BUF: u32 = 128u;
// The stages: the first (its radix; 1 for N = 1, a copy), the last (0 when
// the first is the only one), and how many of each radix in between.
override FIRST: u32 = 1u;
override LAST: u32 = 0u;
override C15: u32 = 0u;
override C5: u32 = 0u;
override C9: u32 = 0u;
override C3: u32 = 0u;
override C8: u32 = 0u;
override C4: u32 = 0u;
override C2: u32 = 0u;

// Invocations per workgroup (the items of a stage are shared out in
// strides of THREADS, so any count gives the same arithmetic).
override THREADS: u32 = 64u;

@group(0) @binding(0) var<uniform> fp: FftParams;
// tw[m] = exp(SIGN 2 pi i m / L), m < L = N TW_STRIDE (the whole line's
// length), computed in f64 on the CPU.
@group(0) @binding(1) var<storage, read> tw: array<vec2<f32>>;
@group(0) @binding(2) var<storage, read_write> data: array<vec2<f32>>;
// The real output as pairs: values 2 m, 2 m + 1 of line b at real_out[b n / 2 + m].
@group(0) @binding(3) var<storage, read_write> real_out: array<vec2<f32>>;
// Four-step intermediate, [line][k1][j2], n1 n2 values per line.
@group(0) @binding(4) var<storage, read_write> scratch: array<vec2<f32>>;

var<workgroup> buf: array<vec2<f32>, BUF>;

// This workgroup's place, for fetch and emit (set by the entry point):
// its first line and how many of its G lines exist (one pass), or its line,
// that line's start in `data` and its first subsequence (four-step).
var<private> wg_first: u32;
var<private> wg_lines: u32;
var<private> wg_line: u32;
var<private> wg_base: u32;
var<private> wg_sub: u32;

fn cmul(a: vec2<f32>, b: vec2<f32>) -> vec2<f32> {
    return vec2<f32>(a.x * b.x - a.y * b.y, a.x * b.y + a.y * b.x);
}

// SIGN i a
fn times_si(a: vec2<f32>) -> vec2<f32> {
    return vec2<f32>(-a.y, a.x) * SIGN;
}

// x exp(SIGN i angle), for the angle's cosine c and sine s.
fn rotate(x: vec2<f32>, c: f32, s: f32) -> vec2<f32> {
    return cmul(x, vec2<f32>(c, SIGN * s));
}

// Element k < h of the packed line Z of length h (see the header), from
// the Hermitian half line at `base` (elements 0..=h; the imaginary parts
// of X[0] and X[h] dropped).
fn packed(base: u32, k: u32, h: u32) -> vec2<f32> {
    var a = data[base + k * fp.elem_stride];
    var b = data[base + (h - k) * fp.elem_stride];
    if k == 0u {
        a.y = 0.0;
        b.y = 0.0;
    }
    // X[k + h] = conj(X[h - k])
    let c = vec2<f32>(b.x, -b.y);
    let e = a + c;
    let o = cmul(a - c, tw[k]);
    return vec2<f32>(e.x - o.y, e.y + o.x);
}

// Point i of this workgroup's line (or subsequence, or row) s, from global
// memory (the first stage, except in c2r_packed). Lines past the batch
// read the last one's (their results are not written).
fn fetch(s: u32, i: u32) -> vec2<f32> {
    if KIND == 3u {
        // Value j2 = i of row k1 + s: scratch[line][k1 + s][j2].
        return scratch[(wg_line * OTHER + wg_sub + s) * N + i];
    }
    if KIND == 2u {
        // Value j1 = i of subsequence j2 + s.
        let j = OTHER * i + wg_sub + s;
        if PACKED {
            return packed(wg_base, j, N * OTHER);
        }
        return data[wg_base + j * fp.elem_stride];
    }
    let line = min(wg_first + s, fp.batch - 1u);
    return data[line * fp.batch_stride + i * fp.elem_stride];
}

// Writes point i of this workgroup's line (or subsequence) s of the result
// to global memory (the last stage).
fn emit(s: u32, i: u32, v: vec2<f32>) {
    switch KIND {
        case 0u: {
            if s < wg_lines {
                data[(wg_first + s) * fp.batch_stride + i * fp.elem_stride] = v;
            }
        }
        case 1u: {
            if s < wg_lines {
                real_out[(wg_first + s) * N + i] = v;
            }
        }
        case 2u: {
            // k1 = i of subsequence j2 + s, times exp(SIGN 2 pi i j2 k1 / h)
            // = tw[j2 k1 L / h], L / h = TW_STRIDE / OTHER; scratch[line][k1][j2].
            let j2 = wg_sub + s;
            let twist = tw[i * j2 * (TW_STRIDE / OTHER)];
            scratch[wg_line * N * OTHER + i * OTHER + j2] = cmul(v, twist);
        }
        default: {
            // k2 = i of row k1 + s: X[k1 + n1 k2].
            let k = wg_sub + s + OTHER * i;
            if PACKED {
                real_out[wg_line * N * OTHER + k] = v;
            } else {
                data[wg_base + k * fp.elem_stride] = v;
            }
        }
    }
}

// The stages' io: bit 1, read the inputs with fetch (else from buf[src..]);
// bit 2, write the outputs with emit (else to buf[dst..]). Constant at
// every call (as `on` is), so the compiler drops the branches.
const FETCH: u32 = 1u;
const EMIT: u32 = 2u;

// Item t < G N / r of a stage of radix r after stages of product ns: item
// j of line s, k = j mod ns (its twiddles' index), and the offsets of its
// first input and output in the halves of buf (inputs q G N / r apart,
// outputs q G ns apart). Adjacent items are in adjacent lines (adjacent
// words of buf), except where the stage reads or writes global memory
// along its lines: there they are adjacent in one line, so that global
// accesses stay coalesced (contiguous lines, scratch rows, real output
// rows).
struct Item {
    s: u32,
    j: u32,
    k: u32,
    src: u32,
    dst: u32,
}

fn item(t: u32, r: u32, ns: u32, io: u32) -> Item {
    let contiguous = KIND == 0u && fp.elem_stride == 1u;
    let along_in = (io & FETCH) != 0u && (contiguous || KIND == 3u);
    let along_out = (io & EMIT) != 0u && (contiguous || KIND == 1u);
    var s = t % G;
    var j = t / G;
    if G > 1u && (along_in || along_out) {
        s = t / (N / r);
        j = t - s * (N / r);
    }
    let block = j / ns;
    let at = j * G + s;
    return Item(s, j, j - block * ns, at, at + block * G * ns * (r - 1u));
}

// Input q of a radix-r item, times its twiddle exp(SIGN 2 pi i k q / (ns r))
// when `on` (not in the first stage, where all are 1).
fn input(it: Item, q: u32, r: u32, ns: u32, src: u32, on: bool, io: u32) -> vec2<f32> {
    var x: vec2<f32>;
    if (io & FETCH) != 0u {
        x = fetch(it.s, it.j + q * (N / r));
    } else {
        x = buf[src + it.src + q * (G * N / r)];
    }
    if on && q > 0u {
        x = cmul(x, tw[it.k * q * (N / (ns * r)) * TW_STRIDE]);
    }
    return x;
}

// Output q of an item. In the last stage ns r = N, so j = k < ns and the
// output is point j + q ns.
fn output(it: Item, q: u32, ns: u32, dst: u32, io: u32, v: vec2<f32>) {
    if (io & EMIT) != 0u {
        emit(it.s, it.j + q * ns, v);
    } else {
        buf[dst + it.dst + q * G * ns] = v;
    }
}

// The 3-point DFT of x0, x1, x2 (exponent sign SIGN).
fn dft3(x0: vec2<f32>, x1: vec2<f32>, x2: vec2<f32>) -> array<vec2<f32>, 3> {
    // cos(2 pi / 3), sin(2 pi / 3)
    let t1 = x1 + x2;
    let t2 = x0 - 0.5 * t1;
    let t3 = times_si(x1 - x2) * 0.8660254037844386;
    return array<vec2<f32>, 3>(x0 + t1, t2 + t3, t2 - t3);
}

// The 4-point DFT of x0..x3.
fn dft4(x0: vec2<f32>, x1: vec2<f32>, x2: vec2<f32>, x3: vec2<f32>) -> array<vec2<f32>, 4> {
    let a0 = x0 + x2;
    let a1 = x0 - x2;
    let b0 = x1 + x3;
    let b1 = times_si(x1 - x3);
    return array<vec2<f32>, 4>(a0 + b0, a1 + b1, a0 - b0, a1 - b1);
}

// The 5-point DFT of x0..x4.
fn dft5(x0: vec2<f32>, x1: vec2<f32>, x2: vec2<f32>, x3: vec2<f32>, x4: vec2<f32>) -> array<vec2<f32>, 5> {
    // cos and sin of 2 pi / 5 and 4 pi / 5
    let c1 = 0.30901699437494745;
    let c2 = -0.8090169943749475;
    let s1 = 0.9510565162951535;
    let s2 = 0.5877852522924731;
    let a1 = x1 + x4;
    let b1 = x1 - x4;
    let a2 = x2 + x3;
    let b2 = x2 - x3;
    let p1 = x0 + c1 * a1 + c2 * a2;
    let p2 = x0 + c2 * a1 + c1 * a2;
    let q1 = times_si(s1 * b1 + s2 * b2);
    let q2 = times_si(s2 * b1 - s1 * b2);
    return array<vec2<f32>, 5>(x0 + a1 + a2, p1 + q1, p2 + q2, p2 - q2, p1 - q1);
}

// One stage of each radix over the G lines (items t = lid, lid + THREADS, ...).

// Radix 1, a copy: the one "stage" of N = 1.
fn stage1(lid: u32, ns: u32, src: u32, dst: u32, on: bool, io: u32) {
    for (var t = lid; t < G; t += THREADS) {
        let it = item(t, 1u, ns, io);
        output(it, 0u, ns, dst, io, input(it, 0u, 1u, ns, src, on, io));
    }
}

fn stage2(lid: u32, ns: u32, src: u32, dst: u32, on: bool, io: u32) {
    for (var t = lid; t < G * N / 2u; t += THREADS) {
        let it = item(t, 2u, ns, io);
        let v0 = input(it, 0u, 2u, ns, src, on, io);
        let v1 = input(it, 1u, 2u, ns, src, on, io);
        output(it, 0u, ns, dst, io, v0 + v1);
        output(it, 1u, ns, dst, io, v0 - v1);
    }
}

fn stage3(lid: u32, ns: u32, src: u32, dst: u32, on: bool, io: u32) {
    for (var t = lid; t < G * N / 3u; t += THREADS) {
        let it = item(t, 3u, ns, io);
        let y = dft3(
            input(it, 0u, 3u, ns, src, on, io),
            input(it, 1u, 3u, ns, src, on, io),
            input(it, 2u, 3u, ns, src, on, io),
        );
        output(it, 0u, ns, dst, io, y[0]);
        output(it, 1u, ns, dst, io, y[1]);
        output(it, 2u, ns, dst, io, y[2]);
    }
}

fn stage4(lid: u32, ns: u32, src: u32, dst: u32, on: bool, io: u32) {
    for (var t = lid; t < G * N / 4u; t += THREADS) {
        let it = item(t, 4u, ns, io);
        let y = dft4(
            input(it, 0u, 4u, ns, src, on, io),
            input(it, 1u, 4u, ns, src, on, io),
            input(it, 2u, 4u, ns, src, on, io),
            input(it, 3u, 4u, ns, src, on, io),
        );
        output(it, 0u, ns, dst, io, y[0]);
        output(it, 1u, ns, dst, io, y[1]);
        output(it, 2u, ns, dst, io, y[2]);
        output(it, 3u, ns, dst, io, y[3]);
    }
}

fn stage5(lid: u32, ns: u32, src: u32, dst: u32, on: bool, io: u32) {
    for (var t = lid; t < G * N / 5u; t += THREADS) {
        let it = item(t, 5u, ns, io);
        let y = dft5(
            input(it, 0u, 5u, ns, src, on, io),
            input(it, 1u, 5u, ns, src, on, io),
            input(it, 2u, 5u, ns, src, on, io),
            input(it, 3u, 5u, ns, src, on, io),
            input(it, 4u, 5u, ns, src, on, io),
        );
        output(it, 0u, ns, dst, io, y[0]);
        output(it, 1u, ns, dst, io, y[1]);
        output(it, 2u, ns, dst, io, y[2]);
        output(it, 3u, ns, dst, io, y[3]);
        output(it, 4u, ns, dst, io, y[4]);
    }
}

// Radix 8 as 2 x 4: the 4-point DFTs of v[q] + v[q + 4] (even outputs) and
// of (v[q] - v[q + 4]) w^q, w = exp(SIGN 2 pi i / 8) = (1 + SIGN i) / sqrt(2)
// (odd outputs).
fn stage8(lid: u32, ns: u32, src: u32, dst: u32, on: bool, io: u32) {
    // 1 / sqrt(2)
    let r2 = 0.7071067811865476;
    for (var t = lid; t < G * N / 8u; t += THREADS) {
        let it = item(t, 8u, ns, io);
        let v0 = input(it, 0u, 8u, ns, src, on, io);
        let v1 = input(it, 1u, 8u, ns, src, on, io);
        let v2 = input(it, 2u, 8u, ns, src, on, io);
        let v3 = input(it, 3u, 8u, ns, src, on, io);
        let v4 = input(it, 4u, 8u, ns, src, on, io);
        let v5 = input(it, 5u, 8u, ns, src, on, io);
        let v6 = input(it, 6u, 8u, ns, src, on, io);
        let v7 = input(it, 7u, 8u, ns, src, on, io);
        let d1 = v1 - v5;
        let d3 = v3 - v7;
        let e = dft4(v0 + v4, v1 + v5, v2 + v6, v3 + v7);
        let d = dft4(v0 - v4, (d1 + times_si(d1)) * r2, times_si(v2 - v6), (times_si(d3) - d3) * r2);
        output(it, 0u, ns, dst, io, e[0]);
        output(it, 1u, ns, dst, io, d[0]);
        output(it, 2u, ns, dst, io, e[1]);
        output(it, 3u, ns, dst, io, d[1]);
        output(it, 4u, ns, dst, io, e[2]);
        output(it, 5u, ns, dst, io, d[2]);
        output(it, 6u, ns, dst, io, e[3]);
        output(it, 7u, ns, dst, io, d[3]);
    }
}

// Radix 9 as 3 x 3: y[c + 3 d] = sum_b w3^(b d) w9^(b c) u_b[c], u_b the
// 3-point DFT of v[b], v[b + 3], v[b + 6].
fn stage9(lid: u32, ns: u32, src: u32, dst: u32, on: bool, io: u32) {
    for (var t = lid; t < G * N / 9u; t += THREADS) {
        let it = item(t, 9u, ns, io);
        let u0 = dft3(
            input(it, 0u, 9u, ns, src, on, io),
            input(it, 3u, 9u, ns, src, on, io),
            input(it, 6u, 9u, ns, src, on, io),
        );
        let u1 = dft3(
            input(it, 1u, 9u, ns, src, on, io),
            input(it, 4u, 9u, ns, src, on, io),
            input(it, 7u, 9u, ns, src, on, io),
        );
        let u2 = dft3(
            input(it, 2u, 9u, ns, src, on, io),
            input(it, 5u, 9u, ns, src, on, io),
            input(it, 8u, 9u, ns, src, on, io),
        );
        // cos and sin of 2 pi j / 9
        let w1c = 0.766044443118978;
        let w1s = 0.6427876096865393;
        let w2c = 0.17364817766693041;
        let w2s = 0.984807753012208;
        let w4c = -0.9396926207859083;
        let w4s = 0.3420201433256689;
        let y0 = dft3(u0[0], u1[0], u2[0]);
        let y1 = dft3(u0[1], rotate(u1[1], w1c, w1s), rotate(u2[1], w2c, w2s));
        let y2 = dft3(u0[2], rotate(u1[2], w2c, w2s), rotate(u2[2], w4c, w4s));
        output(it, 0u, ns, dst, io, y0[0]);
        output(it, 1u, ns, dst, io, y1[0]);
        output(it, 2u, ns, dst, io, y2[0]);
        output(it, 3u, ns, dst, io, y0[1]);
        output(it, 4u, ns, dst, io, y1[1]);
        output(it, 5u, ns, dst, io, y2[1]);
        output(it, 6u, ns, dst, io, y0[2]);
        output(it, 7u, ns, dst, io, y1[2]);
        output(it, 8u, ns, dst, io, y2[2]);
    }
}

// Radix 15 as 3 x 5: y[c + 3 d] = sum_b w5^(b d) w15^(b c) u_b[c], u_b the
// 3-point DFT of v[b], v[b + 5], v[b + 10].
fn stage15(lid: u32, ns: u32, src: u32, dst: u32, on: bool, io: u32) {
    for (var t = lid; t < G * N / 15u; t += THREADS) {
        let it = item(t, 15u, ns, io);
        let u0 = dft3(
            input(it, 0u, 15u, ns, src, on, io),
            input(it, 5u, 15u, ns, src, on, io),
            input(it, 10u, 15u, ns, src, on, io),
        );
        let u1 = dft3(
            input(it, 1u, 15u, ns, src, on, io),
            input(it, 6u, 15u, ns, src, on, io),
            input(it, 11u, 15u, ns, src, on, io),
        );
        let u2 = dft3(
            input(it, 2u, 15u, ns, src, on, io),
            input(it, 7u, 15u, ns, src, on, io),
            input(it, 12u, 15u, ns, src, on, io),
        );
        let u3 = dft3(
            input(it, 3u, 15u, ns, src, on, io),
            input(it, 8u, 15u, ns, src, on, io),
            input(it, 13u, 15u, ns, src, on, io),
        );
        let u4 = dft3(
            input(it, 4u, 15u, ns, src, on, io),
            input(it, 9u, 15u, ns, src, on, io),
            input(it, 14u, 15u, ns, src, on, io),
        );
        // cos and sin of 2 pi j / 15
        let w1c = 0.9135454576426009;
        let w1s = 0.40673664307580015;
        let w2c = 0.6691306063588582;
        let w2s = 0.7431448254773941;
        let w3c = 0.30901699437494745;
        let w3s = 0.9510565162951535;
        let w4c = -0.10452846326765333;
        let w4s = 0.9945218953682734;
        let w6c = -0.8090169943749473;
        let w6s = 0.5877852522924732;
        let w8c = -0.9781476007338057;
        let w8s = -0.20791169081775907;
        let y0 = dft5(u0[0], u1[0], u2[0], u3[0], u4[0]);
        let y1 = dft5(
            u0[1],
            rotate(u1[1], w1c, w1s),
            rotate(u2[1], w2c, w2s),
            rotate(u3[1], w3c, w3s),
            rotate(u4[1], w4c, w4s),
        );
        let y2 = dft5(
            u0[2],
            rotate(u1[2], w2c, w2s),
            rotate(u2[2], w4c, w4s),
            rotate(u3[2], w6c, w6s),
            rotate(u4[2], w8c, w8s),
        );
        output(it, 0u, ns, dst, io, y0[0]);
        output(it, 1u, ns, dst, io, y1[0]);
        output(it, 2u, ns, dst, io, y2[0]);
        output(it, 3u, ns, dst, io, y0[1]);
        output(it, 4u, ns, dst, io, y1[1]);
        output(it, 5u, ns, dst, io, y2[1]);
        output(it, 6u, ns, dst, io, y0[2]);
        output(it, 7u, ns, dst, io, y1[2]);
        output(it, 8u, ns, dst, io, y2[2]);
        output(it, 9u, ns, dst, io, y0[3]);
        output(it, 10u, ns, dst, io, y1[3]);
        output(it, 11u, ns, dst, io, y2[3]);
        output(it, 12u, ns, dst, io, y0[4]);
        output(it, 13u, ns, dst, io, y1[4]);
        output(it, 14u, ns, dst, io, y2[4]);
    }
}

// One stage of radix r (a constant at every call).
fn run(r: u32, lid: u32, ns: u32, src: u32, dst: u32, on: bool, io: u32) {
    switch r {
        case 15u: {
            stage15(lid, ns, src, dst, on, io);
        }
        case 9u: {
            stage9(lid, ns, src, dst, on, io);
        }
        case 8u: {
            stage8(lid, ns, src, dst, on, io);
        }
        case 5u: {
            stage5(lid, ns, src, dst, on, io);
        }
        case 4u: {
            stage4(lid, ns, src, dst, on, io);
        }
        case 3u: {
            stage3(lid, ns, src, dst, on, io);
        }
        case 2u: {
            stage2(lid, ns, src, dst, on, io);
        }
        default: {
            stage1(lid, ns, src, dst, on, io);
        }
    }
}

// `count` stages of radix r, from buf[*src..] (ns: the product of the
// radices so far), ping-ponging.
fn middle(r: u32, count: u32, lid: u32, ns: ptr<function, u32>, src: ptr<function, u32>) {
    for (var i = 0u; i < count; i += 1u) {
        run(r, lid, *ns, *src, G * N - *src, true, 0u);
        workgroupBarrier();
        *src = G * N - *src;
        *ns *= r;
    }
}

// Transforms this workgroup's G lines: the first stage (from global memory
// when `fetched`, else from buf[0..G N]), the middle ones in loops, the
// last into global memory.
fn transform(lid: u32, fetched: bool) {
    run(FIRST, lid, 1u, 0u, G * N, false, select(0u, FETCH, fetched) | select(0u, EMIT, LAST == 0u));
    if LAST == 0u {
        return;
    }
    workgroupBarrier();
    var src = G * N;
    var ns = FIRST;
    middle(15u, C15, lid, &ns, &src);
    middle(5u, C5, lid, &ns, &src);
    middle(9u, C9, lid, &ns, &src);
    middle(3u, C3, lid, &ns, &src);
    middle(8u, C8, lid, &ns, &src);
    middle(4u, C4, lid, &ns, &src);
    middle(2u, C2, lid, &ns, &src);
    run(LAST, lid, ns, src, G * N - src, true, EMIT);
}

// The flat workgroup index of a (possibly 2D) dispatch.
fn group_index(wid: vec3<u32>, groups: vec3<u32>) -> u32 {
    return wid.x + wid.y * groups.x;
}

@compute @workgroup_size(THREADS, 1, 1)
fn fft_lines(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) groups: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
) {
    let first = group_index(wid, groups) * G;
    if first >= fp.batch {
        return;
    }
    wg_first = first;
    wg_lines = min(G, fp.batch - first);
    transform(lid.x, true);
}

// N = h = n/2: each item loads the pair X[k], X[h - k] (k <= h/2) once and
// builds Z[k] and Z[h - k] from it: Z[h - k] = conj(E) + i conj(O) where
// Z[k] = E + i O. Adjacent invocations take adjacent lines (the frame's u
// layout, elem_stride = mv), or adjacent k for contiguous lines.
@compute @workgroup_size(THREADS, 1, 1)
fn c2r_packed(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) groups: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
) {
    let first = group_index(wid, groups) * G;
    if first >= fp.batch {
        return;
    }
    wg_first = first;
    wg_lines = min(G, fp.batch - first);
    let pairs = N / 2u + 1u;
    for (var t = lid.x; t < G * pairs; t += THREADS) {
        var s = t % G;
        var k = t / G;
        if fp.elem_stride == 1u {
            s = t / pairs;
            k = t % pairs;
        }
        let base = min(first + s, fp.batch - 1u) * fp.batch_stride;
        var a = data[base + k * fp.elem_stride];
        var b = data[base + (N - k) * fp.elem_stride];
        if k == 0u {
            a.y = 0.0;
            b.y = 0.0;
        }
        // X[k + h] = conj(X[h - k])
        let c = vec2<f32>(b.x, -b.y);
        let e = a + c;
        let o = cmul(a - c, tw[k]);
        buf[k * G + s] = vec2<f32>(e.x - o.y, e.y + o.x);
        if k > 0u && k < N - k {
            buf[(N - k) * G + s] = vec2<f32>(e.x + o.y, o.x - e.y);
        }
    }
    workgroupBarrier();
    transform(lid.x, false);
}

// Pass 1 (KIND 2; N = n1, OTHER = n2; workgroup (line, j2..j2 + G)) or
// pass 2 (KIND 3; N = n2, OTHER = n1; workgroup (line, k1..k1 + G)) of a
// long line.
@compute @workgroup_size(THREADS, 1, 1)
fn four_step(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) groups: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
) {
    let first = group_index(wid, groups) * G;
    let line = first / OTHER;
    if line >= fp.batch {
        return;
    }
    wg_line = line;
    wg_base = line * fp.batch_stride;
    wg_sub = first % OTHER;
    transform(lid.x, true);
}
