// Weighted locality-constrained linear coding with sum pooling and L2 normalisation. GPU twin
// of clothsort::encoding::llc::llc_encode (and llc_code per descriptor).
//
// Pass `encode`: one invocation per descriptor chooses its k atoms (smallest locality key
// scale_j * |x - b_j|^2, ties to the lower atom index, as the CPU's sorted insertion), solves
// (z z^T + beta trace I) w = 1 with z = b - x, normalises w to sum 1, and keeps its k
// (atom, weight) pairs in workgroup memory. The workgroup then sums its 64 descriptors' codes
// per atom into one row of `partials` (no float atomics: each atom's sum is formed by one
// invocation, in descriptor order, so the result is deterministic).
// Pass `pool`: one workgroup adds the rows of `partials` per atom (compensated), takes the
// L2 norm by a tree reduction and writes the normalised code.

#import float_bits
#import squared_distance

struct Params {
    // Descriptors of this dispatch (rows of `descriptors`).
    n: u32,
    // Values per descriptor and per atom.
    dim: u32,
    // Atoms K.
    atoms: u32,
    // Atoms per code k, 1..=MAX_NEIGHBOURS and <= K.
    neighbours: u32,
    // Invocations per dispatch row: descriptor = global_id.y * row_stride + global_id.x.
    row_stride: u32,
    // Rows of `partials` over all dispatches of the frame (what `pool` adds).
    blocks: u32,
    // 1: also write every descriptor's k (atom, weight) pairs to `codes`.
    write_codes: u32,
    // Regularisation relative to the trace.
    beta: f32,
    // 1.0, which the compiler cannot know: multiplying by it keeps drivers from fusing a
    // square into the following addition (the CPU rounds both) and from simplifying the
    // Kahan compensation of `pool` away (Mesa rewrites (a + b) - a to b on SPIR-V without
    // NoContraction, which WGSL cannot ask for).
    one: f32,
    // First row of `partials` this dispatch writes (a frame's descriptors may come in
    // several buffers, as the BSP stage leaves them).
    block_offset: u32,
    // First row of `codes` this dispatch writes, in descriptors.
    row_offset: u32,
    // 1: descriptor i is used only when status[i] <= 1 (the BSP stage's patch status: 0
    // complete, 1 weighted, 2.. skipped).
    use_status: u32,
}

const WORKGROUP: u32 = 64u;
const MAX_NEIGHBOURS: u32 = 8u;
const NO_ATOM: u32 = 0xffffffffu;

// Both passes bind the same layout prefix: `pool` uses bindings 0..2, `encode` all of them
// (the engine binds buffers 1, 2, ... in order, so the pool's are first).
@group(0) @binding(0) var<uniform> params: Params;
// blocks x K: per workgroup, the sum of its descriptors' codes.
@group(0) @binding(1) var<storage, read_write> partials: array<f32>;
// The pooled, L2-normalised code (K values), written by `pool`.
@group(0) @binding(2) var<storage, read_write> pooled: array<f32>;
// K x dim, row-major.
@group(0) @binding(3) var<storage, read> atoms: array<f32>;
// Per-atom factor of the ranking key (1 for plain LLC), the CPU's f64 scale rounded to f32.
@group(0) @binding(4) var<storage, read> scales: array<f32>;
// n x dim, row-major.
@group(0) @binding(5) var<storage, read> descriptors: array<f32>;
// n x k (atom, bitcast weight) pairs, written when params.write_codes == 1; a descriptor
// left out by its status gets k (NO_ATOM, 0) pairs.
@group(0) @binding(6) var<storage, read_write> codes: array<vec2<u32>>;
// u32 per descriptor, read when params.use_status == 1.
@group(0) @binding(7) var<storage, read> status: array<u32>;

var<workgroup> wg_atom: array<u32, 512>; // WORKGROUP * MAX_NEIGHBOURS
var<workgroup> wg_weight: array<f32, 512>;

