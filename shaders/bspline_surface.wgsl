// Global least-squares cubic B-spline surface of the height map, GPU twin of
// kernels_ref::bspline_surface::BSplineSurface::{fit_weighted, maps}.
//
// The host runs the small banded Cholesky solves in f64 (the CPU's own code); the shader does
// what touches every pixel:
//   project_rows, project_cols  the projection T = By^T Z Bx as two separable passes: each
//                               x control of each image row gathers its ~4 spacings of
//                               pixels, then each y control gathers its ~4 spacings of rows;
//   eval_rows                   each control row along x at every pixel column (value and
//                               its first and second x derivatives);
//   impute                      the EM re-imputation: pixels without data take the current
//                               fit, and the change is what the next projection sees;
//   eval_maps                   z, zx, zy, zxx, zxy, zyy at every pixel from those rows.
//
// Precision: the least-squares controls near the image edges and corners are supported by
// few pixels with small weights, so the normal equations amplify errors in the projection by
// orders of magnitude there (white-noise heights of 60 mm give corner controls of ~10^4 mm).
// An f32 projection (relative error ~6e-8) then moves the maps by ~4e-5. So the projection is
// computed almost exactly, in a way no compiler rewrite can spoil (error-free transforms such
// as TwoSum do not survive compilers that treat floats as reals):
//   * the basis weights come as b_hi + b_lo with b_hi of 12 significant bits, and each value
//     is split by a bit mask into 12-bit halves v_hi + v_lo: b_hi * v_hi is exact;
//   * each invocation picks a power of two q with (sum of |terms|) < 2^23 q and cuts every
//     exact product into floor(t / q) q, added to `hi` exactly (multiples of q below 2^24 q),
//     and the remainder, added with the small parts b_hi v_lo + b_lo v to `lo` in plain f32.
// Passes hand on (hi, lo) pairs; the host adds the final ones in f64. What is left is ~1e-10
// of the sum of |terms|. The controls come back as (hi, lo) pairs and the height z (also the
// fill) is evaluated the same way; the derivative maps, ~1e-3 of z in size, in plain f32.
//

#import float_bits
struct Params {
    width: u32,
    height: u32,
    // Controls along x and y.
    ncx: u32,
    ncy: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
    _pad3: u32,
}

// The basis at one pixel of one axis: its first control and the weights of its four controls,
// with their first and second derivatives (per mm and per mm^2).
struct AxisEntry {
    first: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
    // The weights as value_hi + value_lo, value_hi of 12 significant bits (~36 in all).
    value_hi: vec4<f32>,
    value_lo: vec4<f32>,
    d1: vec4<f32>,
    d2: vec4<f32>,
}

@group(0) @binding(0) var<uniform> params: Params;

// project_rows: image (width x height) -> per row and x control, (hi, lo).
@group(0) @binding(1) var<storage, read> pr_image: array<f32>;
@group(0) @binding(2) var<storage, read> pr_xbasis: array<AxisEntry>;
// Per x control: the pixel columns [begin, end) whose four controls include it.
@group(0) @binding(3) var<storage, read> pr_xranges: array<vec2<u32>>;
@group(0) @binding(4) var<storage, read_write> pr_rows: array<vec2<f32>>;

// project_cols: rows (height x ncx) -> projection (ncy x ncx), (hi, lo).
@group(0) @binding(1) var<storage, read> pc_rows: array<vec2<f32>>;
@group(0) @binding(2) var<storage, read> pc_ybasis: array<AxisEntry>;
@group(0) @binding(3) var<storage, read> pc_yranges: array<vec2<u32>>;
@group(0) @binding(4) var<storage, read_write> pc_projection: array<vec2<f32>>;

// eval_rows: controls (ncy x ncx) -> per control row and pixel column, (value hi, d/dx,
// d2/dx2, value lo).
// Controls as (hi, lo) pairs of the host's f64 values.
@group(0) @binding(1) var<storage, read> er_controls: array<vec2<f32>>;
@group(0) @binding(2) var<storage, read> er_xbasis: array<AxisEntry>;
@group(0) @binding(3) var<storage, read_write> er_rows: array<vec4<f32>>;

