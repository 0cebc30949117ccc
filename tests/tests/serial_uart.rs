//! The firmware's UART link and the serial backend, against QEMU's UART as a pty: the same
//! trajectory bit for bit as over semihosting for the shipped IDP actor, faults counted as on
//! the other backends, and a missing, busy, silent or noisy port or a bad rate gives an error
//! within its deadline, never a hang.

use firmware_sim::hil::{Episode, Hil, HilConfig};
use firmware_sim::report::{self, Backend, DEFAULT_ACT_BITS, DEFAULT_OBS_BITS, RunOptions};
use firmware_sim::report::{RunReport, SerialOptions};
use firmware_sim::serial::DEFAULT_BAUD;
use firmware_sim::{Controller, QemuConfig, QemuLink, QemuMcu, QemuProcess, SerialPort};
use loop_conditions::{Adc, FaultConfig, Pwm, default_obs_range};
use mujoco_tasks::{self as env, Env};
use std::io::{Read, Write};
use std::os::fd::FromRawFd;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const ENV: &str = "InvertedDoublePendulum-v4";

fn shipped_idp() -> (PathBuf, Vec<u8>) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models/pt-lif-idp.snn");
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    (path, bytes)
}

fn qemu_config(link: QemuLink) -> QemuConfig {
    QemuConfig {
        link,
        ..QemuConfig::locate().unwrap_or_else(|e| panic!("{e}"))
    }
}

fn hil_config(env: &dyn Env, faults: FaultConfig) -> HilConfig {
    HilConfig {
        adc: Adc::new(
            Some(DEFAULT_OBS_BITS),
            &default_obs_range(ENV, env.obs_dim()),
        )
        .unwrap(),
        pwm: Pwm::new(Some(DEFAULT_ACT_BITS), env.action_low(), env.action_high()).unwrap(),
        latency: 0,
        faults,
    }
}

/// One recorded episode of the shipped actor on the firmware under QEMU over `link`.
fn qemu_episode(link: QemuLink, bytes: &[u8], faults: FaultConfig) -> Episode {
    let mut mcu = QemuMcu::start(&qemu_config(link)).unwrap_or_else(|e| panic!("{link:?}: {e}"));
    mcu.load_model(bytes)
        .unwrap_or_else(|e| panic!("{link:?} upload: {e}"));
    let mut env = env::make(ENV).unwrap();
    let mut hil = Hil::new(Box::new(mcu), hil_config(&*env, faults)).unwrap();
    hil.episode(&mut *env, 0, true)
        .unwrap_or_else(|e| panic!("{link:?} episode: {e}"))
}

#[test]
fn the_uart_gives_the_semihosting_trajectory_bit_for_bit_for_the_shipped_idp_actor() {
    let (_, bytes) = shipped_idp();
    let fifo = qemu_episode(QemuLink::Semihosting, &bytes, FaultConfig::default());
    let uart = qemu_episode(QemuLink::Uart, &bytes, FaultConfig::default());
    // The shipped actor balances for the whole episode, so this compares 1000 commands.
    assert_eq!(fifo.steps, 1000, "return {}", fifo.ret);
    assert_eq!(uart.record, fifo.record, "commands or rewards differ");
    assert_eq!(uart.ret.to_bits(), fifo.ret.to_bits());
    assert_eq!((&uart.spikes, uart.sops), (&fifo.spikes, fifo.sops));
    assert_eq!(
        (uart.tx_bytes, uart.rx_bytes),
        (fifo.tx_bytes, fifo.rx_bytes)
    );
    // Under -icount the core clock counts instructions, so the inferences cost the same ticks;
    // only a SysTick wrap, whose handler lands in whichever inference it interrupts, moves them
    // by a few ticks (the links spend different time between inferences).
    assert!(fifo.ticks > 0);
    let moved = uart.ticks.abs_diff(fifo.ticks) as f64 / fifo.ticks as f64;
    assert!(
        moved < 1e-5,
        "ticks {} over the UART, {} over semihosting",
        uart.ticks,
        fifo.ticks
    );
}

fn options(model: &Path, backend: Backend, faults: FaultConfig) -> RunOptions {
    RunOptions {
        env: Some(ENV.to_owned()),
        episodes: 3,
        faults,
        ..RunOptions::new(model, backend)
    }
}

/// What the three firmware backends must agree on: per episode return, steps and fault counts.
fn outcome(r: &RunReport) -> Vec<(u64, u64, usize, u64, u64)> {
    r.episodes
        .iter()
        .map(|e| {
            (
                e.seed,
                e.hil_return.to_bits(),
                e.hil_steps,
                e.dropped,
                e.rejected,
            )
        })
        .collect()
}

