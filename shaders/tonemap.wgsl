// Tone-map pass of the GPU frame (fvr-gpu): projection values to display
// colours in an rgba8unorm storage texture the viewer draws directly.
//
// It follows fvr_core::tonemap::ToneMap: t = clamp((v - lo) / (hi - lo), 0, 1)
// (NaN to 0), t^(1/gamma), then the colormap's table of 256 RGBA entries at
// t = i/255, linearly interpolated. The coefficients come from
// ToneMap::coefficients (f64 on the CPU): v - lo first, so a narrow window
// far from zero does not cancel, and a power-of-two prescale for windows too
// wide for an f32 reciprocal.

struct ToneParams {
    prescale: f32,
    lo: f32,
    inv_range: f32,
    inv_gamma: f32,
    width: u32,
    height: u32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> p: ToneParams;
@group(0) @binding(1) var<storage, read> image: array<f32>;
@group(0) @binding(2) var<storage, read> lut: array<vec4<f32>, 256>;
@group(0) @binding(3) var out: texture_storage_2d<rgba8unorm, write>;

// NaN by its bits: `v != v` may be folded away by a fast-math compiler.
fn is_nan(v: f32) -> bool {
    return (bitcast<u32>(v) & 0x7fffffffu) > 0x7f800000u;
}

@compute @workgroup_size(16, 16, 1)
fn tonemap(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    let r = gid.y;
    if c >= p.width || r >= p.height {
        return;
    }
    let v = image[r * p.width + c];
    var t = 0.0;
    if !is_nan(v) {
        t = clamp((v * p.prescale - p.lo) * p.inv_range, 0.0, 1.0);
        if p.inv_gamma != 1.0 && t > 0.0 {
            t = pow(t, p.inv_gamma);
        }
    }
    let x = t * 255.0;
    let i = min(u32(floor(x)), 254u);
    let f = x - f32(i);
    let rgb = mix(lut[i].xyz, lut[i + 1u].xyz, f);
    textureStore(out, vec2<u32>(c, r), vec4<f32>(rgb, 1.0));
}
