// FINDDD descriptors (Ramisa et al. 2013), GPU twin of kernels_ref::finddd::finddd_descriptors:
// 13 soft-voted normal-orientation bins in 4 x 4 cells of every region of the grid.
//
// One workgroup per region; each of its 16 cells gets 16 invocations that sum the votes of a
// strided share of the cell's pixels in registers, then a workgroup reduction. This replaces
// the CPU's summed-area tables: in f32 those lose ~0.5 of a vote at 4 MP (totals of 4e6 minus
// totals of 4e6), and 13 of them would not fit one storage binding; per-cell sums of at most a
// few hundred votes stay within ~1e-7. The cost is that overlapping regions read a pixel once
// each (4 times at half overlap), cheap next to the 13 dot products per read.

#import float_bits

struct Params {
    width: u32,
    height: u32,
    region_px: u32,
    stride_px: u32,
    // Regions per grid row (the grid's x extent).
    regions_x: u32,
    // Grid index of this dispatch's first region, and how many it covers.
    first_region: u32,
    region_count: u32,
    // Workgroups per dispatch row: workgroup_id.y * row_stride + workgroup_id.x is the region
    // (2-D dispatch, one dimension holds at most 65535 workgroups).
    row_stride: u32,
    // Regions with fewer garment pixels are dropped (zeros here; the host skips them).
    min_garment: u32,
    _padding0: u32,
    _padding1: u32,
    _padding2: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> zx: array<f32>;
@group(0) @binding(2) var<storage, read> zy: array<f32>;
// Garment mask, one u32 per pixel (0 = not garment).
@group(0) @binding(3) var<storage, read> garment: array<u32>;
// 208 values per region of this dispatch, layout [cell_y][cell_x][bin], L1-normalised.
@group(0) @binding(4) var<storage, read_write> descriptors: array<f32>;
// Garment pixels per region of this dispatch.
@group(0) @binding(5) var<storage, read_write> garment_counts: array<u32>;

const BINS: u32 = 13u;
const CELLS: u32 = 4u;
const DIMS: u32 = 208u;
const LANES_PER_CELL: u32 = 16u;
const S: f32 = 0.70710678118654752;
// cos 45 degrees: a normal votes for the bins closer than that.
const VOTE_COS: f32 = 0.70710678118654752;
// Same order as kernels_ref::finddd::orientation_bins: equator at 45 k degrees, 45 degrees
// elevation at 90 k degrees, zenith.
const ORIENTATION_BINS = array<vec3<f32>, 13>(
    vec3<f32>(1.0, 0.0, 0.0),
    vec3<f32>(S, S, 0.0),
    vec3<f32>(0.0, 1.0, 0.0),
    vec3<f32>(-S, S, 0.0),
    vec3<f32>(-1.0, 0.0, 0.0),
    vec3<f32>(-S, -S, 0.0),
    vec3<f32>(0.0, -1.0, 0.0),
    vec3<f32>(S, -S, 0.0),
    vec3<f32>(S, 0.0, S),
    vec3<f32>(0.0, S, S),
    vec3<f32>(-S, 0.0, S),
    vec3<f32>(0.0, -S, S),
    vec3<f32>(0.0, 0.0, 1.0),
);

var<workgroup> wg_count: atomic<u32>;
var<workgroup> wg_count_plain: u32;
// Per-invocation bin sums, then per-cell sums, then the region total.
var<workgroup> partial: array<f32, 3328>; // 256 x 13
var<workgroup> cell_sums: array<f32, 208>;
var<workgroup> total: f32;

// Cell edge k (0..=4) along a region side, as the CPU's k * region_px / cells.
fn cell_edge(k: u32) -> u32 {
    return k * params.region_px / CELLS;
}

// Adds pixel i's soft votes (those of its normal (-zx, -zy, 1)/|.|) to acc.
fn add_votes(i: u32, acc: ptr<function, array<f32, 13>>) {
    let gx = zx[i];
    let gy = zy[i];
    if garment[i] == 0u || !(is_finite(gx) && is_finite(gy)) {
        return;
    }
    // Scaled by the largest component first so that steep slopes cannot overflow the square.
    let m = max(max(abs(gx), abs(gy)), 1.0);
    let v = vec3<f32>(-gx / m, -gy / m, 1.0 / m);
    let n = v / length(v);
    var raw: array<f32, 13>;
    var sum = 0.0;
    for (var b = 0u; b < BINS; b++) {
        raw[b] = max(dot(n, ORIENTATION_BINS[b]) - VOTE_COS, 0.0);
        sum += raw[b];
    }
    // sum > 0: every direction of the upper hemisphere is within 45 degrees of a bin.
    for (var b = 0u; b < BINS; b++) {
        (*acc)[b] += raw[b] / sum;
    }
}

@compute @workgroup_size(256)
fn main(
    @builtin(workgroup_id) group: vec3<u32>,
    @builtin(local_invocation_index) lane: u32,
) {
    let local_region = group.y * params.row_stride + group.x;
    // Uniform per workgroup: the whole workgroup leaves together.
    if local_region >= params.region_count {
        return;
    }
    let region = params.first_region + local_region;
    let x0 = (region % params.regions_x) * params.stride_px;
    let y0 = (region / params.regions_x) * params.stride_px;
    let r = params.region_px;

    // Garment pixels of the region.
    if lane == 0u {
        atomicStore(&wg_count, 0u);
    }
    workgroupBarrier();
    var count = 0u;
    for (var j = lane; j < r * r; j += 256u) {
        count += select(0u, 1u, garment[(y0 + j / r) * params.width + x0 + j % r] != 0u);
    }
    atomicAdd(&wg_count, count);
    workgroupBarrier();
    if lane == 0u {
        wg_count_plain = atomicLoad(&wg_count);
    }
    let region_garment = workgroupUniformLoad(&wg_count_plain);
    let out = local_region * DIMS;
    if region_garment < params.min_garment {
        if lane == 0u {
            garment_counts[local_region] = region_garment;
        }
        if lane < DIMS {
            descriptors[out + lane] = 0.0;
        }
        return;
    }

    // Each cell's votes, 16 invocations per cell over strided pixels.
    let cell = lane / LANES_PER_CELL;
    let cx = cell % CELLS;
    let cy = cell / CELLS;
    let xa = x0 + cell_edge(cx);
    let ya = y0 + cell_edge(cy);
    let cw = cell_edge(cx + 1u) - cell_edge(cx);
    let ch = cell_edge(cy + 1u) - cell_edge(cy);
    var acc: array<f32, 13>;
    for (var j = lane % LANES_PER_CELL; j < cw * ch; j += LANES_PER_CELL) {
        add_votes((ya + j / cw) * params.width + xa + j % cw, &acc);
    }
    for (var b = 0u; b < BINS; b++) {
        partial[lane * BINS + b] = acc[b];
    }
    workgroupBarrier();
    if lane < DIMS {
        let c = lane / BINS;
        let b = lane % BINS;
        var s = 0.0;
        for (var k = 0u; k < LANES_PER_CELL; k++) {
            s += partial[(c * LANES_PER_CELL + k) * BINS + b];
        }
        cell_sums[lane] = s;
    }
    workgroupBarrier();
    if lane == 0u {
        var t = 0.0;
        for (var k = 0u; k < DIMS; k++) {
            t += cell_sums[k];
        }
        total = t;
        garment_counts[local_region] = region_garment;
    }
    workgroupBarrier();
    if lane < DIMS {
        descriptors[out + lane] = select(0.0, cell_sums[lane] / total, total > 0.0);
    }
}
