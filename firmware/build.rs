//! Puts memory.x and device.x on the linker path (the model is embedded by the
//! `hil-firmware-actor` crate).
use std::path::PathBuf;
use std::{env, fs};

fn main() {
    let out = PathBuf::from(env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    let manifest = PathBuf::from(env::var_os("CARGO_MANIFEST_DIR").expect("cargo sets it"));
    fs::copy(manifest.join("memory.x"), out.join("memory.x")).expect("memory.x is readable");
    // cortex-m-rt's `device` feature (embedded-only) includes device.x for the interrupt
    // handlers' weak aliases; the firmware's vectors name DefaultHandler directly, so it is empty.
    fs::write(out.join("device.x"), "").expect("OUT_DIR is writable");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");
}
