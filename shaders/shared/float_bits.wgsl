// Floats tested and built by their bits. Shader compilers may assume floats are never NaN or
// infinite (and fold `v != v` to false), so every test here reads the bits instead.

const F32_EXPONENT_MASK: u32 = 0x7f800000u;
// +infinity; every larger pattern without the sign bit is a NaN.
const POSITIVE_INFINITY_BITS: u32 = 0x7f800000u;
const QUIET_NAN_BITS: u32 = 0x7fc00000u;
// Keeps the sign, the exponent and the 11 leading stored mantissa bits: 12 significant bits.
const HIGH_BITS_MASK: u32 = 0xfffff000u;

fn is_finite(v: f32) -> bool {
    return (bitcast<u32>(v) & F32_EXPONENT_MASK) != F32_EXPONENT_MASK;
}

fn is_nan_bits(bits: u32) -> bool {
    return (bits & 0x7fffffffu) > POSITIVE_INFINITY_BITS;
}

fn is_nan(v: f32) -> bool {
    return is_nan_bits(bitcast<u32>(v));
}

// The 12 leading significant bits of v; v - high_bits(v) is exact and has at most 12 more.
fn high_bits(v: f32) -> f32 {
    return bitcast<f32>(bitcast<u32>(v) & HIGH_BITS_MASK);
}
