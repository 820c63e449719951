// 58-bin local binary pattern counts of one pyramid level inside its mask. GPU twin of
// kernels_ref::lbp::{lbp_code, lbp_bin, lbp_histogram}.
//
// One invocation per pixel; each workgroup counts into workgroup memory and adds its non-zero
// bins to the level's 58 global counts, so the global atomics see one add per bin and
// workgroup rather than one per pixel.

#import float_bits

struct Params {
    width: u32,
    height: u32,
    // This level's first bin in the counts buffer (58 * (level - first_level)).
    bin_offset: u32,
    // LbpParams::tolerance_mm: a bit is set when `neighbour > centre + tolerance_mm`.
    tolerance_mm: f32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> image: array<f32>;
@group(0) @binding(2) var<storage, read> mask: array<u32>;
@group(0) @binding(3) var<storage, read_write> counts: array<atomic<u32>>;

const LBP_BINS: u32 = 58u;
const FLAT_BIN: u32 = 56u;
const NON_UNIFORM_BIN: u32 = 57u;

var<workgroup> local_counts: array<atomic<u32>, LBP_BINS>;

// The CPU's `neighbour > centre + tolerance_mm` with the threshold `centre + tolerance_mm`
// computed once (one f32 addition, as on the CPU): false when the neighbour or the centre is
// NaN. The explicit tests keep that true on drivers that assume no NaN.
fn greater(neighbour: f32, centre_is_nan: bool, threshold: f32) -> bool {
    return !is_nan(neighbour) && !centre_is_nan && neighbour > threshold;
}

// Code of an interior pixel: bits 0..7 for E, SE, S, SW, W, NW, N, NE (y down).
fn lbp_code(x: u32, y: u32) -> u32 {
    let w = params.width;
    let i = y * w + x;
    let nan = is_nan(image[i]);
    let threshold = image[i] + params.tolerance_mm;
    var code = 0u;
    code |= select(0u, 1u, greater(image[i + 1u], nan, threshold));
    code |= select(0u, 2u, greater(image[i + w + 1u], nan, threshold));
    code |= select(0u, 4u, greater(image[i + w], nan, threshold));
    code |= select(0u, 8u, greater(image[i + w - 1u], nan, threshold));
    code |= select(0u, 16u, greater(image[i - 1u], nan, threshold));
    code |= select(0u, 32u, greater(image[i - w - 1u], nan, threshold));
    code |= select(0u, 64u, greater(image[i - w], nan, threshold));
    code |= select(0u, 128u, greater(image[i - w + 1u], nan, threshold));
    return code;
}

// kernels_ref::lbp's bin_of: a uniform code (one circular run of j ones starting at bit i)
// goes to 7 i + j - 1; 0x00 and 0xFF to 56; the rest to 57. The conformance tests check all
// 256 codes against lbp_bin_table.
fn lbp_bin(code: u32) -> u32 {
    if code == 0u || code == 0xffu {
        return FLAT_BIN;
    }
    let rotated = ((code << 1u) | (code >> 7u)) & 0xffu;
    let starts = code & ~rotated;
    if countOneBits(starts) != 1u {
        return NON_UNIFORM_BIN;
    }
    return firstTrailingBit(starts) * 7u + countOneBits(code) - 1u;
}

@compute @workgroup_size(16, 16)
fn lbp_counts(
    @builtin(global_invocation_id) global_id: vec3<u32>,
    @builtin(local_invocation_index) local_index: u32,
) {
    let x = global_id.x;
    let y = global_id.y;
    // The 1-pixel border has no code.
    let interior = x >= 1u && y >= 1u && x + 1u < params.width && y + 1u < params.height;
    if interior && mask[y * params.width + x] != 0u {
        atomicAdd(&local_counts[lbp_bin(lbp_code(x, y))], 1u);
    }
    workgroupBarrier();
    if local_index < LBP_BINS {
        let n = atomicLoad(&local_counts[local_index]);
        if n > 0u {
            atomicAdd(&counts[params.bin_offset + local_index], n);
        }
    }
}
