//! Faults on the link and in the firmware are detected and reported, never hangs or panics.

use firmware_sim::{Controller, ControllerError, HostMcu, QemuConfig, QemuMcu};
use hil_link::adc::AdcError;
use hil_link::{
    FirmwareError, FrameError, InferFault, MAX_FRAME, McuState, ModelFault, Observation,
    REJECTED_SEQ, Request, Response, UploadFault,
};
use std::path::PathBuf;
use std::time::{Duration, Instant};

fn config() -> QemuConfig {
    QemuConfig::locate().unwrap_or_else(|e| panic!("{e}"))
}

fn start() -> QemuMcu {
    QemuMcu::start(&config()).unwrap_or_else(|e| panic!("starting the firmware under QEMU: {e}"))
}

fn golden(name: &str) -> Vec<u8> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../snn-core/tests/golden");
    std::fs::read(dir.join(format!("{name}.snn"))).unwrap()
}

fn obs() -> Observation {
    Observation::Q16(heapless::Vec::from_slice(&[1 << 15, -(1 << 16), 3, 70_000]).unwrap())
}

#[test]
fn firmware_corrupted_frames_are_rejected_and_counted() {
    let mut mcu = start();
    let mut frame = vec![0u8; MAX_FRAME];
    let n = hil_link::encode(7, &Request::Sense(obs()), &mut frame).unwrap();
    frame.truncate(n);
    let mut bad = frame.clone();
    bad[n / 2] ^= 0x10;
    let (seq, reply) = mcu.transact_frame(&bad).unwrap();
    assert_eq!(seq, REJECTED_SEQ);
    assert!(
        matches!(
            reply,
            Response::Rejected {
                error: FrameError::Checksum { .. },
                rejected_frames: 1
            }
        ),
        "{reply:?}"
    );
    let (_, reply) = mcu.transact_frame(b"line noise\0").unwrap();
    assert!(
        matches!(
            reply,
            Response::Rejected {
                rejected_frames: 2,
                ..
            }
        ),
        "{reply:?}"
    );
    // The link is still in step: the intact frame is answered normally.
    let (seq, reply) = mcu.transact_frame(&frame).unwrap();
    assert_eq!(seq, 7);
    assert!(matches!(reply, Response::Actuate(_)), "{reply:?}");
    assert_eq!(mcu.status().unwrap().rejected_frames, 2);
}

#[test]
fn firmware_corrupt_model_is_reported_and_then_only_errors_are_served() {
    let mut model = golden("clif_i16");
    let last = model.len() - 1;
    model[last] ^= 1;
    let mut mcu = start();
    let err = mcu.load_model(&model).unwrap_err();
    let ControllerError::Firmware(FirmwareError::Model(fault)) = err else {
        panic!("{err}");
    };
    assert!(
        matches!(fault, ModelFault::ChecksumMismatch { .. }),
        "{fault:?}"
    );
    // From now on every request, even a good model, gets the same error.
    for result in [
        mcu.status().map(|_| ()),
        mcu.sense(1, &obs()).map(|_| ()),
        mcu.load_model(&golden("lif_i16")).map(|_| ()),
    ] {
        assert!(
            matches!(result, Err(ControllerError::Firmware(FirmwareError::Model(f))) if f == fault),
            "{result:?}"
        );
    }
    // The host backend refuses the same file with the same fault.
    let mut host = HostMcu::new(&model);
    assert!(matches!(
        host.sense(1, &obs()),
        Err(ControllerError::Firmware(FirmwareError::Model(f))) if f == fault
    ));
}

#[test]
fn firmware_failed_transfer_falls_back_to_the_embedded_model() {
    let mut mcu = start();
    let builtin = mcu.status().unwrap().model_crc;
    let model = golden("dn_i16");
    assert!(matches!(
        mcu.transact(&Request::UploadBegin {
            len: model.len() as u32
        }),
        Ok(Response::UploadAck { received: 0 })
    ));
    mcu.transact(&Request::UploadChunk {
        offset: 0,
        data: &model[..100],
    })
    .unwrap();
    let err = mcu.transact(&Request::UploadEnd { crc: 0 }).unwrap_err();
    assert!(
        matches!(
            err,
            ControllerError::Firmware(FirmwareError::Upload(UploadFault::Incomplete {
                got: 100,
                ..
            }))
        ),
        "{err}"
    );
    let status = mcu.status().unwrap();
    assert_eq!((status.state, status.model_crc), (McuState::Ready, builtin));
    mcu.sense(1, &obs()).unwrap();
}

#[test]
fn firmware_that_stops_answering_times_out() {
    let mut mcu = start();
    mcu.set_timeout(Duration::from_millis(300));
    // SAFETY: signals our own child process.
    assert_eq!(unsafe { libc::kill(mcu.pid() as i32, libc::SIGSTOP) }, 0);
    // SIGSTOP reaches QEMU's threads asynchronously; a request sent before all have stopped could
    // still be answered, so wait until every thread is in state T.
    wait_until_stopped(mcu.pid());
    let t = Instant::now();
    let err = mcu.sense(1, &obs()).unwrap_err();
    assert!(matches!(err, ControllerError::Timeout { .. }), "{err}");
    assert!(t.elapsed() < Duration::from_secs(2));
    // Resumed, the firmware answers the old request late; that reply is skipped, not mistaken
    // for the answer to the next one.
    // SAFETY: as above.
    assert_eq!(unsafe { libc::kill(mcu.pid() as i32, libc::SIGCONT) }, 0);
    mcu.set_timeout(Duration::from_secs(5));
    assert_eq!(mcu.status().unwrap().state, McuState::Ready);
    assert_eq!(mcu.stats().stale_replies, 1);
}

