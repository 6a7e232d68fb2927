//! `firmware-shim`: the firmware with a simulated sensor array, in its own process, so the host
//! can be tested against a separate process exactly as against hardware. With `--i2c` it is the
//! firmware's hardware path instead: real (or simulated) I2C buses, one thread each, through
//! the embedded-hal driver, serving control only (see `buses`).
//!
//! Control requests are served on a pseudo-terminal (`--control pty`, the default; the path the
//! host opens is printed) or a Unix socket (`--control unix:PATH`); the stream goes out on a Unix
//! socket (`--stream unix:PATH`). It prints `control: ...` and `stream: ...` lines on stdout,
//! then runs: with a Unix control socket until the host closes it; with a pty (whose host end it
//! keeps open, so that the terminal exists before the host opens it) until it is stopped.

use std::io::Write;
use std::os::unix::net::UnixListener;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, bail};
use clap::Parser;
#[path = "firmware_shim/buses.rs"]
mod buses;

use firmware_shim::bringup::FaultPolicy;
use firmware_shim::buffering::{
    Buffering, DEFAULT_FIFO_ROWS, DEFAULT_FRAME_BUFFER_BYTES, DEFAULT_LINK_BYTES_PER_S,
};
use firmware_shim::instrument::{BusTiming, Instrument, InstrumentConfig, Pixels};
use fpga_proto::link::{LinkError, LinkRx, LinkTx, serial, unix};
use sensor_sim::SimTime;
use sensor_sim::scene::Scene;

/// The MCAM firmware on a simulated array.
#[derive(Debug, Parser)]
#[command(name = "firmware-shim", version, about)]
struct Cli {
    /// Camera grid `ROWSxCOLS` (at most 9x6).
    #[arg(long, default_value = "2x3", value_parser = datasheet::grid::parse)]
    cameras: (usize, usize),
    /// Scene preset or TOML file.
    #[arg(long, default_value = "calibration-target")]
    scene: String,
    /// Sensor mode programmed at bring-up.
    #[arg(long, default_value = "230fps")]
    mode: String,
    /// Pixels: `scene` (rendered) or `pattern` (cheap, for link tests).
    #[arg(long, default_value = "scene")]
    pixels: String,
    /// Instrument seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Control link: `pty` or `unix:PATH`.
    #[arg(long, default_value = "pty")]
    control: String,
    /// Stream link: `unix:PATH` (needed with the simulated array; not with `--i2c`).
    #[arg(long)]
    stream: Option<String>,
    /// The sensors' I2C buses, one per camera, driven one thread per bus through the
    /// embedded-hal driver: `/dev/i2c-1,/dev/i2c-2,...` on the instrument's board, or `sim:N`
    /// for N simulated buses. Control only: pixels go from the FPGA to the host.
    #[arg(long)]
    i2c: Option<String>,
    /// Link payload rate, MB/s.
    #[arg(long, default_value_t = DEFAULT_LINK_BYTES_PER_S / 1_000_000)]
    link_mbps: u64,
    /// FIFO depth per camera, rows.
    #[arg(long, default_value_t = DEFAULT_FIFO_ROWS)]
    fifo_rows: usize,
    /// The frame buffer (DDR) all cameras share behind their FIFOs, MiB (0: FIFOs only).
    #[arg(long, default_value_t = DEFAULT_FRAME_BUFFER_BYTES >> 20)]
    frame_buffer_mib: u64,
    /// A camera that fails at bring-up: `mask` (report it, carry on without it) or `abort`.
    #[arg(long, default_value = "mask")]
    on_fault: String,
    /// Simulate a missing camera at this index (fault injection).
    #[arg(long)]
    missing: Option<usize>,
    /// Delay cameras' I2C buses (fault injection): `CAMERA:MICROSECONDS[,...]`, as `7:50`.
    #[arg(long)]
    start_delay_us: Option<String>,
    /// Delay the trigger edge to cameras (fault injection): `CAMERA:NANOSECONDS[,...]`.
    #[arg(long)]
    trigger_delay_ns: Option<String>,
    /// Cameras whose sensor refuses its next register writes (transient I2C fault injection;
    /// more than the bring-up's retries loses the camera): `CAMERA:WRITES[,...]`.
    #[arg(long)]
    i2c_nacks: Option<String>,
    /// Largest lag of an I2C master behind the common start of a lockstep transaction, us.
    #[arg(long, default_value_t = 1)]
    i2c_jitter_us: u64,
}

fn unix_path(spec: &str, what: &str) -> anyhow::Result<PathBuf> {
    match spec.strip_prefix("unix:") {
        Some(p) if !p.is_empty() => Ok(PathBuf::from(p)),
        _ => bail!("--{what} must be unix:PATH, got `{spec}`"),
    }
}

fn listen(path: &PathBuf) -> anyhow::Result<UnixListener> {
    let _ = std::fs::remove_file(path);
    let l =
        UnixListener::bind(path).with_context(|| format!("cannot listen on {}", path.display()))?;
    l.set_nonblocking(true)?;
    Ok(l)
}

type Link = (Box<dyn LinkTx>, Box<dyn LinkRx>);

