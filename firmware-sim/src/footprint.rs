//! Flash and RAM footprint of a firmware ELF, by section, and its measured peak stack.

use crate::bench::random_obs;
use crate::controller::{Controller, ControllerError};
use crate::qemu::{QemuConfig, QemuMcu};
use hil_link::{Observation, Propagation, Request};
use object::{Object, ObjectSection};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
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

/// Runs every kind of request once on the firmware under QEMU and returns its peak stack use.
///
/// The firmware paints its stack at boot and reports the high-water mark when the link closes
/// (`firmware/src/stack.rs`); besides both kernels and both observation encodings this covers
/// the error paths: a corrupt frame, a stray upload chunk and an upload (refused, or begun and
/// aborted).
pub fn peak_stack(config: &QemuConfig) -> Result<u64, ControllerError> {
    let mut mcu = QemuMcu::start(config)?;
    let status = mcu.status()?;
    let mut rng = ChaCha8Rng::seed_from_u64(0x57ac);
    let obs = random_obs(&mut rng, status.obs_dim as usize);
    for kernel in [Propagation::Event, Propagation::Dense] {
        mcu.bench(&obs, kernel)?;
    }
    let q16 = heapless::Vec::from_slice(&obs).map_err(|_| ControllerError::TooLarge("obs"))?;
    mcu.reset(1)?;
    mcu.sense(2, &Observation::Q16(q16))?;
    let counts = obs.iter().map(|&b| (2048 + (b >> 10)) as u16);
    mcu.sense(
        3,
        &Observation::Adc {
            bits: 12,
            full_scale: 10 << 16,
            counts: counts.collect(),
        },
    )?;
    // Refusals are the expected answers here; only a dead link is an error.
    let refused = |r: Result<_, ControllerError>| match r {
        Err(ControllerError::Rejected { .. } | ControllerError::Firmware(_)) | Ok(_) => Ok(()),
        Err(e) => Err(e),
    };
    refused(mcu.transact_frame(&[1, 2, 3, 0]).map(|_| ()))?;
    refused(
        mcu.transact(&Request::UploadChunk {
            offset: 0,
            data: &[0; 4],
        })
        .map(|_| ()),
    )?;
    if mcu.transact(&Request::UploadBegin { len: 8 }).is_ok() {
        refused(mcu.transact(&Request::UploadEnd { crc: 0 }).map(|_| ()))?;
    }
    mcu.status()?;
    let log = mcu.close()?;
    stack_high_water(&log).ok_or(ControllerError::Unexpected("close: no stack report"))
}

/// The peak stack bytes in the firmware's `stack high-water: N B` line of `log`.
pub fn stack_high_water(log: &str) -> Option<u64> {
    log.lines()
        .find_map(|l| l.strip_prefix("stack high-water: "))
        .and_then(|rest| rest.strip_suffix(" B"))
        .and_then(|n| n.parse().ok())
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
    fn the_stack_report_is_found_in_the_log() {
        assert_eq!(
            stack_high_water("x\nstack high-water: 2048 B\n"),
            Some(2048)
        );
        assert_eq!(stack_high_water("stack high-water: B\n"), None);
        assert_eq!(stack_high_water(""), None);
    }

    #[test]
    fn the_test_binary_itself_has_code() {
        let exe = std::env::current_exe().unwrap();
        let f = footprint(&exe).unwrap();
        assert!(f.text > 0 && f.flash() >= f.text);
    }
}
