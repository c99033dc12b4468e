// Batched 1D FFTs of length 2^a 3^b 5^c (fvr-gpu, crates/fvr-gpu/src/fft.rs).
// Unnormalised: out[m] = sum_j x[j] exp(SIGN 2 pi i j m / n), SIGN = +1 for
// the inverse the frame needs.
//
// The kernel: one workgroup transforms one line of length N in workgroup
// memory, mixed-radix Stockham (autosort, no bit reversal), radix 5, then 3,
// then 2 stages, ping-ponging between the two halves of `buf`. Stage with
// radix R after stages of product ns: thread item j in [0, N/R) reads
// x[j + q N/R] (q < R), multiplies by the twiddles
// exp(SIGN 2 pi i (j mod ns) q / (ns R)), takes the R-point DFT and writes
// y[(j / ns) ns R + (j mod ns) + q ns].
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
// Complex-to-real lines of even length n whose full length does not fit
// are packed (PACKED): z[m] = x[2m] + i x[2m+1] is the length-h = n/2
// transform of Z[k] = (X[k] + X[k+h]) + i (X[k] - X[k+h]) exp(SIGN 2 pi i k / n),
// X[k+h] = conj(X[h-k]), so the loads build Z from the half spectrum and the
// stores write the real pairs: half the work of a complex line.
//
// The workgroup index is wid.x + wid.y * num_workgroups.x (2D dispatches
// for more than max_compute_workgroups_per_dimension workgroups); surplus
// workgroups of the last row return at once.
//
// Entry points (line b, element i of `data` at b * batch_stride + i * elem_stride):
// * fft_lines: one pass, in place on `data` (the frame's v pass: columns of
//   the [k][l] slice, batch_stride = mv, elem_stride = 1).
// * c2r_lines: one pass, the complex-to-real inverse of a Hermitian half
//   spectrum (elements a <= N/2; imaginary part dropped at a = 0 and
//   a = N/2, the trapezoid rule at the image Nyquist; a > N/2 the mirror's
//   conjugate) into real_out[b * N + a] (the frame's u pass: elem_stride =
//   mv, batch_stride = 1).
// * c2r_packed: one pass of the packed half length N = n/2, the same
//   result as c2r_lines for lines of length 2N.
// * four_step_1, four_step_2: the two passes of a long line, complex (in
//   place on `data`) or PACKED complex-to-real (into real_out).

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
// Four-step: the other factor (subsequences per line), the subsequences per
// workgroup (1 for one pass), and PACKED: the passes work on the packed
// half of a complex-to-real line.
override OTHER: u32 = 1u;
override G: u32 = 1u;
override PACKED: bool = false;
// The workgroup buffer: two halves of G N.
override BUF: u32 = 128u;

const THREADS: u32 = 64u;

@group(0) @binding(0) var<uniform> fp: FftParams;
// tw[m] = exp(SIGN 2 pi i m / L), m < L = N TW_STRIDE (the whole line's
// length), computed in f64 on the CPU.
@group(0) @binding(1) var<storage, read> tw: array<vec2<f32>>;
@group(0) @binding(2) var<storage, read_write> data: array<vec2<f32>>;
@group(0) @binding(3) var<storage, read_write> real_out: array<f32>;
// Four-step intermediate, [line][k1][j2], n1 n2 values per line.
@group(0) @binding(4) var<storage, read_write> scratch: array<vec2<f32>>;

var<workgroup> buf: array<vec2<f32>, BUF>;

fn cmul(a: vec2<f32>, b: vec2<f32>) -> vec2<f32> {
    return vec2<f32>(a.x * b.x - a.y * b.y, a.x * b.y + a.y * b.x);
}

// SIGN i a
fn times_si(a: vec2<f32>) -> vec2<f32> {
    return vec2<f32>(-a.y, a.x) * SIGN;
}

