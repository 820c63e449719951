// The nearest-atom distance of bof.wgsl and llc.wgsl. The importer declares `params.dim`,
// `params.one` (1.0, unknown to the compiler) and the f32 arrays `atoms` and `descriptors`.

// The CPU's squared_distance bit for bit: 8 lanes over whole blocks of 8, a sequential tail,
// then the lanes summed in order and the tail added.
fn squared_distance(a0: u32, x0: u32) -> f32 {
    let dim = params.dim;
    var l0 = 0.0; var l1 = 0.0; var l2 = 0.0; var l3 = 0.0;
    var l4 = 0.0; var l5 = 0.0; var l6 = 0.0; var l7 = 0.0;
    var d = 0u;
    for (; d + 8u <= dim; d += 8u) {
        let e0 = atoms[a0 + d] - descriptors[x0 + d];
        let e1 = atoms[a0 + d + 1u] - descriptors[x0 + d + 1u];
        let e2 = atoms[a0 + d + 2u] - descriptors[x0 + d + 2u];
        let e3 = atoms[a0 + d + 3u] - descriptors[x0 + d + 3u];
        let e4 = atoms[a0 + d + 4u] - descriptors[x0 + d + 4u];
        let e5 = atoms[a0 + d + 5u] - descriptors[x0 + d + 5u];
        let e6 = atoms[a0 + d + 6u] - descriptors[x0 + d + 6u];
        let e7 = atoms[a0 + d + 7u] - descriptors[x0 + d + 7u];
        // (e * e) * one: a fused multiply-add can only absorb the exact `* one`, so each
        // square is rounded before it is added, as on the CPU.
        let one = params.one;
        l0 += (e0 * e0) * one; l1 += (e1 * e1) * one; l2 += (e2 * e2) * one;
        l3 += (e3 * e3) * one; l4 += (e4 * e4) * one; l5 += (e5 * e5) * one;
        l6 += (e6 * e6) * one; l7 += (e7 * e7) * one;
    }
    var tail = 0.0;
    for (; d < dim; d++) {
        let e = atoms[a0 + d] - descriptors[x0 + d];
        tail += (e * e) * params.one;
    }
    return ((((((((l0 + l1) + l2) + l3) + l4) + l5) + l6) + l7) + tail);
}