// Cholesky factor L (lower triangle, row-major 8 x 8) of the k x k matrix `a`. False when a pivot is not positive and finite, as the CPU's `cholesky_solve`.
fn cholesky(a: ptr<function, array<f32, 64>>, l: ptr<function, array<f32, 64>>, k: u32) -> bool {
    for (var col = 0u; col < k; col++) {
        var pivot = (*a)[col * 9u];
        for (var p = 0u; p < col; p++) {
            pivot -= (*l)[col * 8u + p] * (*l)[col * 8u + p];
        }
        if !(pivot > 0.0) || bitcast<u32>(pivot) >= POSITIVE_INFINITY_BITS {
            return false;
        }
        let diagonal = sqrt(pivot);
        (*l)[col * 9u] = diagonal;
        for (var row = col + 1u; row < k; row++) {
            var v = (*a)[row * 8u + col];
            for (var p = 0u; p < col; p++) {
                v -= (*l)[row * 8u + p] * (*l)[col * 8u + p];
            }
            (*l)[row * 8u + col] = v / diagonal;
        }
    }
    return true;
}

// Solves L L^T y = rhs: L y' = rhs, then L^T y = y'.
fn cholesky_solve(l: ptr<function, array<f32, 64>>, rhs: array<f32, 8>, k: u32) -> array<f32, 8> {
    var y = rhs;
    for (var row = 0u; row < k; row++) {
        var v = y[row];
        for (var p = 0u; p < row; p++) {
            v -= (*l)[row * 8u + p] * y[p];
        }
        y[row] = v / (*l)[row * 9u];
    }
    for (var r = 0u; r < k; r++) {
        let row = k - 1u - r;
        var v = y[row];
        for (var p = row + 1u; p < k; p++) {
            v -= (*l)[p * 8u + row] * y[p];
        }
        y[row] = v / (*l)[row * 9u];
    }
    return y;
}

// Computes descriptor i's code into wg_atom / wg_weight[slot0 ..][0 .. k).
fn code_one(i: u32, slot0: u32) {
    let dim = params.dim;
    let k = params.neighbours;
    let x0 = i * dim;
    // The k smallest keys so far, ascending; an equal key goes after the ones there.
    var keys: array<f32, 8>;
    var chosen: array<u32, 8>;
    var count = 0u;
    for (var j = 0u; j < params.atoms; j++) {
        let key = scales[j] * squared_distance(j * dim, x0);
        if count < k || key < keys[k - 1u] {
            var p = min(count, k - 1u);
            while p > 0u && keys[p - 1u] > key {
                keys[p] = keys[p - 1u];
                chosen[p] = chosen[p - 1u];
                p--;
            }
            keys[p] = key;
            chosen[p] = j;
            count = min(count + 1u, k);
        }
    }

    // C = z z^T, z_a = b_a - x, in f32 (see the Rust module's note on precision).
    var c: array<f32, 64>;
    var trace = 0.0;
    for (var a = 0u; a < k; a++) {
        for (var b = 0u; b <= a; b++) {
            let ra = chosen[a] * dim;
            let rb = chosen[b] * dim;
            var dot = 0.0;
            for (var d = 0u; d < dim; d++) {
                let v = descriptors[x0 + d];
                dot += (atoms[ra + d] - v) * (atoms[rb + d] - v);
            }
            c[a * 8u + b] = dot;
            c[b * 8u + a] = dot;
        }
        trace += c[a * 9u];
    }

    var w: array<f32, 8>;
    var l: array<f32, 64>;
    var ok = trace > 0.0;
    if ok {
        let ridge = params.beta * trace;
        for (var a = 0u; a < k; a++) {
            c[a * 9u] += ridge;
        }
        ok = cholesky(&c, &l, k);
    }
    if ok {
        var ones: array<f32, 8>;
        for (var a = 0u; a < k; a++) {
            ones[a] = 1.0;
        }
        w = cholesky_solve(&l, ones, k);
        var sum = 0.0;
        for (var a = 0u; a < k; a++) {
            sum += w[a];
        }
        ok = sum != 0.0 && (bitcast<u32>(abs(sum)) < POSITIVE_INFINITY_BITS);
        if ok {
            for (var a = 0u; a < k; a++) {
                w[a] /= sum;
            }
        }
    }
    // x equal to all its atoms (duplicated atoms), or a failed factorisation: the CPU's
    // symmetric combination.
    if !ok {
        for (var a = 0u; a < k; a++) {
            w[a] = 1.0 / f32(k);
        }
    }
    for (var a = 0u; a < k; a++) {
        wg_atom[slot0 + a] = chosen[a];
        wg_weight[slot0 + a] = w[a];
        if params.write_codes == 1u {
            codes[(params.row_offset + i) * k + a] = vec2<u32>(chosen[a], bitcast<u32>(w[a]));
        }
    }
}