// One Stockham stage of radix r from buf[src..] to buf[dst..], on each of
// the G lines (line s at offset s N of either half).
fn stage(lid: u32, r: u32, ns: u32, src: u32, dst: u32) {
    let m = N / r;
    let step = (N / (ns * r)) * TW_STRIDE;
    for (var t = lid; t < G * m; t += THREADS) {
        let s = select(t / m, 0u, G == 1u);
        let j = t - s * m;
        let a = src + s * N;
        let b = dst + s * N;
        let k = j % ns;
        var v: array<vec2<f32>, 5>;
        v[0] = buf[a + j];
        for (var q = 1u; q < r; q += 1u) {
            v[q] = cmul(buf[a + j + q * m], tw[k * q * step]);
        }
        var y: array<vec2<f32>, 5>;
        if r == 2u {
            y[0] = v[0] + v[1];
            y[1] = v[0] - v[1];
        } else if r == 3u {
            // cos(2 pi / 3), sin(2 pi / 3)
            let t1 = v[1] + v[2];
            let t2 = v[0] - 0.5 * t1;
            let t3 = times_si(v[1] - v[2]) * 0.8660254037844386;
            y[0] = v[0] + t1;
            y[1] = t2 + t3;
            y[2] = t2 - t3;
        } else {
            // cos and sin of 2 pi / 5 and 4 pi / 5
            let c1 = 0.30901699437494745;
            let c2 = -0.8090169943749475;
            let s1 = 0.9510565162951535;
            let s2 = 0.5877852522924731;
            let a1 = v[1] + v[4];
            let b1 = v[1] - v[4];
            let a2 = v[2] + v[3];
            let b2 = v[2] - v[3];
            let p1 = v[0] + c1 * a1 + c2 * a2;
            let p2 = v[0] + c2 * a1 + c1 * a2;
            let q1 = times_si(s1 * b1 + s2 * b2);
            let q2 = times_si(s2 * b1 - s1 * b2);
            y[0] = v[0] + a1 + a2;
            y[1] = p1 + q1;
            y[4] = p1 - q1;
            y[2] = p2 + q2;
            y[3] = p2 - q2;
        }
        let idx = (j / ns) * ns * r + k;
        for (var q = 0u; q < r; q += 1u) {
            buf[b + idx + q * ns] = y[q];
        }
    }
}

// Runs every stage on buf[0..G N]; returns the offset (0 or G N) of the result.
fn transform(lid: u32) -> u32 {
    var src = 0u;
    var ns = 1u;
    var rest = N;
    loop {
        if rest <= 1u {
            break;
        }
        var r = 2u;
        if rest % 5u == 0u {
            r = 5u;
        } else if rest % 3u == 0u {
            r = 3u;
        }
        let dst = G * N - src;
        stage(lid, r, ns, src, dst);
        workgroupBarrier();
        src = dst;
        ns *= r;
        rest /= r;
    }
    return src;
}

// The flat workgroup index of a (possibly 2D) dispatch.
fn group_index(wid: vec3<u32>, groups: vec3<u32>) -> u32 {
    return wid.x + wid.y * groups.x;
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

@compute @workgroup_size(64, 1, 1)
fn fft_lines(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) groups: vec3<u32>,
    @builtin(local_invocation_id) lid3: vec3<u32>,
) {
    let line = group_index(wid, groups);
    if line >= fp.batch {
        return;
    }
    let lid = lid3.x;
    let base = line * fp.batch_stride;
    for (var i = lid; i < N; i += THREADS) {
        buf[i] = data[base + i * fp.elem_stride];
    }
    workgroupBarrier();
    let src = transform(lid);
    for (var i = lid; i < N; i += THREADS) {
        data[base + i * fp.elem_stride] = buf[src + i];
    }
}

