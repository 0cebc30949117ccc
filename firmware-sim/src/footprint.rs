//! Flash and RAM footprint of a firmware ELF, by section.

use object::{Object, ObjectSection};
use std::path::Path;

/// Section sizes in bytes (`.text` includes the vector table, as `size` counts it).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Footprint {
    /// Code and vector table (flash).
    pub text: u64,
    /// Constants, including an embedded model (flash).
    pub rodata: u64,
    /// Initialised data (flash image, copied to RAM).
    pub data: u64,
    /// Zero-initialised RAM.
    pub bss: u64,
}

impl Footprint {
    /// Flash bytes: code, constants and the initial image of `.data`.
    pub fn flash(&self) -> u64 {
        self.text + self.rodata + self.data
    }

    /// Static RAM bytes (the stack comes on top).
    pub fn ram(&self) -> u64 {
        self.data + self.bss
    }
}

/// Why an ELF's footprint could not be read.
#[derive(Debug, thiserror::Error)]
pub enum FootprintError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// The error.
        source: std::io::Error,
    },
    /// The file is not a valid ELF.
    #[error("{path} is not a readable ELF: {source}")]
    Parse {
        /// The file.
        path: String,
        /// The error.
        source: object::Error,
    },
}

/// Sizes of `.vector_table`+`.text`, `.rodata`, `.data` and `.bss` in `elf`.
pub fn footprint(elf: &Path) -> Result<Footprint, FootprintError> {
    let path = elf.display().to_string();
    let bytes = std::fs::read(elf).map_err(|source| FootprintError::Read {
        path: path.clone(),
        source,
    })?;
    let file = object::File::parse(&*bytes).map_err(|source| FootprintError::Parse {
        path: path.clone(),
        source,
    })?;
    let mut f = Footprint::default();
    for section in file.sections() {
        let size = section.size();
        match section.name().unwrap_or("") {
            ".vector_table" | ".text" => f.text += size,
            ".rodata" => f.rodata += size,
            ".data" => f.data += size,
            ".bss" | ".uninit" => f.bss += size,
            _ => {}
        }
    }
    Ok(f)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unreadable_and_non_elf_files_are_typed_errors() {
        let missing = Path::new("/nonexistent/firmware.elf");
        assert!(matches!(
            footprint(missing),
            Err(FootprintError::Read { .. })
        ));
        let dir = tempfile::tempdir().unwrap();
        let junk = dir.path().join("junk.elf");
        std::fs::write(&junk, b"not an ELF at all").unwrap();
        assert!(matches!(
            footprint(&junk),
            Err(FootprintError::Parse { .. })
        ));
    }

    #[test]
    fn the_test_binary_itself_has_code() {
        let exe = std::env::current_exe().unwrap();
        let f = footprint(&exe).unwrap();
        assert!(f.text > 0 && f.flash() >= f.text);
    }
}
