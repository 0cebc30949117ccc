//! Puts memory.x on the linker path and copies the model chosen by `SNN_MODEL` into OUT_DIR.
use std::path::PathBuf;
use std::{env, fs};

fn main() {
    let out = PathBuf::from(env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    let manifest = PathBuf::from(env::var_os("CARGO_MANIFEST_DIR").expect("cargo sets it"));
    fs::copy(manifest.join("memory.x"), out.join("memory.x")).expect("memory.x is readable");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");

    // Relative paths are taken from the firmware directory, where `cargo build` runs.
    let model = env::var_os("SNN_MODEL")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("../snn-core/tests/golden/lif_i16.snn"));
    let model = if model.is_absolute() {
        model
    } else {
        manifest.join(model)
    };
    fs::copy(&model, out.join("model.snn"))
        .unwrap_or_else(|e| panic!("SNN_MODEL={}: {e}", model.display()));
    println!("cargo:rerun-if-env-changed=SNN_MODEL");
    println!("cargo:rerun-if-changed={}", model.display());
}
