//! The committed C header is what cbindgen generates from src/lib.rs, and every status code it
//! declares has its own description.
//!
//! After changing the API, regenerate it with `SNN_BLESS=1 cargo test -p snn-core-c --test header`.

use std::collections::HashSet;
use std::ffi::CStr;
use std::path::{Path, PathBuf};

fn dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn header_path() -> PathBuf {
    dir().join("include/snn_core.h")
}

fn generate() -> String {
    let config = cbindgen::Config::from_file(dir().join("cbindgen.toml"))
        .expect("snn-core-c/cbindgen.toml is readable");
    // One source file, so no `cargo metadata` run (which would contend with the outer cargo).
    let bindings = cbindgen::Builder::new()
        .with_config(config)
        .with_src(dir().join("src/lib.rs"))
        .generate()
        .expect("cbindgen parses src/lib.rs");
    let mut out = Vec::new();
    bindings.write(&mut out);
    String::from_utf8(out).expect("cbindgen writes UTF-8")
}

#[test]
fn the_committed_header_is_what_cbindgen_generates() {
    let generated = generate();
    let path = header_path();
    if std::env::var_os("SNN_BLESS").is_some() {
        std::fs::write(&path, &generated).unwrap();
        return;
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    if committed != generated {
        let line = committed
            .lines()
            .zip(generated.lines())
            .position(|(a, b)| a != b)
            .unwrap_or_else(|| committed.lines().count().min(generated.lines().count()));
        panic!(
            "{} is not what cbindgen generates from src/lib.rs (first difference at line {}: \
             committed {:?}, generated {:?}); regenerate it with \
             `SNN_BLESS=1 cargo test -p snn-core-c --test header` and commit it",
            rel(&path),
            line + 1,
            committed.lines().nth(line).unwrap_or("<end of file>"),
            generated.lines().nth(line).unwrap_or("<end of file>"),
        );
    }
}

fn rel(p: &Path) -> String {
    p.strip_prefix(dir().join(".."))
        .unwrap_or(p)
        .display()
        .to_string()
}

/// `SNN_STATUS_NAME = CODE,` lines of the header.
fn header_status_codes() -> Vec<(String, i32)> {
    let header = std::fs::read_to_string(header_path()).unwrap();
    header
        .lines()
        .filter_map(|l| {
            let (name, code) = l.trim().strip_suffix(',')?.split_once(" = ")?;
            name.starts_with("SNN_STATUS_")
                .then(|| (name.to_string(), code.parse().unwrap()))
        })
        .collect()
}

#[test]
fn every_status_code_of_the_header_has_its_own_description() {
    let codes = header_status_codes();
    assert!(
        codes.len() > 20,
        "status codes not found in the header: {codes:?}"
    );
    let unknown = describe(-1);
    let mut seen = HashSet::new();
    for (name, code) in &codes {
        let text = describe(*code);
        assert_ne!(text, unknown, "{name} ({code}) has no description");
        assert!(
            seen.insert(text.clone()),
            "{name}: description {text:?} is not unique"
        );
    }
    assert_eq!(describe(0), "ok");
    assert_eq!(describe(1000), unknown);
}

fn describe(code: i32) -> String {
    // SAFETY: snn_status_str returns a static NUL-terminated string for every input.
    unsafe { CStr::from_ptr(snn_core_c::snn_status_str(code)) }
        .to_str()
        .unwrap()
        .to_string()
}
