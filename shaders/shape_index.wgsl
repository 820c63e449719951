// Principal curvatures, shape index and its nine classes of a Monge patch z = f(x, y), one
// pixel at a time. GPU twin of kernels_ref::curvature::principal_curvatures and
// kernels_ref::shape_index::{shape_index, shape_class, shape_index_maps}.
//
// The stage is purely per pixel, so images are seen as flat row-major arrays, one invocation
// per pixel. The host splits images larger than one storage binding into chunks.

#import float_bits

struct Params {
    // Pixels in this chunk (the arrays below hold at least this many).
    pixel_count: u32,
    // Invocations per dispatch row: global_id.y * row_stride + global_id.x is the pixel
    // index (2-D dispatch because one dimension holds at most 65535 workgroups).
    row_stride: u32,
    // |k| below this is flat. The host rounds the f64 tolerance up to the f32 that gives the
    // same `|k| < tolerance` decisions on f32 curvatures as the CPU's f64 comparison.
    planar_tolerance: f32,
    _padding: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> zx: array<f32>;
@group(0) @binding(2) var<storage, read> zy: array<f32>;
@group(0) @binding(3) var<storage, read> zxx: array<f32>;
@group(0) @binding(4) var<storage, read> zxy: array<f32>;
@group(0) @binding(5) var<storage, read> zyy: array<f32>;
@group(0) @binding(6) var<storage, read_write> k1_out: array<f32>;
@group(0) @binding(7) var<storage, read_write> k2_out: array<f32>;
@group(0) @binding(8) var<storage, read_write> shape_index_out: array<f32>;
// Class: 0 = planar or invalid, 1 = cup .. 9 = cap.
@group(0) @binding(9) var<storage, read_write> classes_out: array<u32>;
// Entry point main_in_region only: pixels with 0 here are outside the region of interest and
// get NaN / class 0, as curvature_maps and shape_index_maps give outside their region.
@group(0) @binding(10) var<storage, read> region: array<u32>;

const FRAC_2_PI: f32 = 0.636619772367581343;
// (k1, k2), k1 >= k2, normal pointing up (+z): a bump has both negative.
//
// The CPU computes H +- sqrt(H^2 - K) in f64; in f32 that square root loses half the digits
// near umbilics (H^2 ~ K), which moves the shape index by ~1e-4. Here the shape operator is
// written as the symmetric matrix S = I^(-1/2) II I^(-1/2), whose eigenvalues are the same,
// and the discriminant is hypot((a - c) / 2, b): no cancellation, f32 accurate to a few ulp.
fn principal_curvatures(p: vec2<f32>, hxx: f32, hxy: f32, hyy: f32) -> vec2<f32> {
    let w = sqrt(1.0 + dot(p, p));
    // First fundamental form I = Id + p p^T; I^(-1/2) = Id - p p^T / (w (1 + w)), which has
    // eigenvalue 1 / w along p and 1 across it, and stays well defined at p = 0.
    let c = 1.0 / (w * (1.0 + w));
    let m00 = 1.0 - c * p.x * p.x;
    let m01 = -c * p.x * p.y;
    let m11 = 1.0 - c * p.y * p.y;
    // II = Hessian / w; T = Hessian * M, then S = M * T / w.
    let t00 = hxx * m00 + hxy * m01;
    let t01 = hxx * m01 + hxy * m11;
    let t10 = hxy * m00 + hyy * m01;
    let t11 = hxy * m01 + hyy * m11;
    let a = (m00 * t00 + m01 * t10) / w;
    let b = (m00 * t01 + m01 * t11) / w;
    let d = (m01 * t01 + m11 * t11) / w;
    let mean = 0.5 * (a + d);
    let disc = length(vec2<f32>(0.5 * (a - d), b));
    return vec2<f32>(mean + disc, mean - disc);
}

// S = (2/pi) atan2(-(k1 + k2), k1 - k2), from the f32 curvatures exactly as the CPU does.
fn shape_index(k1: f32, k2: f32) -> f32 {
    let y = -(k1 + k2);
    let x = k1 - k2;
    // atan2(0, 0) is undefined in WGSL; the CPU's atan2(-0, 0) = -0 is class 5 like 0.
    if x == 0.0 && y == 0.0 {
        return 0.0;
    }
    return clamp(FRAC_2_PI * atan2(y, x), -1.0, 1.0);
}

// Class 1..9 with edges at +-1/8, +-3/8, +-5/8, +-7/8, closed below. The CPU evaluates
// floor(4 s + 4.5) in f64, where it is exact; in f32 the addition can round across an edge, so
// compare against the edges themselves (all exact in f32).
fn shape_class(s: f32) -> u32 {
    var label = 1u;
    for (var edge = 1u; edge <= 8u; edge++) {
        label += select(0u, 1u, s >= (f32(edge) * 2.0 - 9.0) / 8.0);
    }
    return label;
}

// Writes NaN maps for pixel i, whose class is 0.
fn write_no_value(i: u32) {
    let nan = bitcast<f32>(QUIET_NAN_BITS);
    k1_out[i] = nan;
    k2_out[i] = nan;
    shape_index_out[i] = nan;
}

// Writes k1, k2, S of pixel i and returns its class (0 when planar or non-finite).
fn process_pixel(i: u32) -> u32 {
    let p = vec2<f32>(zx[i], zy[i]);
    let hxx = zxx[i];
    let hxy = zxy[i];
    let hyy = zyy[i];
    // A NaN derivative (no depth there) gives NaN curvatures on the CPU too.
    if !(is_finite(p.x) && is_finite(p.y) && is_finite(hxx) && is_finite(hxy) && is_finite(hyy)) {
        write_no_value(i);
        return 0u;
    }
    let k = principal_curvatures(p, hxx, hxy, hyy);
    k1_out[i] = k.x;
    k2_out[i] = k.y;
    let tolerance = params.planar_tolerance;
    if abs(k.x) < tolerance && abs(k.y) < tolerance {
        shape_index_out[i] = bitcast<f32>(QUIET_NAN_BITS);
        return 0u;
    }
    let s = shape_index(k.x, k.y);
    shape_index_out[i] = s;
    return shape_class(s);
}

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) global_id: vec3<u32>) {
    let i = global_id.y * params.row_stride + global_id.x;
    if i < params.pixel_count {
        classes_out[i] = process_pixel(i);
    }
}

@compute @workgroup_size(256)
fn main_in_region(@builtin(global_invocation_id) global_id: vec3<u32>) {
    let i = global_id.y * params.row_stride + global_id.x;
    if i < params.pixel_count {
        if region[i] == 0u {
            write_no_value(i);
            classes_out[i] = 0u;
        } else {
            classes_out[i] = process_pixel(i);
        }
    }
}
