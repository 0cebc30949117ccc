//! Puts mps2-an386's memory.x and device.x on the linker path (the model is embedded by the
//! `hil-firmware-actor` crate).
//!
//! Only with the `mps2` feature: a search path set here reaches every binary that links this
//! library, so a board crate's own memory.x would otherwise race this one.
use std::path::PathBuf;
use std::{env, fs};

fn main() {
    println!("cargo:rerun-if-changed=memory.x");
    if env::var_os("CARGO_FEATURE_MPS2").is_none() {
        return;
    }
    let out = PathBuf::from(env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    let manifest = PathBuf::from(env::var_os("CARGO_MANIFEST_DIR").expect("cargo sets it"));
    fs::copy(manifest.join("memory.x"), out.join("memory.x")).expect("memory.x is readable");
    // cortex-m-rt's `device` feature (embedded-only) includes device.x for the interrupt
    // handlers' weak aliases; the firmware's vectors name DefaultHandler directly, so it is empty.
    fs::write(out.join("device.x"), "").expect("OUT_DIR is writable");
    println!("cargo:rustc-link-search={}", out.display());
}
