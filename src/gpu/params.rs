//! Typed kernel parameters: each kernel family's uniform `Params` is declared
//! once in Rust ([`kernel_params!`]), and pipeline creation checks it against
//! the WGSL `struct Params` of the kernel it is dispatched with (naga's
//! reflection: the same field names in the same order, at the same byte
//! offsets, with the same scalar types, and the same size), so a field added
//! on one side only is an error naming both, not silently shifted words.

use super::error::{GpuError, Result};

/// A WGSL scalar a parameter field can be.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ScalarKind {
    U32,
    F32,
}

/// Rust types usable as parameter fields.
pub trait Scalar {
    const KIND: ScalarKind;
}
impl Scalar for u32 {
    const KIND: ScalarKind = ScalarKind::U32;
}
impl Scalar for f32 {
    const KIND: ScalarKind = ScalarKind::F32;
}

/// One field of a parameter struct, as laid out in memory.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Field {
    pub name: &'static str,
    pub offset: usize,
    pub kind: ScalarKind,
}

/// A `#[repr(C)]` uniform block of 4-byte scalars (no padding).
pub trait KernelParams: bytemuck::Pod {
    const NAME: &'static str;
    const FIELDS: &'static [Field];
}

/// Declare a kernel family's `Params`: a `#[repr(C)]` struct of `u32` / `f32`
/// fields named as in the WGSL struct (pads included), Pod, with its layout.
macro_rules! kernel_params {
    ($(#[$m:meta])* pub struct $name:ident { $($f:ident : $t:ty),* $(,)? }) => {
        $(#[$m])*
        #[repr(C)]
        #[derive(Clone, Copy, Debug, Default, PartialEq)]
        pub struct $name {
            $(pub $f: $t),*
        }
        // 4-byte fields only, so `repr(C)` leaves no padding: checked here.
        const _: () = assert!(
            std::mem::size_of::<$name>() == 4 * [$(stringify!($f)),*].len()
                && std::mem::align_of::<$name>() == 4
        );
        // SAFETY: repr(C), every field a 4-byte Pod scalar, no padding (asserted above).
        unsafe impl bytemuck::Zeroable for $name {}
        unsafe impl bytemuck::Pod for $name {}
        impl $crate::gpu::params::KernelParams for $name {
            const NAME: &'static str = stringify!($name);
            const FIELDS: &'static [$crate::gpu::params::Field] = &[$(
                $crate::gpu::params::Field {
                    name: stringify!($f),
                    offset: std::mem::offset_of!($name, $f),
                    kind: <$t as $crate::gpu::params::Scalar>::KIND,
                }
            ),*];
        }
    };
}
pub(crate) use kernel_params;

/// The layout a dispatch uploads, for the check at pipeline creation.
#[derive(Clone, Copy, Debug)]
pub struct ParamsLayout {
    pub name: &'static str,
    pub size: usize,
    pub fields: &'static [Field],
}

impl ParamsLayout {
    pub fn of<P: KernelParams>() -> Self {
        ParamsLayout { name: P::NAME, size: std::mem::size_of::<P>(), fields: P::FIELDS }
    }
}

/// Check `layout` against the uniform at group 0, binding 0 of `module`.
pub fn check_layout(key: &str, module: &naga::Module, layout: &ParamsLayout) -> Result<()> {
    let err = |message: String| GpuError::Shader { kernel: key.to_string(), message };
    let var = module
        .global_variables
        .iter()
        .map(|(_, v)| v)
        .find(|v| {
            v.space == naga::AddressSpace::Uniform && v.binding.as_ref().is_some_and(|b| b.group == 0 && b.binding == 0)
        })
        .ok_or_else(|| err("no uniform Params at @group(0) @binding(0)".into()))?;
    let naga::TypeInner::Struct { members, span } = &module.types[var.ty].inner else {
        return Err(err("the uniform at binding 0 is not a struct".into()));
    };
    let wgsl: Vec<String> = members
        .iter()
        .map(|m| {
            let kind = match module.types[m.ty].inner {
                naga::TypeInner::Scalar(naga::Scalar { kind: naga::ScalarKind::Uint, width: 4 }) => "u32",
                naga::TypeInner::Scalar(naga::Scalar { kind: naga::ScalarKind::Float, width: 4 }) => "f32",
                _ => "other",
            };
            format!("{}: {kind} @ {}", m.name.as_deref().unwrap_or("?"), m.offset)
        })
        .collect();
    let rust: Vec<String> = layout
        .fields
        .iter()
        .map(|f| format!("{}: {} @ {}", f.name, if f.kind == ScalarKind::U32 { "u32" } else { "f32" }, f.offset))
        .collect();
    if wgsl != rust || *span as usize != layout.size {
        return Err(err(format!(
            "WGSL struct Params {{ {} }} ({span} bytes) does not match the Rust {} {{ {} }} ({} bytes)",
            wgsl.join(", "),
            layout.name,
            rust.join(", "),
            layout.size
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    kernel_params! {
        /// A test block.
        pub struct Demo { n: u32, scale: f32, _pad: u32, _pad2: u32 }
    }

    fn module(src: &str) -> naga::Module {
        naga::front::wgsl::parse_str(src).unwrap()
    }

    #[test]
    fn layout_is_the_wgsl_struct_or_an_error_naming_both() {
        assert_eq!(std::mem::size_of::<Demo>(), 16);
        assert_eq!(Demo::FIELDS[1], Field { name: "scale", offset: 4, kind: ScalarKind::F32 });
        let ok = "struct Params { n: u32, scale: f32, _pad: u32, _pad2: u32 }\n\
                  @group(0) @binding(0) var<uniform> p: Params;";
        check_layout("ok", &module(ok), &ParamsLayout::of::<Demo>()).unwrap();
        for bad in [
            "struct Params { n: u32, scale: u32, _pad: u32, _pad2: u32 }",
            "struct Params { scale: f32, n: u32, _pad: u32, _pad2: u32 }",
            "struct Params { n: u32, scale: f32, _pad: u32, _pad2: u32, extra: u32 }",
        ] {
            let src = format!("{bad}\n@group(0) @binding(0) var<uniform> p: Params;");
            let e = check_layout("bad.wgsl", &module(&src), &ParamsLayout::of::<Demo>()).unwrap_err().to_string();
            assert!(e.contains("bad.wgsl") && e.contains("Demo"), "{e}");
        }
        let e = check_layout("none", &module("fn f() {}"), &ParamsLayout::of::<Demo>()).unwrap_err();
        assert!(e.to_string().contains("binding(0)"), "{e}");
    }
}
