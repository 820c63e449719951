// Ridge pixels before thinning, GPU twin of kernels_ref::ridges::{ridge_candidates, ridges}
// (the thresholds; thinning.wgsl thins the result). Purely per pixel: images are flat
// row-major arrays, one invocation per pixel.

#import float_bits

struct Params {
    // Pixels (every array below holds at least this many).
    pixel_count: u32,
    // Invocations per dispatch row: global_id.y * row_stride + global_id.x is the pixel.
    row_stride: u32,
    // candidates: bit c set when class c is allowed. strong_ridges: k2 levels bound.
    class_bits: u32,
    level_count: u32,
    // Per level, the bits of the largest f32 T with T <= thresholds[l] (f64): for f32 v,
    // v > T exactly when (v as f64) > thresholds[l], the CPU's comparison.
    thresholds: array<vec4<u32>, 2>,
}

@group(0) @binding(0) var<uniform> params: Params;

// candidates: shape-index class per pixel, garment mask (non-zero = in), output mask.
@group(0) @binding(1) var<storage, read> classes: array<u32>;
@group(0) @binding(2) var<storage, read> garment: array<u32>;
@group(0) @binding(3) var<storage, read_write> candidates_out: array<u32>;

// strong_ridges: candidates mask, up to six k2 levels (f32 read as bits; unused levels are
// bound to any buffer and ignored), output mask.
@group(0) @binding(1) var<storage, read> candidates: array<u32>;
@group(0) @binding(2) var<storage, read> k2_0: array<u32>;
@group(0) @binding(3) var<storage, read> k2_1: array<u32>;
@group(0) @binding(4) var<storage, read> k2_2: array<u32>;
@group(0) @binding(5) var<storage, read> k2_3: array<u32>;
@group(0) @binding(6) var<storage, read> k2_4: array<u32>;
@group(0) @binding(7) var<storage, read> k2_5: array<u32>;
@group(0) @binding(8) var<storage, read_write> ridges_out: array<u32>;

const SIGN_BIT: u32 = 0x80000000u;

// An f32 (by its bits) mapped to a u32 that orders like the value; -0 and +0 map alike.
// Comparing bits rather than floats is exact whatever the shader compiler assumes about
// NaN, infinities or subnormals (a subnormal k2 is not flushed to zero here).
fn ordered(bits: u32) -> u32 {
    if (bits & SIGN_BIT) != 0u {
        if (bits & ~SIGN_BIT) == 0u {
            return SIGN_BIT;
        }
        return ~bits;
    }
    return bits | SIGN_BIT;
}

// kernels_ref::ridges::is_strong_ridge: -k2 > threshold, never for NaN.
fn is_strong(k2_bits: u32, threshold_bits: u32) -> bool {
    if is_nan_bits(k2_bits) {
        return false;
    }
    return ordered(k2_bits ^ SIGN_BIT) > ordered(threshold_bits);
}

fn threshold(level: u32) -> u32 {
    return params.thresholds[level / 4u][level % 4u];
}

@compute @workgroup_size(256)
fn candidates_pass(@builtin(global_invocation_id) global_id: vec3<u32>) {
    let i = global_id.y * params.row_stride + global_id.x;
    if i >= params.pixel_count {
        return;
    }
    let c = classes[i];
    let allowed = c < 32u && ((params.class_bits >> c) & 1u) != 0u;
    candidates_out[i] = select(0u, 1u, allowed && garment[i] != 0u);
}

@compute @workgroup_size(256)
fn strong_ridges(@builtin(global_invocation_id) global_id: vec3<u32>) {
    let i = global_id.y * params.row_stride + global_id.x;
    if i >= params.pixel_count {
        return;
    }
    let n = params.level_count;
    var strong = false;
    if candidates[i] != 0u {
        strong = (n > 0u && is_strong(k2_0[i], threshold(0u)))
            || (n > 1u && is_strong(k2_1[i], threshold(1u)))
            || (n > 2u && is_strong(k2_2[i], threshold(2u)))
            || (n > 3u && is_strong(k2_3[i], threshold(3u)))
            || (n > 4u && is_strong(k2_4[i], threshold(4u)))
            || (n > 5u && is_strong(k2_5[i], threshold(5u)));
    }
    ridges_out[i] = select(0u, 1u, strong);
}