#[test]
fn firmware_killed_qemu_is_reported() {
    let mut mcu = start();
    // SAFETY: signals our own child process.
    assert_eq!(unsafe { libc::kill(mcu.pid() as i32, libc::SIGKILL) }, 0);
    let err = mcu.status().unwrap_err();
    assert!(matches!(err, ControllerError::Exited { .. }), "{err}");
}

#[test]
fn firmware_bogus_kernel_is_reported_at_start() {
    let dir = tempfile_dir();
    let elf = dir.join("bogus.elf");
    std::fs::write(&elf, [0x5au8; 4096]).unwrap();
    let mut config = config();
    config.elf = elf;
    config.startup_timeout = Duration::from_millis(500);
    let t = Instant::now();
    let err = QemuMcu::start(&config)
        .err()
        .expect("a bogus kernel cannot answer");
    assert!(
        matches!(
            err,
            ControllerError::Startup { .. } | ControllerError::Exited { .. }
        ),
        "{err}"
    );
    assert!(t.elapsed() < Duration::from_secs(3));
    std::fs::remove_dir_all(dir).unwrap();
}

fn tempfile_dir() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hil-bogus-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn firmware_bad_requests_get_typed_errors() {
    let mut mcu = start();
    let short = Observation::Q16(heapless::Vec::from_slice(&[1, 2, 3]).unwrap());
    let err = mcu.sense(1, &short).unwrap_err();
    assert!(
        matches!(
            err,
            ControllerError::Firmware(FirmwareError::Infer(InferFault::ObservationLength {
                expected: 4,
                got: 3
            }))
        ),
        "{err}"
    );
    let adc = Observation::Adc {
        bits: 12,
        full_scale: 1 << 16,
        counts: heapless::Vec::from_slice(&[0, 1, 4096, 3]).unwrap(),
    };
    let err = mcu.sense(1, &adc).unwrap_err();
    assert!(
        matches!(
            err,
            ControllerError::Firmware(FirmwareError::Adc(AdcError::Count {
                count: 4096,
                bits: 12
            }))
        ),
        "{err}"
    );
    let err = mcu
        .transact(&Request::UploadChunk {
            offset: 0,
            data: &[1, 2, 3],
        })
        .unwrap_err();
    assert!(
        matches!(
            err,
            ControllerError::Firmware(FirmwareError::Upload(UploadFault::NotUploading))
        ),
        "{err}"
    );
    let err = mcu
        .transact(&Request::UploadBegin { len: u32::MAX })
        .unwrap_err();
    assert!(
        matches!(
            err,
            ControllerError::Firmware(FirmwareError::Upload(UploadFault::TooLarge { .. }))
        ),
        "{err}"
    );
    // None of this disturbed the loaded model.
    assert_eq!(mcu.status().unwrap().state, McuState::Ready);
    mcu.sense(1, &obs()).unwrap();
}

#[test]
fn firmware_survives_random_frames() {
    let mut mcu = start();
    let mut state = 0x9e37_79b9_u32;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 17;
        state ^= state << 5;
        state
    };
    for i in 0..300 {
        let frame: Vec<u8> = if i % 2 == 0 {
            // Line noise: random non-zero bytes, then a delimiter.
            let mut f: Vec<u8> = (0..1 + next() % 40)
                .map(|_| (next() % 255 + 1) as u8)
                .collect();
            f.push(0);
            f
        } else {
            // Well-framed, checksum-correct, random payload: exercises the firmware's decoder.
            let payload: [u8; 12] = std::array::from_fn(|_| next() as u8);
            let mut out = vec![0u8; MAX_FRAME];
            let n = hil_link::encode(i as u16, &payload, &mut out).unwrap();
            out.truncate(n);
            out
        };
        // Every frame gets exactly one answer: Rejected, or the reply to whatever it decoded to.
        mcu.transact_frame(&frame)
            .unwrap_or_else(|e| panic!("frame {i} {frame:02x?}: {e}"));
    }
    let result = mcu.transact(&Request::Status);
    assert!(
        matches!(
            result,
            Ok(Response::Status(_)) | Err(ControllerError::Firmware(_))
        ),
        "{result:?}"
    );
}

/// Blocks until every thread of process `pid` is stopped (state `T` in /proc), at most 2 s.
fn wait_until_stopped(pid: u32) {
    let deadline = Instant::now() + Duration::from_secs(2);
    let all_stopped = || {
        std::fs::read_dir(format!("/proc/{pid}/task")).is_ok_and(|tasks| {
            tasks.flatten().all(|t| {
                std::fs::read_to_string(t.path().join("stat"))
                    .ok()
                    .and_then(|st| {
                        st.rsplit_once(") ")
                            .map(|(_, rest)| rest.starts_with('T') || rest.starts_with('t'))
                    })
                    .unwrap_or(false)
            })
        })
    };
    while !all_stopped() {
        assert!(
            Instant::now() < deadline,
            "QEMU did not stop within 2 s of SIGSTOP"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
}