@compute @workgroup_size(64)
fn encode(
    @builtin(global_invocation_id) global_id: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = global_id.y * params.row_stride + global_id.x;
    // Never true (n < 2^32 - 1): keeps `pooled` in this pass's layout, so that both passes
    // take the same bindings.
    if params.n == NO_ATOM {
        pooled[0] = 0.0;
    }
    let slot0 = lid * MAX_NEIGHBOURS;
    for (var s = 0u; s < MAX_NEIGHBOURS; s++) {
        wg_atom[slot0 + s] = NO_ATOM;
    }
    if i < params.n {
        if params.use_status == 0u || status[i] <= 1u {
            code_one(i, slot0);
        } else if params.write_codes == 1u {
            for (var a = 0u; a < params.neighbours; a++) {
                codes[(params.row_offset + i) * params.neighbours + a] = vec2<u32>(NO_ATOM, 0u);
            }
        }
    }
    workgroupBarrier();
    // The workgroup's descriptors are i - lid .. i - lid + 63: its block is i / 64.
    let block = i / WORKGROUP;
    if block >= (params.n + WORKGROUP - 1u) / WORKGROUP {
        return;
    }
    let k = params.neighbours;
    for (var j = lid; j < params.atoms; j += WORKGROUP) {
        // Descriptors in order; an atom appears at most once per code.
        var sum = 0.0;
        for (var d = 0u; d < WORKGROUP; d++) {
            for (var s = d * MAX_NEIGHBOURS; s < d * MAX_NEIGHBOURS + k; s++) {
                if wg_atom[s] == j {
                    sum += wg_weight[s];
                }
            }
        }
        partials[(params.block_offset + block) * params.atoms + j] = sum;
    }
}

const POOL_WORKGROUP: u32 = 256u;
var<workgroup> wg_square: array<f32, 256>;

@compute @workgroup_size(256)
fn pool(@builtin(local_invocation_index) lid: u32) {
    let atoms_k = params.atoms;
    var squares = 0.0;
    for (var j = lid; j < atoms_k; j += POOL_WORKGROUP) {
        // Kahan summation over the blocks, in block order.
        var sum = 0.0;
        var compensation = 0.0;
        for (var b = 0u; b < params.blocks; b++) {
            let y = partials[b * atoms_k + j] - compensation;
            let t = (sum + y) * params.one;
            compensation = (t - sum) * params.one - y;
            sum = t;
        }
        pooled[j] = sum;
        squares += sum * sum;
    }
    wg_square[lid] = squares;
    workgroupBarrier();
    for (var half = POOL_WORKGROUP / 2u; half > 0u; half /= 2u) {
        if lid < half {
            wg_square[lid] += wg_square[lid + half];
        }
        workgroupBarrier();
    }
    let norm = sqrt(wg_square[0]);
    let scale = select(0.0, 1.0 / norm, norm > 0.0);
    for (var j = lid; j < atoms_k; j += POOL_WORKGROUP) {
        pooled[j] *= scale;
    }
}
