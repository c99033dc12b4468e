// Batched 1D FFTs of length N = 2^a 3^b 5^c in workgroup memory (fvr-gpu):
// one workgroup per transform, mixed-radix Stockham (autosort, no bit
// reversal), radix 5, then 3, then 2 stages, ping-ponging between the two
// halves of `buf`. Unnormalised: out[m] = sum_n x[n] exp(SIGN 2 pi i n m / N),
// SIGN = +1 for the inverse the frame needs.
//
// Stage with radix R after stages of product ns: thread item j in [0, N/R)
// reads x[j + q N/R] (q < R), multiplies by the twiddles
// exp(SIGN 2 pi i (j mod ns) q / (ns R)) = tw[(j mod ns) q N / (ns R)],
// takes the R-point DFT and writes y[(j / ns) ns R + (j mod ns) + q ns].
//
// Entry points:
// * fft_lines: in place on `data`, transform b of the batch at
//   data[b * batch_stride + i * elem_stride] (the frame's v pass: columns of
//   the [k][l] slice, batch_stride = mv, elem_stride = 1).
// * c2r_lines: the complex-to-real inverse of a Hermitian half spectrum:
//   element a <= N/2 of line b is data[a * elem_stride + b * batch_stride]
//   (imaginary part dropped at a = 0 and a = N/2, the trapezoid rule at the
//   image Nyquist), a > N/2 its mirror's conjugate; the real result goes to
//   real_out[b * N + a] (the frame's u pass: elem_stride = mv, batch_stride = 1).

struct FftParams {
    batch: u32,
    batch_stride: u32,
    elem_stride: u32,
    _pad: u32,
}

// Transform length, twice it (the workgroup buffer), and the exponent's sign.
override N: u32 = 64u;
override TWO_N: u32 = 128u;
override SIGN: f32 = 1.0;

const THREADS: u32 = 64u;

@group(0) @binding(0) var<uniform> fp: FftParams;
// tw[m] = exp(SIGN 2 pi i m / N), m < N, computed in f64 on the CPU.
@group(0) @binding(1) var<storage, read> tw: array<vec2<f32>>;
@group(0) @binding(2) var<storage, read_write> data: array<vec2<f32>>;
@group(0) @binding(3) var<storage, read_write> real_out: array<f32>;

var<workgroup> buf: array<vec2<f32>, TWO_N>;

fn cmul(a: vec2<f32>, b: vec2<f32>) -> vec2<f32> {
    return vec2<f32>(a.x * b.x - a.y * b.y, a.x * b.y + a.y * b.x);
}

// SIGN i a
fn times_si(a: vec2<f32>) -> vec2<f32> {
    return vec2<f32>(-a.y, a.x) * SIGN;
}

// One Stockham stage of radix r from buf[src..] to buf[dst..].
fn stage(lid: u32, r: u32, ns: u32, src: u32, dst: u32) {
    let m = N / r;
    let step = N / (ns * r);
    for (var j = lid; j < m; j += THREADS) {
        let k = j % ns;
        var v: array<vec2<f32>, 5>;
        v[0] = buf[src + j];
        for (var q = 1u; q < r; q += 1u) {
            v[q] = cmul(buf[src + j + q * m], tw[k * q * step]);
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
            buf[dst + idx + q * ns] = y[q];
        }
    }
}

// Runs every stage on buf[0..N]; returns the offset (0 or N) of the result.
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
        let dst = N - src;
        stage(lid, r, ns, src, dst);
        workgroupBarrier();
        src = dst;
        ns *= r;
        rest /= r;
    }
    return src;
}

@compute @workgroup_size(64, 1, 1)
fn fft_lines(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid3: vec3<u32>) {
    let lid = lid3.x;
    let base = wid.x * fp.batch_stride;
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
fn c2r_lines(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid3: vec3<u32>) {
    let lid = lid3.x;
    let line = wid.x;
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