// impute: the fit at pixels without data replaces the current image there; the change goes to
// `delta` (0 elsewhere) and the number of such pixels to `missing`.
@group(0) @binding(1) var<storage, read> im_has_data: array<u32>;
@group(0) @binding(2) var<storage, read> im_ybasis: array<AxisEntry>;
@group(0) @binding(3) var<storage, read> im_rows: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> im_current: array<f32>;
@group(0) @binding(5) var<storage, read_write> im_delta: array<f32>;
@group(0) @binding(6) var<storage, read_write> im_missing: atomic<u32>;

// eval_maps: the six maps, row-major like the image.
@group(0) @binding(1) var<storage, read> em_ybasis: array<AxisEntry>;
@group(0) @binding(2) var<storage, read> em_rows: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> em_z: array<f32>;
@group(0) @binding(4) var<storage, read_write> em_zx: array<f32>;
@group(0) @binding(5) var<storage, read_write> em_zy: array<f32>;
@group(0) @binding(6) var<storage, read_write> em_zxx: array<f32>;
@group(0) @binding(7) var<storage, read_write> em_zxy: array<f32>;
@group(0) @binding(8) var<storage, read_write> em_zyy: array<f32>;

// (q, 1 / q): a power of two with bound < 2^23 q, for a bound > 0 on the sum of |terms|.
fn quantum(bound: f32) -> vec2<f32> {
    // bound < 2^(e - 126) for its biased exponent e; q = 2^(e - 149), biased e - 22.
    let e = i32((bitcast<u32>(bound) >> 23u) & 0xffu);
    let k = clamp(e - 22, 1, 253);
    return vec2<f32>(bitcast<f32>(u32(k) << 23u), bitcast<f32>(u32(254 - k) << 23u));
}

// (hi, lo) of the weights of `entry` dotted with v_hi + v_lo, as accurate as the projection:
// the height map z (and the fill) keeps ~1e-10 of the controls it sums even where they are
// large and cancel, which they do near the image corners.
fn exact_dot(entry: AxisEntry, v_hi: vec4<f32>, v_lo: vec4<f32>) -> vec2<f32> {
    let q = quantum(dot(abs(v_hi), vec4<f32>(1.0)));
    var acc = vec2<f32>(0.0, 0.0);
    for (var i = 0u; i < 4u; i++) {
        acc = accumulate(acc, q, entry.value_hi[i], entry.value_lo[i], v_hi[i]);
        acc.y += (entry.value_hi[i] + entry.value_lo[i]) * v_lo[i];
    }
    return acc;
}

// The four weights of a pixel, rounded to f32.
fn weights(entry: AxisEntry) -> vec4<f32> {
    return entry.value_hi + entry.value_lo;
}

// acc + (b_hi + b_lo) * v with acc = (hi, lo): the exact product b_hi * high_bits(v) is cut
// at q, its multiple of q goes to hi (exactly), the rest to lo.
fn accumulate(acc: vec2<f32>, q: vec2<f32>, b_hi: f32, b_lo: f32, v: f32) -> vec2<f32> {
    let v_hi = high_bits(v);
    let t = b_hi * v_hi;
    let t_hi = floor(t * q.y) * q.x;
    return vec2<f32>(acc.x + t_hi, acc.y + ((t - t_hi) + (b_hi * (v - v_hi) + b_lo * v)));
}

@compute @workgroup_size(16, 16)
fn project_rows(@builtin(global_invocation_id) id: vec3<u32>) {
    let k = id.x;
    let y = id.y;
    if k >= params.ncx || y >= params.height {
        return;
    }
    let range = pr_xranges[k];
    let row = y * params.width;
    var largest = 0.0;
    for (var x = range.x; x < range.y; x++) {
        largest = max(largest, abs(pr_image[row + x]));
    }
    let q = quantum(largest * f32(range.y - range.x)); // every weight is below 1
    var acc = vec2<f32>(0.0, 0.0);
    for (var x = range.x; x < range.y; x++) {
        let entry = pr_xbasis[x];
        let i = k - entry.first;
        acc = accumulate(acc, q, entry.value_hi[i], entry.value_lo[i], pr_image[row + x]);
    }
    pr_rows[y * params.ncx + k] = acc;
}

