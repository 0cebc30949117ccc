//! Puts memory.x on the linker path and copies the model chosen by `SNN_MODEL` into OUT_DIR.
//!
//! With the `embedded-only` feature it also writes `model_dims.rs`, the workspace capacities that
//! model needs, and refuses to build with a model the firmware could not run.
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
    if env::var_os("CARGO_FEATURE_EMBEDDED_ONLY").is_some() {
        let bytes = fs::read(&model).expect("just copied");
        let buf = snn_core::AlignedBuf::new(&bytes);
        let m = buf
            .model()
            .unwrap_or_else(|e| panic!("SNN_MODEL={}: {e}", model.display()));
        snn_core::FixedActor::new(&m)
            .unwrap_or_else(|e| panic!("SNN_MODEL={}: {e}", model.display()));
        let dims = format!(
            "/// State words the embedded model needs.\npub const STATE: usize = {};\n\
             /// Widest population of the embedded model.\npub const WIDTH: usize = {};\n",
            m.state_words(),
            m.max_width()
        );
        fs::write(out.join("model_dims.rs"), dims).expect("OUT_DIR is writable");
    }
    println!("cargo:rerun-if-env-changed=SNN_MODEL");
    println!("cargo:rerun-if-changed={}", model.display());
}
