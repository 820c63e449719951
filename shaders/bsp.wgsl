// BSP local descriptors: the 5 x 5 cubic B-spline patch fitted to each P x P window of the
// height map, GPU twin of kernels_ref::bsp::{PatchOperator::apply, apply_weighted,
// centre_controls} as bsp_descriptors uses them. One workgroup per patch centre.
//
// Heights are fitted relative to the middle of the used heights' range, `ref`: B-splines
// are a partition of unity, so fit(h - ref) = fit(h) - ref and the centred descriptor is the
// same, while f32 sums of ~1e3 terms keep the digits the relief needs.
//
// Complete windows apply the host's f32 copy of the f64 operator (A^T A)^-1 A^T. Windows with
// holes solve the 0/1-weighted normal equations A^T W A x = A^T W z in f32 as the CPU does
// (same refusal rules: too few pixels, Cholesky pivot, control overshoot). Both then refine
// the controls with residuals z - A x taken on the pixels in double-float arithmetic (an f32
// pair, ~44 bits): x += M (z - A x) with M the f32 operator or the f32 Cholesky solve. The
// fixed point is the exact fit whatever M's rounding, so the result matches the CPU's f64 to
// f32 output rounding as long as cond(A^T W A) * 6e-8 < 1 (pivot ratios above ~1e-6).

#import float_bits

