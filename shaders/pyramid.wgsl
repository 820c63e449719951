// One level of the Gaussian pyramid (Burt & Adelson 5-tap kernel, a = 0.375) and the matching
// mask subsampling. GPU twin of kernels_ref::pyramid::{reduce, reduce_mask}.
//
// One invocation per output pixel. `reduce` fuses the CPU's two passes: it computes the five
// horizontal sums of the rows it needs (exactly the CPU's intermediate values) and then their
// vertical sum, so the output is bit-identical to the CPU's, which the LBP codes of the next
// stage need (they compare neighbours).
//
// Both entries see the source and destination as u32 (f32 bits for `reduce`, 0/1 for masks) so
// that each binding has one declaration.

#import float_bits

struct Params {
    src_width: u32,
    src_height: u32,
    dst_width: u32,
    dst_height: u32,
    // Always 0, unknown to the compiler: see `opaque`.
    opaque_zero: u32,
    _padding0: u32,
    _padding1: u32,
    _padding2: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> src: array<u32>;
@group(0) @binding(2) var<storage, read_write> dst: array<u32>;

// `v` itself, through a value the compiler cannot see: it stops the compiler from fusing a
// product into the next addition (FMA contraction, allowed in SPIR-V without NoContraction)
// or reassociating the sums, either of which would round differently from the CPU.
fn opaque(v: f32) -> f32 {
    return bitcast<f32>(bitcast<u32>(v) ^ params.opaque_zero);
}

// The CPU's `acc = 0.0; for k { acc += w[k] * v[k] }` with taps [1/16, 1/4, 3/8, 1/4, 1/16]:
// every product and partial sum rounded once, in the same order (IEEE f32 add and multiply are
// correctly rounded in Vulkan; only subnormals may differ, where a GPU flushes them).
fn blur5(v0: f32, v1: f32, v2: f32, v3: f32, v4: f32) -> f32 {
    var acc = opaque(0.0);
    acc = opaque(acc + opaque(0.0625 * v0));
    acc = opaque(acc + opaque(0.25 * v1));
    acc = opaque(acc + opaque(0.375 * v2));
    acc = opaque(acc + opaque(0.25 * v3));
    acc = opaque(acc + opaque(0.0625 * v4));
    return acc;
}

// Mirror index i into 0..n without repeating the edge, folding by the period 2 (n - 1) so that
// tiny n work (kernels_ref::pyramid::reflect).
fn reflect(i: i32, n: i32) -> u32 {
    if n <= 1 {
        return 0u;
    }
    let period = 2 * (n - 1);
    var m = i % period;
    if m < 0 {
        m += period;
    }
    if m >= n {
        return u32(period - m);
    }
    return u32(m);
}

@compute @workgroup_size(16, 16)
fn reduce(@builtin(global_invocation_id) global_id: vec3<u32>) {
    let ox = global_id.x;
    let oy = global_id.y;
    if ox >= params.dst_width || oy >= params.dst_height {
        return;
    }
    let w = i32(params.src_width);
    let h = i32(params.src_height);
    let x = 2 * i32(ox);
    let y = 2 * i32(oy);
    let c0 = reflect(x - 2, w);
    let c1 = reflect(x - 1, w);
    let c2 = reflect(x, w);
    let c3 = reflect(x + 1, w);
    let c4 = reflect(x + 2, w);
    var any_nan = false;
    var rows: array<f32, 5>;
    for (var k = 0; k < 5; k++) {
        let base = reflect(y + k - 2, h) * params.src_width;
        let b0 = src[base + c0];
        let b1 = src[base + c1];
        let b2 = src[base + c2];
        let b3 = src[base + c3];
        let b4 = src[base + c4];
        any_nan = any_nan || is_nan_bits(b0) || is_nan_bits(b1) || is_nan_bits(b2)
            || is_nan_bits(b3) || is_nan_bits(b4);
        rows[k] = blur5(bitcast<f32>(b0), bitcast<f32>(b1), bitcast<f32>(b2), bitcast<f32>(b3),
            bitcast<f32>(b4));
    }
    var bits = bitcast<u32>(blur5(rows[0], rows[1], rows[2], rows[3], rows[4]));
    // A NaN tap makes the CPU's sum NaN (no depth there stays no depth).
    if any_nan {
        bits = QUIET_NAN_BITS;
    }
    dst[oy * params.dst_width + ox] = bits;
}

// out(x, y) = mask(2x, 2y), as 0/1.
@compute @workgroup_size(16, 16)
fn reduce_mask(@builtin(global_invocation_id) global_id: vec3<u32>) {
    let ox = global_id.x;
    let oy = global_id.y;
    if ox >= params.dst_width || oy >= params.dst_height {
        return;
    }
    let m = src[2u * oy * params.src_width + 2u * ox];
    dst[oy * params.dst_width + ox] = select(0u, 1u, m != 0u);
}
