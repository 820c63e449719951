// Hard-assignment bag of features: each descriptor votes for its nearest atom. GPU twin of
// clothsort::encoding::bof::{bof_histogram, bof_encode}.
//
// Pass `count`: one invocation per descriptor finds the nearest atom (the CPU's f32 squared
// distance bit for bit, strict `<` so ties go to the lowest index) and adds 1 to its u32
// count. Pass `normalise`: one workgroup divides the counts by their sum (L1) or their
// Euclidean norm (L2) into f32; no descriptors gives all zeros.

#import float_bits
#import squared_distance

struct Params {
    // Descriptors.
    n: u32,
    // Values per descriptor and per atom.
    dim: u32,
    // Atoms K.
    atoms: u32,
    // Invocations per dispatch row: descriptor = global_id.y * row_stride + global_id.x.
    row_stride: u32,
    // 0: L1, 1: L2.
    norm: u32,
    // 1.0, which the compiler cannot know: `(e * e) * one` keeps a fused multiply-add from
    // absorbing the square into the addition (the CPU rounds both).
    one: f32,
    // 1: descriptor i counts only when status[i] <= 1 (the BSP stage's patch status: 0
    // complete, 1 weighted, 2.. skipped).
    use_status: u32,
    _padding: u32,
}

// `normalise` uses bindings 0..2, `count` all of them (the engine binds buffers 1, 2, ... in
// order, so the shared ones come first).
@group(0) @binding(0) var<uniform> params: Params;
// K counts, zeroed before `count`.
@group(0) @binding(1) var<storage, read_write> counts: array<atomic<u32>>;
// K normalised values, written by `normalise`.
@group(0) @binding(2) var<storage, read_write> normalised: array<f32>;
// K x dim, row-major.
@group(0) @binding(3) var<storage, read> atoms: array<f32>;
// n x dim, row-major.
@group(0) @binding(4) var<storage, read> descriptors: array<f32>;
// u32 per descriptor, read when params.use_status == 1.
@group(0) @binding(5) var<storage, read> status: array<u32>;

@compute @workgroup_size(64)
fn count(@builtin(global_invocation_id) global_id: vec3<u32>) {
    let i = global_id.y * params.row_stride + global_id.x;
    // Never true (n < 2^32 - 1): keeps `normalised` in this pass's layout, so that both
    // passes take the same bindings.
    if params.n == 0xffffffffu {
        normalised[0] = 0.0;
    }
    if i >= params.n || (params.use_status == 1u && status[i] > 1u) {
        return;
    }
    let x0 = i * params.dim;
    // CPU: best = (0, +inf), replaced on a strictly smaller distance.
    var best = 0u;
    var best_distance = bitcast<f32>(POSITIVE_INFINITY_BITS);
    for (var j = 0u; j < params.atoms; j++) {
        let d = squared_distance(j * params.dim, x0);
        if d < best_distance {
            best = j;
            best_distance = d;
        }
    }
    atomicAdd(&counts[best], 1u);
}

const NORMALISE_WORKGROUP: u32 = 256u;
var<workgroup> wg_total: array<u32, 256>;
var<workgroup> wg_square: array<f32, 256>;

@compute @workgroup_size(256)
fn normalise(@builtin(local_invocation_index) lid: u32) {
    var total = 0u;
    var squares = 0.0;
    for (var j = lid; j < params.atoms; j += NORMALISE_WORKGROUP) {
        let c = atomicLoad(&counts[j]);
        total += c;
        squares += f32(c) * f32(c);
    }
    wg_total[lid] = total;
    wg_square[lid] = squares;
    workgroupBarrier();
    for (var half = NORMALISE_WORKGROUP / 2u; half > 0u; half /= 2u) {
        if lid < half {
            wg_total[lid] += wg_total[lid + half];
            wg_square[lid] += wg_square[lid + half];
        }
        workgroupBarrier();
    }
    // L1: the exact count of descriptors; L2: the norm of the counts.
    let divisor = select(f32(wg_total[0]), sqrt(wg_square[0]), params.norm == 1u);
    for (var j = lid; j < params.atoms; j += NORMALISE_WORKGROUP) {
        let c = f32(atomicLoad(&counts[j]));
        normalised[j] = select(0.0, c / divisor, divisor > 0.0);
    }
}