/// Open the control link and print where it (and the stream, if any) is. With a pty the host's
/// end is leaked open, so that the terminal exists until this process exits.
fn control_link(control: &str, stream: Option<&PathBuf>) -> anyhow::Result<Link> {
    let mut out = std::io::stdout();
    let link: Link = if control == "pty" {
        let (ours, theirs) = serial::pty_pair()?;
        let name = serialport::SerialPort::name(&theirs).unwrap_or_default();
        writeln!(out, "control: {name}")?;
        std::mem::forget(theirs);
        if let Some(s) = stream {
            writeln!(out, "stream: unix:{}", s.display())?;
        }
        out.flush()?;
        let (tx, rx) = serial::split(ours)?;
        (Box::new(tx), Box::new(rx))
    } else {
        let path = unix_path(control, "control")?;
        let l = listen(&path)?;
        writeln!(out, "control: unix:{}", path.display())?;
        if let Some(s) = stream {
            writeln!(out, "stream: unix:{}", s.display())?;
        }
        out.flush()?;
        l.set_nonblocking(false)?;
        let (tx, rx) = unix::accept(&l)?;
        (Box::new(tx), Box::new(rx))
    };
    Ok(link)
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("firmware-shim: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    let pixels = match cli.pixels.as_str() {
        "scene" => Pixels::Scene,
        "pattern" => Pixels::Pattern,
        other => bail!("--pixels must be scene or pattern, got `{other}`"),
    };
    let on_fault = match cli.on_fault.as_str() {
        "mask" => FaultPolicy::MaskOut,
        "abort" => FaultPolicy::Abort,
        other => bail!("--on-fault must be mask or abort, got `{other}`"),
    };
    let start_delays = match &cli.start_delay_us {
        Some(d) => BusTiming::parse_delays(d).map_err(anyhow::Error::msg)?,
        None => Vec::new(),
    };
    if let Some(spec) = &cli.i2c {
        let buses = buses::Buses::parse(spec)?;
        let control = cli.control.clone();
        return buses::run(
            &buses,
            &cli.mode,
            on_fault,
            SimTime::from_us(cli.i2c_jitter_us),
            &start_delays,
            &mut || control_link(&control, None),
        );
    }
    let Some(stream) = &cli.stream else {
        bail!("--stream unix:PATH is needed (or --i2c for the hardware path)");
    };
    let scene = Scene::load(&cli.scene)?;
    let mut inst = Instrument::new(InstrumentConfig {
        rows: cli.cameras.0,
        cols: cli.cameras.1,
        scene,
        mode: cli.mode.clone(),
        pixels,
        seed: cli.seed,
        buffering: Buffering {
            fifo_rows: cli.fifo_rows,
            frame_buffer_bytes: cli.frame_buffer_mib << 20,
            link_bytes_per_s: cli.link_mbps * 1_000_000,
        },
        on_fault,
        missing: cli.missing,
        buses: BusTiming {
            start_jitter: SimTime::from_us(cli.i2c_jitter_us),
            start_delays,
            trigger_delays: match &cli.trigger_delay_ns {
                Some(d) => BusTiming::parse_trigger_delays(d).map_err(anyhow::Error::msg)?,
                None => Vec::new(),
            },
            nacks: match &cli.i2c_nacks {
                Some(n) => BusTiming::parse_nacks(n).map_err(anyhow::Error::msg)?,
                None => Vec::new(),
            },
        },
    })?;
    let failed = inst.failed();
    if failed != 0 {
        eprintln!(
            "firmware-shim: cameras left out after bring-up faults: {:?}",
            inst.faults()
        );
    }
    let stream_path = unix_path(stream, "stream")?;
    let stream_listener = listen(&stream_path)?;
    let (mut ctl_tx, mut ctl_rx) = control_link(&cli.control, Some(&stream_path))?;
    let mut stream: Option<Box<dyn LinkTx>> = None;
    loop {
        if stream.is_none()
            && let Ok((s, _)) = stream_listener.accept()
        {
            s.set_nonblocking(false)?;
            let (tx, _rx) = unix::split(s)?;
            stream = Some(Box::new(tx));
        }
        if !inst.serve(&mut ctl_rx, &mut ctl_tx, Duration::from_millis(1))? {
            return Ok(());
        }
        // Control is answered between batches of rendered rows as well.
        let (bytes, open) = inst.step_serving(SimTime::from_us(500), &mut ctl_rx, &mut ctl_tx)?;
        if !open {
            return Ok(());
        }
        // The host reads the stream at its own pace; while it lags, keep answering control
        // (a stop must get through), and send only what the socket has not taken yet.
        let mut rest = &bytes[..];
        let mut stalled = Duration::ZERO;
        while let Some(s) = stream.as_mut()
            && !rest.is_empty()
        {
            match s.send(rest, Duration::from_millis(20)) {
                Ok(()) => break,
                Err(LinkError::Timeout { done, after }) if stalled < Duration::from_secs(10) => {
                    rest = rest.get(done..).unwrap_or_default();
                    stalled += after;
                    if !inst.serve(&mut ctl_rx, &mut ctl_tx, Duration::ZERO)? {
                        return Ok(());
                    }
                }
                Err(e) => {
                    eprintln!("firmware-shim: stream client gone ({e}); waiting for another");
                    stream = None;
                }
            }
        }
    }
}