#[test]
fn the_serial_backend_on_qemus_uart_reports_what_the_qemu_backend_does_faults_included() {
    let (model, _) = shipped_idp();
    // The nominal actor falls within a few dozen steps under these, so three short episodes.
    let faults = FaultConfig {
        drop_rate: 0.2,
        corrupt_rate: 0.2,
        ..FaultConfig::default()
    };
    let qemu = report::run(&options(&model, Backend::Qemu, faults)).unwrap();
    let (process, pty) = QemuProcess::start_uart(&qemu_config(QemuLink::Uart)).unwrap();
    let serial = report::run(&RunOptions {
        serial: Some(SerialOptions {
            port: pty.clone(),
            baud: DEFAULT_BAUD,
            timeout: Duration::from_secs(5),
        }),
        ..options(&model, Backend::Serial, faults)
    })
    .unwrap_or_else(|e| {
        panic!(
            "serial backend on {}: {e}\n{}",
            pty.display(),
            process.log()
        )
    });
    assert_eq!(outcome(&serial), outcome(&qemu));
    let dropped: u64 = serial.episodes.iter().map(|e| e.dropped).sum();
    let rejected: u64 = serial.episodes.iter().map(|e| e.rejected).sum();
    assert!(
        dropped > 0 && rejected > 0,
        "faults not injected: {:?}",
        serial.episodes
    );
    // A board reports its clock; under QEMU that is SysTick on the 25 MHz core clock.
    let per = &serial.per_inference;
    let clock = per
        .clock
        .as_ref()
        .expect("the serial backend reports the clock");
    assert_eq!(clock.core_hz, 25_000_000);
    assert!(per.core_ticks.is_some_and(|t| t > 0.0), "{per:?}");
}

/// A pty pair: the "board" end (the master, kept by the test) and the device path of the other.
fn pty_pair() -> (std::fs::File, PathBuf) {
    let (mut master, mut slave) = (0, 0);
    // SAFETY: openpty writes two descriptors; the name, termios and size pointers may be NULL.
    let rc = unsafe {
        libc::openpty(
            &mut master,
            &mut slave,
            std::ptr::null_mut(),
            std::ptr::null(),
            std::ptr::null(),
        )
    };
    assert_eq!(rc, 0, "openpty: {}", std::io::Error::last_os_error());
    let path = std::fs::read_link(format!("/proc/self/fd/{slave}")).unwrap();
    // SAFETY: `slave` is open and owned here; the test opens the device again by its path.
    unsafe { libc::close(slave) };
    // SAFETY: `master` is an open descriptor that nothing else owns.
    (unsafe { std::fs::File::from_raw_fd(master) }, path)
}

fn serial_error(path: &Path, baud: u32, timeout: Duration) -> String {
    let start = Instant::now();
    let err = match firmware_sim::serial::connect(path, baud, timeout) {
        Ok(_) => panic!("{} opened as a board", path.display()),
        Err(e) => e.to_string(),
    };
    // The handshake retries for at most three reply timeouts.
    assert!(
        start.elapsed() < timeout * 4 + Duration::from_secs(1),
        "{err} after {:?}",
        start.elapsed()
    );
    err
}

#[test]
fn a_missing_busy_silent_or_noisy_port_or_a_bad_rate_is_a_clear_error_not_a_hang() {
    let timeout = Duration::from_millis(300);
    let missing = serial_error(Path::new("/dev/no-such-board"), DEFAULT_BAUD, timeout);
    assert!(missing.contains("no such device"), "{missing}");

    let (mut board, path) = pty_pair();
    let rate = serial_error(&path, 12_345, timeout);
    assert!(rate.contains("baud rate 12345 is not one of"), "{rate}");

    let held = SerialPort::open(&path, DEFAULT_BAUD).unwrap();
    let busy = serial_error(&path, DEFAULT_BAUD, timeout);
    assert!(busy.contains("busy"), "{busy}");
    drop(held);

    let silent = serial_error(&path, DEFAULT_BAUD, timeout);
    assert!(
        silent.contains("no reply within") && silent.contains("baud"),
        "{silent}"
    );

    // A "board" that answers every byte with noise (a wrong rate looks like this).
    let noise = std::thread::spawn(move || {
        let mut buf = [0u8; 256];
        let end = Instant::now() + Duration::from_secs(3);
        while Instant::now() < end {
            if board.read(&mut buf).is_ok_and(|n| n > 0) {
                let _ = board.write_all(&[0x55, 0xaa, 0x13, 0x00, 0xff, 0x00, 0x42, 0x07, 0x00]);
            }
        }
    });
    let noisy = serial_error(&path, DEFAULT_BAUD, timeout);
    assert!(
        noisy.contains("line noise") || noisy.contains("no reply within"),
        "{noisy}"
    );
    noise.join().unwrap();

    let not_serial = serial_error(Path::new("/dev/null"), DEFAULT_BAUD, timeout);
    assert!(not_serial.contains("not a serial device"), "{not_serial}");
}