struct Params {
    width: u32,
    height: u32,
    patch_size: u32,
    // Patches in this dispatch; workgroup (x, y) is patch y * groups_x + x.
    patch_count: u32,
    groups_x: u32,
    // Smallest used-pixel count the weighted fit accepts (min_valid_fraction and 25, decided
    // on the host exactly as the CPU's f64 comparison decides).
    min_used: u32,
    // 1 = refit incomplete windows with weights, 0 = drop them.
    weighted: u32,
    // Refinement steps of the weighted solve, and of the complete-window operator.
    refine_weighted: u32,
    refine_complete: u32,
    // Refuse when the smallest Cholesky pivot is <= this times the largest diagonal entry.
    min_pivot_ratio: f32,
    // Refuse when a control lies further than overshoot * range + 1 outside the used range.
    max_overshoot: f32,
    // Always 0; see opaque().
    zero_bits: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> heights: array<f32>;
// One u32 per pixel, nonzero = usable.
@group(0) @binding(2) var<storage, read> usable: array<u32>;
// The complete-window operator, pixel-major: 25 weights per window pixel.
@group(0) @binding(3) var<storage, read> operator_weights: array<f32>;
// Per sample position of one axis: the 5 basis values rounded to f32, then their f64
// rounding errors (hi + lo is the f64 value to ~2^-48).
@group(0) @binding(4) var<storage, read> axis: array<f32>;
// (x, y) of each centre of this dispatch.
@group(0) @binding(5) var<storage, read> centres: array<u32>;
// 25 centred controls per patch (control 5 * row_v + col_u).
@group(0) @binding(6) var<storage, read_write> descriptors: array<f32>;
// Per patch: STATUS_* below.
@group(0) @binding(7) var<storage, read_write> status: array<u32>;
// Per patch: smallest pivot / largest diagonal, largest overshoot / allowed slack (weighted
// fits only; 0 otherwise), so that tests can see how close a decision was.
@group(0) @binding(8) var<storage, read_write> margins: array<vec2<f32>>;

const STATUS_COMPLETE: u32 = 0u;
const STATUS_WEIGHTED: u32 = 1u;
const STATUS_OUTSIDE: u32 = 2u;
const STATUS_INCOMPLETE: u32 = 3u;
const STATUS_TOO_FEW: u32 = 4u;
const STATUS_SINGULAR: u32 = 5u;
const STATUS_IMPLAUSIBLE: u32 = 6u;

const WG: u32 = 64u;
const NC: u32 = 25u;
// Per-row partial sums of the weighted fit: 15 of u u^T (upper triangle), 5 of u z.
const ROW_SUMS: u32 = 20u;
// Normal-matrix entries each invocation accumulates: ceil(625 / 64).
const OWNED: u32 = 10u;
const F32_MAX: f32 = 3.40282347e38;

// Reductions: 25 partial sums per invocation, or ROW_SUMS per row of a block of 64 rows.
var<workgroup> scratch: array<f32, 1600>;
var<workgroup> normal: array<f32, 625>;
var<workgroup> rhs: array<f32, 25>;
// The controls (relative to ref) as double-floats: value = controls + controls_lo.
var<workgroup> controls: array<f32, 25>;
var<workgroup> controls_lo: array<f32, 25>;
var<workgroup> correction: array<f32, 25>;
var<workgroup> lo_hi: array<vec2<f32>, 64>;
var<workgroup> used_total: atomic<u32>;
// x0, y0 of the window, or u32 max when it leaves the image.
var<workgroup> window_origin: vec2<u32>;
var<workgroup> shared_count: u32;
var<workgroup> shared_range: vec2<f32>;
var<workgroup> singular: u32;
var<workgroup> min_pivot: f32;

fn pixel_index(origin: vec2<u32>, i: u32, j: u32) -> u32 {
    return (origin.y + j) * params.width + origin.x + i;
}

fn is_used(index: u32) -> bool {
    return usable[index] != 0u && is_finite(heights[index]);
}

fn basis(i: u32, a: u32) -> f32 {
    return axis[i * 10u + a];
}

fn basis_df(i: u32, a: u32) -> vec2<f32> {
    return vec2<f32>(axis[i * 10u + a], axis[i * 10u + 5u + a]);
}

// Double-float arithmetic (value = x + y, |y| <= ulp(x) / 2). Products are made exact by
// splitting factors with a bit mask into 12-bit halves, not with fma or Veltkamp's
// 4097 * a trick: SPIR-V lets drivers fuse or not fuse a * b + c, and with 12-bit halves every
// product is exact either way. Sums use Knuth's two-sum, which has no product to fuse.
//
// Drivers treat float operations without SPIR-V's NoContraction (naga never emits it) as
// real-number algebra: Mesa's NIR, for one, folds (a + b) - a to b, which would zero every
// error term. opaque() hides a value behind an integer xor with a uniform the compiler
// cannot know is 0, so no such rewrite can see through it.
fn opaque(x: f32) -> f32 {
    return bitcast<f32>(bitcast<u32>(x) ^ params.zero_bits);
}

fn two_sum(a: f32, b: f32) -> vec2<f32> {
    let s = opaque(a + b);
    let bb = opaque(s - a);
    let e = opaque(a - opaque(s - bb)) + opaque(b - bb);
    return vec2<f32>(s, e);
}

fn split_high(a: f32) -> f32 {
    return bitcast<f32>(bitcast<u32>(a) & 0xfffff000u);
}

fn two_prod(a: f32, b: f32) -> vec2<f32> {
    let p = opaque(a * b);
    let a1 = split_high(a);
    let a2 = opaque(a - a1);
    let b1 = split_high(b);
    let b2 = opaque(b - b1);
    // Dekker: every partial result below is exact, in this order.
    let e1 = opaque(opaque(a1 * b1) - p);
    let e2 = opaque(e1 + opaque(a1 * b2));
    let e3 = opaque(e2 + opaque(a2 * b1));
    return vec2<f32>(p, e3 + opaque(a2 * b2));
}

fn df_add(a: vec2<f32>, b: vec2<f32>) -> vec2<f32> {
    let s = two_sum(a.x, b.x);
    return two_sum(s.x, opaque(s.y + a.y) + b.y);
}

fn df_mul(a: vec2<f32>, b: vec2<f32>) -> vec2<f32> {
    let p = two_prod(a.x, b.x);
    return two_sum(p.x, p.y + opaque(opaque(a.x * b.y) + opaque(a.y * b.x)));
}

fn control_df(k: u32) -> vec2<f32> {
    return vec2<f32>(controls[k], controls_lo[k]);
}

// controls += delta (one invocation per control).
fn add_to_control(k: u32, delta: f32) {
    let v = df_add(control_df(k), vec2<f32>(delta, 0.0));
    controls[k] = v.x;
    controls_lo[k] = v.y;
}

// The workgroup's sum of each invocation's 25 values `acc`: invocation k < 25 gets sum k.
fn reduce_25(lid: u32, acc: array<f32, 25>) -> f32 {
    for (var k = 0u; k < NC; k++) {
        scratch[lid * NC + k] = acc[k];
    }
    workgroupBarrier();
    var s = 0.0;
    if lid < NC {
        for (var t = 0u; t < WG; t++) {
            s += scratch[t * NC + lid];
        }
    }
    workgroupBarrier();
    return s;
}

// One refinement pass: the residual r = z - ref - A x of the current controls at each pixel
// (every pixel of a complete window, the used ones otherwise), in double-float, then per
// invocation the 25 sums Op r (complete) or A^T W r (weighted), reduced over the workgroup
// into `rhs`. One invocation per window row.
fn residual_pass(lid: u32, origin: vec2<u32>, reference: f32, complete: bool) {
    let p = params.patch_size;
    var acc: array<f32, 25>;
    var acc_df: array<vec2<f32>, 25>;
    for (var j = lid; j < p; j += WG) {
        // The surface along row j: t[a] = sum_b v_j[b] x[5 b + a].
        var t: array<vec2<f32>, 5>;
        for (var a = 0u; a < 5u; a++) {
            var s = vec2<f32>(0.0);
            for (var b = 0u; b < 5u; b++) {
                s = df_add(s, df_mul(basis_df(j, b), control_df(5u * b + a)));
            }
            t[a] = s;
        }
        // Weighted: u r summed along the row, in double-float too, since A^T W r with an f32
        // basis would move the fixed point by cond(A^T W A) * 6e-8 * |r|.
        var ur: array<vec2<f32>, 5>;
        for (var i = 0u; i < p; i++) {
            let index = pixel_index(origin, i, j);
            if complete || is_used(index) {
                var s = two_sum(heights[index], -reference);
                for (var a = 0u; a < 5u; a++) {
                    s = df_add(s, -df_mul(basis_df(i, a), t[a]));
                }
                if complete {
                    let r = s.x + s.y;
                    let k = j * p + i;
                    for (var c = 0u; c < NC; c++) {
                        acc[c] += operator_weights[k * NC + c] * r;
                    }
                } else {
                    for (var a = 0u; a < 5u; a++) {
                        ur[a] = df_add(ur[a], df_mul(basis_df(i, a), s));
                    }
                }
            }
        }
        if !complete {
            for (var b = 0u; b < 5u; b++) {
                let vb = basis_df(j, b);
                for (var a = 0u; a < 5u; a++) {
                    acc_df[5u * b + a] = df_add(acc_df[5u * b + a], df_mul(vb, ur[a]));
                }
            }
        }
    }
    if complete {
        for (var c = 0u; c < NC; c++) {
            acc_df[c] = vec2<f32>(acc[c], 0.0);
        }
    }
    // Near convergence the total is far smaller than the partial sums: add them in
    // double-float too, pairwise over the workgroup.
    for (var half = WG / 2u; half > 0u; half /= 2u) {
        if lid >= half && lid < 2u * half {
            for (var c = 0u; c < NC; c++) {
                scratch[(lid - half) * 50u + 2u * c] = acc_df[c].x;
                scratch[(lid - half) * 50u + 2u * c + 1u] = acc_df[c].y;
            }
        }
        workgroupBarrier();
        if lid < half {
            for (var c = 0u; c < NC; c++) {
                let other = vec2<f32>(scratch[lid * 50u + 2u * c], scratch[lid * 50u + 2u * c + 1u]);
                acc_df[c] = df_add(acc_df[c], other);
            }
        }
        workgroupBarrier();
    }
    if lid == 0u {
        for (var c = 0u; c < NC; c++) {
            rhs[c] = acc_df[c].x + acc_df[c].y;
        }
    }
    workgroupBarrier();
}

// Complete window: controls = Op (z - ref) in f32, then `refine_complete` passes of
// controls += Op r.
fn fit_complete(lid: u32, origin: vec2<u32>, reference: f32) {
    let p = params.patch_size;
    let pixels = p * p;
    var acc: array<f32, 25>;
    for (var k = lid; k < pixels; k += WG) {
        let z = heights[pixel_index(origin, k % p, k / p)] - reference;
        for (var c = 0u; c < NC; c++) {
            acc[c] += operator_weights[k * NC + c] * z;
        }
    }
    let s = reduce_25(lid, acc);
    if lid < NC {
        controls[lid] = s;
        controls_lo[lid] = 0.0;
    }
    workgroupBarrier();
    for (var step = 0u; step < params.refine_complete; step++) {
        residual_pass(lid, origin, reference, true);
        if lid < NC {
            add_to_control(lid, rhs[lid]);
        }
        workgroupBarrier();
    }
}

// A^T W A into `normal` and A^T W (z - ref) into `rhs`, rows of the window in blocks of 64:
// each invocation sums one row's u u^T and u z, then every invocation adds the Kronecker
// products with v_j v_j^T of the normal-matrix entries it owns (about 40 000 multiply-adds a
// patch, as on the CPU).
fn weighted_normal_equations(lid: u32, origin: vec2<u32>, reference: f32) {
    let p = params.patch_size;
    var owned: array<f32, OWNED>;
    var b_acc = 0.0;
    for (var row0 = 0u; row0 < p; row0 += WG) {
        let j = row0 + lid;
        if j < p {
            var sums: array<f32, ROW_SUMS>;
            for (var i = 0u; i < p; i++) {
                let index = pixel_index(origin, i, j);
                if is_used(index) {
                    let z = heights[index] - reference;
                    var n = 0u;
                    for (var a = 0u; a < 5u; a++) {
                        let ua = basis(i, a);
                        for (var c = a; c < 5u; c++) {
                            sums[n] += ua * basis(i, c);
                            n++;
                        }
                        sums[15u + a] += ua * z;
                    }
                }
            }
            for (var n = 0u; n < ROW_SUMS; n++) {
                scratch[lid * ROW_SUMS + n] = sums[n];
            }
        }
        workgroupBarrier();
        let rows = min(WG, p - row0);
        for (var q = 0u; q < OWNED; q++) {
            let e = lid + WG * q;
            if e < NC * NC {
                let r = e / NC;
                let c = e % NC;
                let bv = r / 5u;
                let a = r % 5u;
                let dv = c / 5u;
                let cc = c % 5u;
                // Index of u_a u_cc in the row's upper triangle.
                let lo = min(a, cc);
                let hi = max(a, cc);
                let tri = lo * (11u - lo) / 2u + (hi - lo);
                var s = 0.0;
                for (var t = 0u; t < rows; t++) {
                    let jj = row0 + t;
                    // vv first: the same product for (r, c) and (c, r), so the matrix is
                    // exactly symmetric.
                    let vv = basis(jj, bv) * basis(jj, dv);
                    s += scratch[t * ROW_SUMS + tri] * vv;
                }
                owned[q] += s;
            }
        }
        if lid < NC {
            let bv = lid / 5u;
            let a = lid % 5u;
            for (var t = 0u; t < rows; t++) {
                b_acc += scratch[t * ROW_SUMS + 15u + a] * basis(row0 + t, bv);
            }
        }
        workgroupBarrier();
    }
    for (var q = 0u; q < OWNED; q++) {
        let e = lid + WG * q;
        if e < NC * NC {
            normal[e] = owned[q];
        }
    }
    if lid < NC {
        rhs[lid] = b_acc;
    }
    workgroupBarrier();
}

// In-place Cholesky of `normal` (lower triangle), one column at a time. Sets `singular` when a
// pivot is not positive (faer's failure) and `min_pivot` to the smallest pivot.
fn cholesky(lid: u32) {
    if lid == 0u {
        singular = 0u;
        min_pivot = F32_MAX;
    }
    for (var k = 0u; k < NC; k++) {
        if lid == 0u {
            let d = normal[k * NC + k];
            min_pivot = min(min_pivot, d);
            var root = 1.0;
            if d > 0.0 && is_finite(d) {
                root = sqrt(d);
            } else {
                singular = 1u;
            }
            normal[k * NC + k] = root;
        }
        workgroupBarrier();
        if lid > k && lid < NC {
            normal[lid * NC + k] /= normal[k * NC + k];
        }
        workgroupBarrier();
        for (var e = lid; e < NC * NC; e += WG) {
            let i = e / NC;
            let j = e % NC;
            if j > k && j <= i {
                normal[e] -= normal[i * NC + k] * normal[j * NC + k];
            }
        }
        workgroupBarrier();
    }
}

// Solves L L^T y = rhs into `correction` (one invocation: 25 x 25 is too small to share).
fn cholesky_solve() {
    for (var i = 0u; i < NC; i++) {
        var s = rhs[i];
        for (var k = 0u; k < i; k++) {
            s -= normal[i * NC + k] * correction[k];
        }
        correction[i] = s / normal[i * NC + i];
    }
    for (var ii = 0u; ii < NC; ii++) {
        let i = NC - 1u - ii;
        var s = correction[i];
        for (var k = i + 1u; k < NC; k++) {
            s -= normal[k * NC + i] * correction[k];
        }
        correction[i] = s / normal[i * NC + i];
    }
}

fn write_result(patch_id: u32, code: u32, margin: vec2<f32>) {
    status[patch_id] = code;
    margins[patch_id] = margin;
}

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let patch_id = wid.y * params.groups_x + wid.x;
    if patch_id >= params.patch_count {
        return;
    }
    let p = params.patch_size;
    let half = p / 2u;
    if lid == 0u {
        let cx = centres[2u * patch_id];
        let cy = centres[2u * patch_id + 1u];
        // As cut_window: the window must lie inside the image.
        if cx < half || cy < half || cx + half >= params.width || cy + half >= params.height {
            window_origin = vec2<u32>(0xffffffffu);
        } else {
            window_origin = vec2<u32>(cx - half, cy - half);
        }
        atomicStore(&used_total, 0u);
    }
    let origin = workgroupUniformLoad(&window_origin);
    if origin.x == 0xffffffffu {
        if lid == 0u {
            write_result(patch_id, STATUS_OUTSIDE, vec2<f32>(0.0));
        }
        return;
    }

