// The hardware trilinear filter's weight precision (fvr_gpu::filter): a
// linear ramp texture (texel (x, y, z) holds x, y, z and x + y + z, exact in
// f16) sampled at given points; a filter with exact weights returns each
// point's own coordinates, so what differs is the weights' error.

@group(0) @binding(0) var ramp: texture_3d<f32>;
@group(0) @binding(1) var lin: sampler;
// Sample points in texel coordinates (xyz; w unused).
@group(0) @binding(2) var<storage, read> points: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> values: array<vec4<f32>>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    if gid.x >= arrayLength(&points) {
        return;
    }
    let size = vec3<f32>(textureDimensions(ramp));
    values[gid.x] = textureSampleLevel(ramp, lin, (points[gid.x].xyz + 0.5) / size, 0.0);
}
