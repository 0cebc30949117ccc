//! `firmware-sim`: hardware-in-the-loop tools for the exported spiking actor.
use anyhow::Result;
use clap::{Parser, Subcommand, ValueEnum};
use firmware_sim::bench::{self, HIDDEN};
use firmware_sim::footprint::footprint;
use firmware_sim::qemu::QemuConfig;
use snn_core::WeightFormat;
use std::path::{Path, PathBuf};

#[derive(Parser)]
#[command(about = "Hardware-in-the-loop simulation of the exported spiking actor")]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Instructions per inference on QEMU Cortex-M4 and the firmware's footprint.
    Bench {
        /// Observations per configuration.
        #[arg(long, default_value_t = 20)]
        samples: usize,
        /// Seed of the random models and observations.
        #[arg(long, default_value_t = 7)]
        seed: u64,
    },
    /// Prints the .text/.rodata/.data/.bss sizes of a firmware ELF.
    Footprint {
        /// The ELF (default: the one ./scripts/setup.sh builds).
        #[arg(long)]
        elf: Option<PathBuf>,
    },
    /// Writes a random Hopper- or Ant-shaped model (the bench's), e.g. to embed with SNN_MODEL.
    RandomModel {
        /// Task shape.
        #[arg(long, value_enum)]
        shape: ShapeArg,
        /// Weight format.
        #[arg(long, value_enum, default_value_t = WeightsArg::I16)]
        weights: WeightsArg,
        /// Seed (the bench's default is 7).
        #[arg(long, default_value_t = 7)]
        seed: u64,
        /// Output file.
        #[arg(long)]
        out: PathBuf,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum ShapeArg {
    Hopper,
    Ant,
}

#[derive(Clone, Copy, ValueEnum)]
enum WeightsArg {
    I16,
    I8,
}

fn print_footprint(elf: &Path) -> Result<()> {
    let f = footprint(elf)?;
    println!(
        "Firmware {}: .text {} B, .rodata {} B, .data {} B, .bss {} B (flash {} B, static RAM {} B)",
        elf.display(),
        f.text,
        f.rodata,
        f.data,
        f.bss,
        f.flash(),
        f.ram()
    );
    Ok(())
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Cmd::Bench { samples, seed } => {
            let config = QemuConfig::locate()?;
            let rows = bench::run(&config, samples, seed)?;
            println!(
                "QEMU mps2-an386 Cortex-M4F, -icount shift=0 (SysTick × 40 = guest instructions), \
                 LIF, T = 5, hidden {HIDDEN:?}, {samples} random observations per row; \
                 every result equal to the host fixed-point path bit for bit.\n"
            );
            println!(
                "| shape (obs, act) | weights | model bytes | kernel | insns/inference (median) | min–max | layer firing | SOPs |"
            );
            println!("|---|---|---|---|---|---|---|---|");
            for r in &rows {
                println!(
                    "| {} ({}, {}) | {:?} | {} | {:?} | {} | {}–{} | {:.1} % | {} |",
                    r.shape.name,
                    r.shape.obs,
                    r.shape.act,
                    r.format,
                    r.model_bytes,
                    r.kernel,
                    r.median_insns,
                    r.range.0,
                    r.range.1,
                    100.0 * r.firing,
                    r.sops
                );
            }
            println!();
            print_footprint(&config.elf)?;
        }
        Cmd::Footprint { elf } => {
            let elf = match elf {
                Some(e) => e,
                None => QemuConfig::locate()?.elf,
            };
            print_footprint(&elf)?;
        }
        Cmd::RandomModel {
            shape,
            weights,
            seed,
            out,
        } => {
            let shape = match shape {
                ShapeArg::Hopper => bench::HOPPER,
                ShapeArg::Ant => bench::ANT,
            };
            let format = match weights {
                WeightsArg::I16 => WeightFormat::I16,
                WeightsArg::I8 => WeightFormat::I8,
            };
            let bytes = bench::random_spec(seed, shape).to_bytes(format)?;
            std::fs::write(&out, &bytes)?;
            println!("{}: {} bytes", out.display(), bytes.len());
        }
    }
    Ok(())
}
