//! Test support: a host struct that the engine uploads must lay out as the WGSL type it
//! fills. The bind-group layouts come from the shaders themselves; the uniform blocks and
//! per-item structs are the one thing written twice, so each is checked against the WGSL
//! (parsed by naga) by [`wgsl_layout_test!`].

use super::Shader;
use naga::TypeInner;

/// `(name, offset)` of the members of the struct that the global `global` of `shader` holds
/// (or holds an array of), leaving out padding (members named `_...`), and its size: the
/// struct's span, or the array's stride.
pub(crate) fn wgsl_members(shader: &Shader, global: &str) -> (Vec<(String, usize)>, usize) {
    let module = naga::front::wgsl::parse_str(shader.source)
        .unwrap_or_else(|e| panic!("{}: {}", shader.name, e.emit_to_string(shader.source)));
    let (_, variable) = module
        .global_variables
        .iter()
        .find(|(_, v)| v.name.as_deref() == Some(global))
        .unwrap_or_else(|| panic!("{}: no global `{global}`", shader.name));
    let (ty, size) = match module.types[variable.ty].inner {
        TypeInner::Array { base, stride, .. } => (base, Some(stride)),
        _ => (variable.ty, None),
    };
    let TypeInner::Struct { ref members, span } = module.types[ty].inner else {
        panic!("{}: `{global}` is not a struct or an array of structs", shader.name);
    };
    let named = members
        .iter()
        .filter_map(|m| m.name.as_ref().map(|name| (name, m.offset)))
        .filter(|(name, _)| !name.starts_with('_'))
        .map(|(name, offset)| (name.clone(), offset as usize))
        .collect();
    (named, size.unwrap_or(span) as usize)
}

/// A `#[test]` named `$test` asserting that the host struct `$ty`, whose fields other than
/// padding are listed, lays out as the WGSL type of `$global` in `$shader`: the same members
/// in the same order at the same offsets, and the same size.
macro_rules! wgsl_layout_test {
    ($test:ident: $shader:expr, $global:literal, $ty:ty { $($field:ident),+ $(,)? }) => {
        #[test]
        fn $test() {
            let host: Vec<(String, usize)> =
                vec![$((stringify!($field).to_string(), std::mem::offset_of!($ty, $field))),+];
            let (wgsl, wgsl_size) = $crate::gpu::wgsl_layout::wgsl_members(&$shader, $global);
            let what =
                format!("{} against `{}` of {}.wgsl", stringify!($ty), $global, $shader.name);
            assert_eq!(host, wgsl, "{what}");
            assert_eq!(std::mem::size_of::<$ty>(), wgsl_size, "size of {}", stringify!($ty));
        }
    };
}
pub(crate) use wgsl_layout_test;
