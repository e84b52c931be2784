//! Names the cargo profile this build is made with (`build_info.rs`).
//! OUT_DIR is `<target>/[<triple>/]<profile's folder>/build/<package>-<hash>/out`,
//! and a profile's folder is its name (`debug` for `dev`).

fn main() {
    let out = std::env::var("OUT_DIR").unwrap_or_default();
    let folder = std::path::Path::new(&out)
        .ancestors()
        .nth(3)
        .and_then(|p| p.file_name())
        .and_then(|n| n.to_str())
        .filter(|n| {
            !n.is_empty()
                && n.bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
        })
        .unwrap_or("unknown");
    let profile = if folder == "debug" { "dev" } else { folder };
    println!("cargo:rustc-env=ANTICIPATE_CARGO_PROFILE={profile}");
    println!("cargo:rerun-if-changed=build.rs");
}
