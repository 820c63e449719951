// Wrinkle-contour pixels before thinning, GPU twin of kernels_ref::contours::{laplacian,
// zero_crossings} limited to the garment (as contours() does before it thins). One
// invocation per pixel over the image in 16 x 16 tiles; each reads its 4-neighbours.

#import float_bits

struct Params {
    width: u32,
    height: u32,
    // The largest f32 C with C <= min_contrast (f64): for f32 d >= 0, d > C exactly when
    // (d as f64) > min_contrast, the CPU's comparison.
    min_contrast: f32,
    _padding: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> zxx: array<f32>;
@group(0) @binding(2) var<storage, read> zyy: array<f32>;
// Non-zero = in the garment.
@group(0) @binding(3) var<storage, read> garment: array<u32>;
@group(0) @binding(4) var<storage, read_write> contours_out: array<u32>;

// The Laplacian zxx + zyy at pixel i (f32 addition, as the CPU), and whether it is a number.
// A NaN never takes part in a crossing on the CPU (every comparison with it is false).
struct Lap {
    value: f32,
    valid: bool,
}

fn laplacian(i: u32) -> Lap {
    let a = zxx[i];
    let b = zyy[i];
    let sum = a + b;
    return Lap(sum, !(is_nan(a) || is_nan(b) || is_nan(sum)));
}

// kernels_ref's `crossing(a, b)`: the sign changes (0 counts as positive) and the Laplacian
// changes by more than min_contrast. Symmetric in a and b.
fn crossing(a: f32, b: f32) -> bool {
    let sign_change = (a < 0.0) != (b < 0.0);
    return sign_change && abs(a - b) > params.min_contrast;
}

// Whether neighbour j makes a crossing pair with a that marks a: |a| <= |b| when b is right
// of or below a, |a| < |b| when left of or above, so exactly one pixel of a pair is marked.
fn marks(a: f32, j: u32, after: bool) -> bool {
    let b = laplacian(j);
    if !(b.valid && crossing(a, b.value)) {
        return false;
    }
    return select(abs(a) < abs(b.value), abs(a) <= abs(b.value), after);
}

@compute @workgroup_size(16, 16)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let w = params.width;
    let h = params.height;
    if gid.x >= w || gid.y >= h {
        return;
    }
    let i = gid.y * w + gid.x;
    var marked = false;
    let a = laplacian(i);
    if a.valid && garment[i] != 0u {
        // The CPU's order: right, below, then left, above (any of them marks).
        marked = (gid.x + 1u < w && marks(a.value, i + 1u, true))
            || (gid.y + 1u < h && marks(a.value, i + w, true))
            || (gid.x > 0u && marks(a.value, i - 1u, false))
            || (gid.y > 0u && marks(a.value, i - w, false));
    }
    contours_out[i] = select(0u, 1u, marked);
}