@compute @workgroup_size(64, 1, 1)
fn c2r_lines(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) groups: vec3<u32>,
    @builtin(local_invocation_id) lid3: vec3<u32>,
) {
    let line = group_index(wid, groups);
    if line >= fp.batch {
        return;
    }
    let lid = lid3.x;
    let base = line * fp.batch_stride;
    let half = N / 2u;
    for (var a = lid; a < N; a += THREADS) {
        var v: vec2<f32>;
        if a <= half {
            v = data[base + a * fp.elem_stride];
            if a == 0u || a == half {
                v.y = 0.0;
            }
        } else {
            let s = data[base + (N - a) * fp.elem_stride];
            v = vec2<f32>(s.x, -s.y);
        }
        buf[a] = v;
    }
    workgroupBarrier();
    let src = transform(lid);
    for (var a = lid; a < N; a += THREADS) {
        real_out[line * N + a] = buf[src + a].x;
    }
}

@compute @workgroup_size(64, 1, 1)
fn c2r_packed(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) groups: vec3<u32>,
    @builtin(local_invocation_id) lid3: vec3<u32>,
) {
    let line = group_index(wid, groups);
    if line >= fp.batch {
        return;
    }
    let lid = lid3.x;
    let base = line * fp.batch_stride;
    for (var k = lid; k < N; k += THREADS) {
        buf[k] = packed(base, k, N);
    }
    workgroupBarrier();
    let src = transform(lid);
    let out = line * 2u * N;
    for (var m = lid; m < N; m += THREADS) {
        let z = buf[src + m];
        real_out[out + 2u * m] = z.x;
        real_out[out + 2u * m + 1u] = z.y;
    }
}

// Pass 1 of a long line: N = n1, OTHER = n2; workgroup (line, j2..j2 + G).
@compute @workgroup_size(64, 1, 1)
fn four_step_1(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) groups: vec3<u32>,
    @builtin(local_invocation_id) lid3: vec3<u32>,
) {
    let first = group_index(wid, groups) * G;
    let line = first / OTHER;
    if line >= fp.batch {
        return;
    }
    let j2 = first % OTHER;
    let lid = lid3.x;
    let base = line * fp.batch_stride;
    let h = N * OTHER;
    // Item t is value j1 = t / G of subsequence j2 + s, s = t % G: adjacent
    // threads, adjacent elements.
    for (var t = lid; t < G * N; t += THREADS) {
        let s = t % G;
        let j1 = t / G;
        let j = OTHER * j1 + j2 + s;
        if PACKED {
            buf[s * N + j1] = packed(base, j, h);
        } else {
            buf[s * N + j1] = data[base + j * fp.elem_stride];
        }
    }
    workgroupBarrier();
    let src = transform(lid);
    // exp(SIGN 2 pi i j2 k1 / h) = tw[j2 k1 L / h], L / h = TW_STRIDE / OTHER.
    let out = line * h + j2;
    for (var t = lid; t < G * N; t += THREADS) {
        let s = t % G;
        let k1 = t / G;
        let twist = tw[k1 * (j2 + s) * (TW_STRIDE / OTHER)];
        scratch[out + k1 * OTHER + s] = cmul(buf[src + s * N + k1], twist);
    }
}

// Pass 2 of a long line: N = n2, OTHER = n1; workgroup (line, k1..k1 + G).
@compute @workgroup_size(64, 1, 1)
fn four_step_2(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) groups: vec3<u32>,
    @builtin(local_invocation_id) lid3: vec3<u32>,
) {
    let first = group_index(wid, groups) * G;
    let line = first / OTHER;
    if line >= fp.batch {
        return;
    }
    let k1 = first % OTHER;
    let lid = lid3.x;
    let h = N * OTHER;
    // G whole rows [k1..k1 + G][j2], one contiguous block.
    let rows = line * h + k1 * N;
    for (var t = lid; t < G * N; t += THREADS) {
        buf[t] = scratch[rows + t];
    }
    workgroupBarrier();
    let src = transform(lid);
    let base = line * fp.batch_stride;
    for (var t = lid; t < G * N; t += THREADS) {
        let s = t % G;
        let k2 = t / G;
        let k = k1 + s + OTHER * k2;
        let v = buf[src + s * N + k2];
        if PACKED {
            real_out[line * 2u * h + 2u * k] = v.x;
            real_out[line * 2u * h + 2u * k + 1u] = v.y;
        } else {
            data[base + k * fp.elem_stride] = v;
        }
    }
}
