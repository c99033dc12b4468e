// Finish pass of the GPU frame (fvr-gpu): crops the image from the inverse
// FFT's real grid, scales it to world units and adds the background back.
//
// It mirrors the end of fvr_core::renderer::Renderer::render_emission.
// Pixel (c, r) reads grid column a = (c - W/2) mod mu and grid row
// b = (top - r) mod mv, top = ceil(H/2) - 1, times `scale` (the
// frequency-cell area du dv, the voxel volume and the largest term scale).
// The background (the constant subtracted from every term before its FFT,
// weighted) comes back as `background` times the depth-cued chord integral
// of the pixel's ray through the volume's box: with t the ray parameter
// (0 on the image plane through the origin) and the ray inside the box for
// t in [t0, t1], that is integral_{t0}^{t1} (g0 - g1 t) dt. The CPU walks
// the chord run-wise along each row in f64; here each pixel intersects its
// own ray with the three slabs in f32: the bounds that bind lie inside the
// box, so their rounding error is relative to the box size, not to 1/d.

struct FinishParams {
    // Pixel (0, 0)'s centre, and the steps per column and per row (world).
    o0: vec3<f32>,
    width: u32,
    oc: vec3<f32>,
    height: u32,
    orow: vec3<f32>,
    mu: u32,
    // The direction rays travel.
    dir: vec3<f32>,
    mv: u32,
    // Half-extent of the volume's box per axis.
    half: vec3<f32>,
    half_w: u32,
    // Image scale, weighted background, depth cue g(t) = g0 - g1 t.
    scale: f32,
    background: f32,
    g0: f32,
    g1: f32,
    top: i32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> p: FinishParams;
@group(0) @binding(1) var<storage, read> real: array<f32>;
@group(0) @binding(2) var<storage, read_write> image: array<f32>;

// Below this |d_a| the rays run parallel to slab a (its bounds would overflow).
const PARALLEL: f32 = 1e-20;

// The depth-cued chord integral of pixel (c, r)'s ray through the box.
fn chord(c: u32, r: u32) -> f32 {
    let o = p.o0 + f32(c) * p.oc + f32(r) * p.orow;
    var t0 = -3.0e38;
    var t1 = 3.0e38;
    for (var a = 0u; a < 3u; a += 1u) {
        let d = p.dir[a];
        if abs(d) < PARALLEL {
            if abs(o[a]) > p.half[a] {
                return 0.0;
            }
        } else {
            let lo = (-p.half[a] - o[a]) / d;
            let hi = (p.half[a] - o[a]) / d;
            t0 = max(t0, min(lo, hi));
            t1 = min(t1, max(lo, hi));
        }
    }
    if t1 <= t0 {
        return 0.0;
    }
    return (t1 - t0) * (p.g0 - p.g1 * 0.5 * (t0 + t1));
}

@compute @workgroup_size(16, 16, 1)
fn finish(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    let r = gid.y;
    if c >= p.width || r >= p.height {
        return;
    }
    // (top - r) mod mv in unsigned arithmetic: WGSL defines `%` of a
    // negative i32, but GLSL (wgpu's GL backend) leaves it undefined, and
    // there the image's lower half read the wrong grid rows. top >= 0.
    let b = (u32(p.top) + p.mv - r % p.mv) % p.mv;
    let a = (c + p.mu - p.half_w) % p.mu;
    var v = real[b * p.mu + a] * p.scale;
    if p.background != 0.0 {
        v += p.background * chord(c, r);
    }
    image[r * p.width + c] = v;
}
