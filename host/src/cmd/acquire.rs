//! `mcam acquire`: apply a mode, acquire N snapshots into a Zarr store, print the account.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::{Context, bail};
use clap::Args;
use host::acquire::{self, AcquireOptions};
use host::store::{StoreConfig, ZarrSink};

use super::connect_args::ConnectArgs;
use super::mode_args::ModeArgs;
use super::summary::{Summary, print_summary};

/// Options of `mcam acquire`.
#[derive(Debug, Args)]
pub struct AcquireArgs {
    #[command(flatten)]
    connect: ConnectArgs,
    #[command(flatten)]
    mode: ModeArgs,
    /// Snapshots to acquire.
    #[arg(long)]
    frames: u64,
    /// Zarr store to write (a new directory).
    #[arg(long)]
    out: PathBuf,
    /// Also record the raw link bytes here (replay with `mcam replay`).
    /// Compress the raw frames: `none` (default), `zstd` (level 1) or `zstd:LEVEL` (1 to 22);
    /// `mcam bench ingest` measures what it costs.
    #[arg(long, value_parser = host::store::Compression::parse, default_value = "none")]
    compress: host::store::Compression,
    #[arg(long)]
    record_raw: Option<PathBuf>,
    /// Print the account as JSON.
    #[arg(long)]
    json: bool,
    /// Replace the output (and the --record-raw recording) if it exists (only a store or an
    /// empty directory is replaced).
    #[arg(long)]
    force: bool,
}

/// Run `mcam acquire`.
pub fn run(args: &AcquireArgs) -> anyhow::Result<()> {
    if args.frames == 0 {
        bail!("--frames must be at least 1");
    }
    if args.mode.mode.is_none() && args.mode.is_empty() {
        bail!("give --mode NAME (15fps, 60fps, 230fps, full) or the options of a custom mode");
    }
    let mut mcam = args.connect.open()?;
    let identity = mcam.identify().context("identify")?;
    let plan = mcam.plan_for(&args.mode.request()?)?;
    mcam.apply(&plan).context("apply the mode")?;
    let overwrite = host::store::output::Overwrite::from_force(args.force);
    // The recording and its sidecar are claimed before the store: an existing recording is
    // refused (or, with --force, replaced) before anything is made that would block a retry.
    let recording = args
        .record_raw
        .as_deref()
        .map(|raw| {
            host::store::output::RecordingClaim::new(
                raw,
                &host::schema::sidecar::path_of(raw),
                overwrite,
            )
            .context("--record-raw")
        })
        .transpose()?;
    let sink = ZarrSink::create(StoreConfig {
        overwrite,
        compression: args.compress,
        ..StoreConfig::for_acquisition(args.out.clone(), &mcam, &identity, &plan)
    })?;
    if let Some(claim) = &recording {
        super::replay::write_sidecar(claim, &mcam, &plan)?;
    }
    let options = AcquireOptions {
        record_raw: args.record_raw.clone(),
        progress: !args.json && std::io::stderr().is_terminal(),
        ctrl_c: true,
        clock: None,
    };
    let result = acquire::acquire(
        &mut mcam,
        args.frames,
        Box::new(sink),
        &options,
        Arc::new(AtomicBool::new(false)),
    );
    if let Some(claim) = recording {
        claim.keep();
    }
    let stats = match result {
        Ok(stats) => stats,
        // The account of what arrived is printed on this exit path too (the link dying).
        Err(acquire::RunError::Partial { error, stats }) => {
            print_summary(&Summary::new(&stats, Some(&plan), &args.out), args.json)?;
            return Err(anyhow::Error::new(*error)).with_context(|| {
                format!(
                    "acquisition into {} failed after {} snapshots (the store holds them)",
                    args.out.display(),
                    stats.snapshots
                )
            });
        }
        Err(e) => {
            return Err(e).with_context(|| format!("acquisition into {}", args.out.display()));
        }
    };
    print_summary(&Summary::new(&stats, Some(&plan), &args.out), args.json)?;
    if stats.interrupted {
        // The store is finished and holds what arrived; the run still did not do what it was
        // asked, which scripts must be able to tell.
        bail!(
            "interrupted after {} of {} snapshots; {} holds them",
            stats.snapshots,
            args.frames,
            args.out.display()
        );
    }
    Ok(())
}
