//! `model`: inspects the network presets.

use anyhow::Result;
use burn::backend::NdArray;
use clap::{Parser, Subcommand};

use omnitrack_model::ParameterSummary;
use omnitrack_model::Preset;

/// Inspect the OmniTrack++ network.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Print the parameters of each part of a preset's network and the total.
    Summary {
        /// Preset: tiny, small or paper.
        #[arg(long, default_value = "small")]
        preset: Preset,
    },
}

fn main() {
    if let Err(err) = run(Cli::parse()) {
        eprintln!("error: {err:#}");
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Summary { preset } => {
            let config = preset.config();
            let model = config.init::<NdArray>(&Default::default())?;
            let [h, w] = config.input_size;
            println!("preset {preset}: input {w}×{h}");
            println!("{}", ParameterSummary::of(&model));
            Ok(())
        }
    }
}