    // Used pixels and their height range.
    var count = 0u;
    var range = vec2<f32>(F32_MAX, -F32_MAX);
    for (var k = lid; k < p * p; k += WG) {
        let index = pixel_index(origin, k % p, k / p);
        if is_used(index) {
            count++;
            let z = heights[index];
            range = vec2<f32>(min(range.x, z), max(range.y, z));
        }
    }
    atomicAdd(&used_total, count);
    lo_hi[lid] = range;
    workgroupBarrier();
    for (var stride = WG / 2u; stride > 0u; stride /= 2u) {
        if lid < stride {
            let other = lo_hi[lid + stride];
            lo_hi[lid] = vec2<f32>(min(lo_hi[lid].x, other.x), max(lo_hi[lid].y, other.y));
        }
        workgroupBarrier();
    }
    if lid == 0u {
        shared_count = atomicLoad(&used_total);
        shared_range = lo_hi[0];
    }
    let used = workgroupUniformLoad(&shared_count);
    let lh = workgroupUniformLoad(&shared_range);
    let reference = 0.5 * lh.x + 0.5 * lh.y;

    var code = STATUS_COMPLETE;
    var margin = vec2<f32>(0.0);
    if used == p * p {
        fit_complete(lid, origin, reference);
    } else if params.weighted == 0u {
        if lid == 0u {
            write_result(patch_id, STATUS_INCOMPLETE, margin);
        }
        return;
    } else if used < params.min_used {
        if lid == 0u {
            write_result(patch_id, STATUS_TOO_FEW, margin);
        }
        return;
    } else {
        code = STATUS_WEIGHTED;
        weighted_normal_equations(lid, origin, reference);
        var max_diag = 0.0;
        for (var k = 0u; k < NC; k++) {
            max_diag = max(max_diag, normal[k * NC + k]);
        }
        // Everyone has read the diagonal before the factorisation overwrites it.
        workgroupBarrier();
        cholesky(lid);
        let pivot = workgroupUniformLoad(&min_pivot);
        let failed = workgroupUniformLoad(&singular);
        margin.x = pivot / max_diag;
        if failed != 0u || !(pivot > params.min_pivot_ratio * max_diag) {
            if lid == 0u {
                write_result(patch_id, STATUS_SINGULAR, margin);
            }
            return;
        }
        if lid == 0u {
            cholesky_solve();
            for (var k = 0u; k < NC; k++) {
                controls[k] = correction[k];
                controls_lo[k] = 0.0;
            }
        }
        workgroupBarrier();
        for (var step = 0u; step < params.refine_weighted; step++) {
            residual_pass(lid, origin, reference, false);
            if lid == 0u {
                cholesky_solve();
            }
            workgroupBarrier();
            if lid < NC {
                add_to_control(lid, correction[lid]);
            }
            workgroupBarrier();
        }
    }

    if lid == 0u {
        // Plausibility (weighted only), then centring on the controls' mean.
        let lo = lh.x - reference;
        let hi = lh.y - reference;
        let slack = params.max_overshoot * (lh.y - lh.x) + 1.0;
        var plausible = true;
        var excess = 0.0;
        var sum = vec2<f32>(0.0);
        for (var k = 0u; k < NC; k++) {
            let v = controls[k] + controls_lo[k];
            plausible = plausible && is_finite(v) && v >= lo - slack && v <= hi + slack;
            excess = max(excess, max(lo - v, v - hi) / slack);
            sum = df_add(sum, control_df(k));
        }
        let mean = (sum.x + sum.y) / f32(NC);
        if code == STATUS_WEIGHTED {
            margin.y = excess;
            if !plausible {
                code = STATUS_IMPLAUSIBLE;
            }
        }
        for (var k = 0u; k < NC; k++) {
            descriptors[patch_id * NC + k] = (controls[k] - mean) + controls_lo[k];
        }
        write_result(patch_id, code, margin);
    }
}
