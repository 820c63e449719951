// Height above the table plane of every pixel, GPU twin of
// kernels_ref::plane::height_above_plane: h = z * (n . ray(x, y)) - offset, NaN where the depth
// is not finite.
//
// The CPU evaluates this in f64. In plain f32 the product z * (n . ray) ~ -800 mm and the
// offset ~ -800 mm cancel down to a height of a few mm, leaving the rounding of the product
// (ulp(800) = 6e-5 mm) in the result. Here every rounding that matters is avoided:
//   * the host splits n . ray = r_hi + r_lo, with r_hi = column term + row term, both
//     multiples of one power of two q chosen so that |r_hi| < 4096 q: r_hi has at most 12
//     significant bits and their sum is exact in f32;
//   * the depth is split by a bit mask into z_hi (its 12 leading bits) and z_lo = z - z_hi
//     (the 12 others, exact), so z_hi * r_hi and z_lo * r_hi are exact 24-bit products;
//   * the offset comes as an f32 pair (offset_hi + offset_lo = the f64 offset).
// The large terms then meet in one subtraction of exact values, correctly rounded; what is
// left is the rounding of small terms, ~1e-7 relative to the height plus ~3e-8 mm. A fused
// multiply-add anywhere here only removes roundings (the products that matter are exact).

#import float_bits

struct Params {
    width: u32,
    height: u32,
    offset_hi: f32,
    offset_lo: f32,
}

@group(0) @binding(0) var<uniform> params: Params;
// Depth (mm), row-major, NaN = no reading.
@group(0) @binding(1) var<storage, read> depth: array<f32>;
// Per column x: (n0 (x - cx) / fx rounded to a multiple of q, the remainder).
@group(0) @binding(2) var<storage, read> columns: array<vec2<f32>>;
// Per row y: (n1 (y - cy) / fy + n2 rounded to a multiple of q, the remainder).
@group(0) @binding(3) var<storage, read> rows: array<vec2<f32>>;
// Height (mm) above the plane, NaN where the depth is not finite.
@group(0) @binding(4) var<storage, read_write> height_out: array<f32>;

@compute @workgroup_size(16, 16)
fn main(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x >= params.width || id.y >= params.height {
        return;
    }
    let i = id.y * params.width + id.x;
    let z = depth[i];
    if !is_finite(z) {
        height_out[i] = bitcast<f32>(QUIET_NAN_BITS);
        return;
    }
    let column = columns[id.x];
    let row = rows[id.y];
    let r_hi = column.x + row.x; // exact: multiples of q below 4096 q
    let r_lo = column.y + row.y; // |r_lo| <= q: its rounding is ~1e-11 of r
    let z_hi = high_bits(z);
    let z_lo = z - z_hi; // exact
    let large = z_hi * r_hi - params.offset_hi; // exact product, one rounding of ~h
    let small = (z_lo * r_hi + z * r_lo) - params.offset_lo;
    height_out[i] = large + small;
}
