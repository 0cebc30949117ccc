//! hil-link firmware for the ST Nucleo-F411RE (STM32F411RE, Cortex-M4F at 100 MHz): the model
//! embedded at build time (`SNN_MODEL`, see firmware/actor/build.rs) served over USART2 at
//! 115 200 baud, 8N1, which the board's ST-LINK bridges to the host's USB virtual COM port.
//!
//! The server, inference clock and model code are firmware/'s, exactly as its embedded-only
//! build uses them; this crate adds the clocks, the UART and the memory map. Nothing here uses
//! semihosting (no `stack::report`, no `SemihostingFifo`, no semihosting panic handler): without
//! a debugger attached, a semihosting call stops the core.
#![no_std]
#![no_main]

mod usart;

use cortex_m_rt::entry;
use hil_firmware::{clock, server};
use hil_firmware_actor::{ACT, OBS, OUTPUTS, POPULATIONS, Ws};
use stm32f4xx_hal::pac;
use stm32f4xx_hal::prelude::*;
use stm32f4xx_hal::rcc::{Config, Enable};
use stm32f4xx_hal::serial;
use usart::HostUart;

/// The host link's baud rate (firmware-sim's `--baud`).
const BAUD: u32 = 115_200;
/// SYSCLK: the STM32F411's maximum.
const SYSCLK_HZ: u32 = 100_000_000;

/// Without uploads, the longest request or reply of the embedded model's sizes.
const FRAME: usize = hil_link::wire::link_capacity(OBS, ACT, POPULATIONS, OUTPUTS);
/// A polled read returns as soon as the USART is empty, which at 115 200 baud (a byte every
/// 8 680 core cycles) is after almost every byte: a longer buffer would only cost RAM.
const READ: usize = 16;

/// The workspace: exactly the embedded model's size, in `.bss` so the footprint shows it.
static mut WORKSPACE: Ws = Ws::new();

/// Stops the core without formatting anything: there is no console to report to, and the
/// host's reply timeout shows that the controller is gone.
#[panic_handler]
fn panic(_: &core::panic::PanicInfo<'_>) -> ! {
    halt()
}

#[entry]
fn main() -> ! {
    // Each `take` fails only when called a second time, and this is the first.
    let (Some(mut cp), Some(mut dp)) = (cortex_m::Peripherals::take(), pac::Peripherals::take())
    else {
        halt()
    };
    // The F411 resets into voltage scale 2, rated for 84 MHz; 100 MHz needs scale 1, which
    // takes effect when `freeze` starts the PLL.
    pac::PWR::enable(&mut dp.RCC);
    dp.PWR.cr().modify(|_, w| w.vos().scale1());
    // HSI (16 MHz RC, ±1 % at 25 °C) through the PLL, not HSE from the ST-LINK's 8 MHz MCO:
    // it needs no solder bridge and works on every board revision, 1 % is well inside the
    // UART's tolerance, and inferences are timed in core cycles either way.
    let mut rcc = dp.RCC.freeze(Config::hsi().sysclk(SYSCLK_HZ.Hz()));
    clock::start(cp.SYST, &mut cp.DCB, &mut cp.DWT, rcc.clocks.sysclk().raw());
    let gpioa = dp.GPIOA.split(&mut rcc);
    let config = serial::Config::default().baudrate(BAUD.bps());
    // PA2/PA3 convert into USART2's AF7 pins; 115 200 baud from the 50 MHz APB1 is a valid
    // divisor, so this does not fail.
    let Ok(usart) = serial::Serial::new(dp.USART2, (gpioa.pa2, gpioa.pa3), config, &mut rcc) else {
        halt()
    };
    let ws = {
        let ws = &raw mut WORKSPACE;
        // SAFETY: `main` runs once and is the only code that names WORKSPACE.
        unsafe { &mut *ws }
    };
    let mut link = server::Link::<_, FRAME, READ>::new(HostUart(usart));
    let builtin = hil_firmware_actor::builtin();
    match server::run_compiled(&mut link, &hil_firmware_actor::MODEL, builtin, ws) {}
}

/// Sleeps for ever (SysTick's wrap interrupt wakes it now and then).
fn halt() -> ! {
    loop {
        cortex_m::asm::wfi();
    }
}