@compute @workgroup_size(16, 16)
fn project_cols(@builtin(global_invocation_id) id: vec3<u32>) {
    let kx = id.x;
    let ky = id.y;
    if kx >= params.ncx || ky >= params.ncy {
        return;
    }
    let range = pc_yranges[ky];
    var largest = 0.0;
    for (var y = range.x; y < range.y; y++) {
        largest = max(largest, abs(pc_rows[y * params.ncx + kx].x));
    }
    let q = quantum(largest * f32(range.y - range.x));
    var acc = vec2<f32>(0.0, 0.0);
    for (var y = range.x; y < range.y; y++) {
        let entry = pc_ybasis[y];
        let i = ky - entry.first;
        let b_hi = entry.value_hi[i];
        let b_lo = entry.value_lo[i];
        let r = pc_rows[y * params.ncx + kx];
        acc = accumulate(acc, q, b_hi, b_lo, r.x);
        // r.y is at most ~2^-11 of r.x: plain f32 keeps its part to ~2^-35.
        acc.y += (b_hi + b_lo) * r.y;
    }
    pc_projection[ky * params.ncx + kx] = acc;
}

@compute @workgroup_size(16, 16)
fn eval_rows(@builtin(global_invocation_id) id: vec3<u32>) {
    let x = id.x;
    let j = id.y;
    if x >= params.width || j >= params.ncy {
        return;
    }
    let entry = er_xbasis[x];
    let base = j * params.ncx + entry.first;
    let c0 = er_controls[base];
    let c1 = er_controls[base + 1u];
    let c2 = er_controls[base + 2u];
    let c3 = er_controls[base + 3u];
    let c_hi = vec4<f32>(c0.x, c1.x, c2.x, c3.x);
    let c_lo = vec4<f32>(c0.y, c1.y, c2.y, c3.y);
    let value = exact_dot(entry, c_hi, c_lo);
    let d1 = dot(entry.d1, c_hi) + dot(entry.d1, c_lo);
    let d2 = dot(entry.d2, c_hi) + dot(entry.d2, c_lo);
    er_rows[j * params.width + x] = vec4<f32>(value.x, d1, d2, value.y);
}

@compute @workgroup_size(16, 16)
fn impute(@builtin(global_invocation_id) id: vec3<u32>) {
    let x = id.x;
    let y = id.y;
    if x >= params.width || y >= params.height {
        return;
    }
    let i = y * params.width + x;
    if im_has_data[i] != 0u {
        im_delta[i] = 0.0;
        return;
    }
    let entry = im_ybasis[y];
    let w = params.width;
    let column = entry.first * w + x;
    let r0 = im_rows[column];
    let r1 = im_rows[column + w];
    let r2 = im_rows[column + 2u * w];
    let r3 = im_rows[column + 3u * w];
    let fitted = exact_dot(entry, vec4<f32>(r0.x, r1.x, r2.x, r3.x), vec4<f32>(r0.w, r1.w, r2.w, r3.w));
    // fitted.x - current is exact when they are close, the usual case after the first round.
    im_delta[i] = (fitted.x - im_current[i]) + fitted.y;
    im_current[i] = fitted.x + fitted.y;
    atomicAdd(&im_missing, 1u);
}

@compute @workgroup_size(16, 16)
fn eval_maps(@builtin(global_invocation_id) id: vec3<u32>) {
    let x = id.x;
    let y = id.y;
    if x >= params.width || y >= params.height {
        return;
    }
    let entry = em_ybasis[y];
    let w = params.width;
    let column = entry.first * w + x;
    let r0 = em_rows[column];
    let r1 = em_rows[column + w];
    let r2 = em_rows[column + 2u * w];
    let r3 = em_rows[column + 3u * w];
    // Per control row: value (hi + lo), d/dx and d2/dx2 of the row at this column.
    let value_hi = vec4<f32>(r0.x, r1.x, r2.x, r3.x);
    let value_lo = vec4<f32>(r0.w, r1.w, r2.w, r3.w);
    let value = value_hi + value_lo;
    let along_x = vec4<f32>(r0.y, r1.y, r2.y, r3.y);
    let along_xx = vec4<f32>(r0.z, r1.z, r2.z, r3.z);
    let i = y * w + x;
    let b = weights(entry);
    let z = exact_dot(entry, value_hi, value_lo);
    em_z[i] = z.x + z.y;
    em_zx[i] = dot(b, along_x);
    em_zy[i] = dot(entry.d1, value);
    em_zxx[i] = dot(b, along_xx);
    em_zxy[i] = dot(entry.d1, along_x);
    em_zyy[i] = dot(entry.d2, value);
}
