//! The options that say which instrument to open.

use anyhow::{Context, bail};
use clap::Args;
use host::device::Mcam;

/// Instrument selection.
#[derive(Debug, Clone, Args)]
pub struct ConnectArgs {
    /// Instrument address: `sim`, `unix:PATH`, `serial:DEVICE?stream=unix:PATH`, `usb:VID:PID`.
    #[arg(long, default_value = "sim")]
    pub connect: String,
    /// Scene of the simulated instrument (preset or TOML file).
    #[arg(long)]
    pub scene: Option<String>,
    /// Camera grid `ROWSxCOLS` (the simulated array's size; for other links, their grid).
    #[arg(long)]
    pub cameras: Option<String>,
}

impl ConnectArgs {
    /// The address with `--scene` and `--cameras` folded in.
    pub fn uri(&self) -> anyhow::Result<String> {
        let mut uri = self.connect.clone();
        let mut add = |k: &str, v: &str| {
            uri.push(if uri.contains('?') { '&' } else { '?' });
            uri.push_str(&format!("{k}={}", host::device::uri::encode_value(v)));
        };
        if let Some(s) = &self.scene {
            if !self.connect.starts_with("sim") {
                bail!("--scene only applies to the simulated instrument (--connect sim)");
            }
            add("scene", s);
        }
        if let Some(c) = &self.cameras {
            add("cameras", c);
        }
        Ok(uri)
    }

    /// Open the instrument.
    pub fn open(&self) -> anyhow::Result<Mcam> {
        let uri = self.uri()?;
        Mcam::open(&uri).with_context(|| format!("cannot open {uri}"))
    }
}
