//! `--i2c`: the firmware's hardware path. The sensors are on N I2C buses, one thread per bus,
//! every transaction through the embedded-hal driver ([`ThreadedI2c`]); the command server
//! answers the host on the control link. Pixels do not pass through this process: on a board
//! they go from the FPGA's gateware to the host directly.
//!
//! The buses are `/dev/i2c-N` adapters (Linux, `linux-embedded-hal`'s `I2cdev`), or `sim:N`:
//! N simulated buses with their own clocks (the same path, for a bench without a board).

use std::io::Write;
use std::time::Duration;

use anyhow::{Context, bail};
use firmware_shim::bringup::{ArrayController, FaultPolicy};
use firmware_shim::driver::Sensor;
use firmware_shim::parallel::{ParallelI2c, first};
use firmware_shim::server::CommandServer;
use firmware_shim::service;
use firmware_shim::sim::SimLane;
use firmware_shim::threaded::{BusClock, HostClock, ThreadedI2c};
use fpga_proto::link::{LinkRx, LinkTx};

/// Opens the control link once the array is up.
pub type OpenLink<'a> = &'a mut dyn FnMut() -> anyhow::Result<(Box<dyn LinkTx>, Box<dyn LinkRx>)>;
use sensor_sim::{SensorConfig, SimTime, modes};

/// How long before a lockstep start the host's worker threads are handed it: time for all of
/// them to wake and spin.
const HOST_LEAD_NS: u64 = 300_000;

/// Which buses `--i2c` names.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Buses {
    /// Linux I2C adapters, bus `i` = camera `i`.
    Devices(Vec<String>),
    /// This many simulated buses.
    Sim(usize),
}

impl Buses {
    /// Parse `--i2c`: `/dev/i2c-1,/dev/i2c-2,...` or `sim:N`.
    pub fn parse(text: &str) -> anyhow::Result<Self> {
        if let Some(n) = text.strip_prefix("sim:") {
            let n: usize = n
                .parse()
                .ok()
                .filter(|n| (1..=54).contains(n))
                .with_context(|| format!("--i2c sim:N needs N from 1 to 54, got `{n}`"))?;
            return Ok(Self::Sim(n));
        }
        let paths: Vec<String> = text.split(',').map(|p| p.trim().to_string()).collect();
        if paths.iter().any(String::is_empty) {
            bail!("--i2c `{text}`: an empty bus path (list them as /dev/i2c-1,/dev/i2c-2,...)");
        }
        if paths.len() > 54 {
            bail!("--i2c names {} buses; the MCAM has at most 54", paths.len());
        }
        Ok(Self::Devices(paths))
    }
}

/// Bring the array up on `buses` in `mode` and serve the host until the link closes. `jitter`
/// and `delays` (camera, lateness) apply to simulated buses.
pub fn run(
    buses: &Buses,
    mode: &str,
    on_fault: FaultPolicy,
    jitter: SimTime,
    delays: &[(usize, SimTime)],
    link: OpenLink<'_>,
) -> anyhow::Result<()> {
    let table = modes::preset(mode)
        .with_context(|| format!("unknown mode `{mode}` (modes: 15fps, 60fps, 230fps, full)"))?;
    match buses {
        Buses::Sim(n) => {
            let drivers = (0..*n)
                .map(|i| {
                    let lane = SimLane::new(i, sensor_sim::Sensor::new(SensorConfig::default()));
                    lane.set_start_jitter(jitter, i as u64);
                    if let Some((_, d)) = delays.iter().find(|(c, _)| *c == i) {
                        lane.with_slot(|s| s.start_delay = *d);
                    }
                    (
                        Sensor::new(lane.clone(), lane.clone(), ccs::DEFAULT_I2C_ADDRESS),
                        lane,
                    )
                })
                .collect();
            serve(
                ThreadedI2c::new(drivers, Box::new(|| 0), 0),
                &table,
                on_fault,
                link,
            )
        }
        Buses::Devices(paths) => devices(paths, &table, on_fault, link),
    }
}

#[cfg(target_os = "linux")]
fn devices(
    paths: &[String],
    table: &[(ccs::Register, u32)],
    on_fault: FaultPolicy,
    link: OpenLink<'_>,
) -> anyhow::Result<()> {
    let clock = HostClock::new();
    let mut drivers = Vec::new();
    for path in paths {
        let bus = firmware_shim::linux::open_i2c(path)?;
        let delay = linux_embedded_hal::Delay;
        drivers.push((Sensor::new(bus, delay, ccs::DEFAULT_I2C_ADDRESS), clock));
    }
    let mut now = clock;
    let master = ThreadedI2c::new(drivers, Box::new(move || now.now_ns()), HOST_LEAD_NS);
    serve(master, table, on_fault, link)
}

#[cfg(not(target_os = "linux"))]
fn devices(
    _paths: &[String],
    _table: &[(ccs::Register, u32)],
    _on_fault: FaultPolicy,
    _link: OpenLink<'_>,
) -> anyhow::Result<()> {
    bail!("--i2c with device paths needs Linux (i2c-dev); use --i2c sim:N here")
}

fn serve<B, D, C>(
    master: ThreadedI2c<B, D, C>,
    table: &[(ccs::Register, u32)],
    on_fault: FaultPolicy,
    link: OpenLink<'_>,
) -> anyhow::Result<()>
where
    B: embedded_hal::i2c::I2c + Send + 'static,
    D: embedded_hal::delay::DelayNs + Send + 'static,
    C: BusClock,
{
    let n = master.buses();
    let mut c = ArrayController::new(master, first(n), ccs::DEFAULT_I2C_ADDRESS, on_fault);
    c.identify().context("bring-up: identify")?;
    c.software_reset().context("bring-up: software reset")?;
    c.write_table(table).context("bring-up: mode table")?;
    let present = c.active();
    let failed = first(n) & !present;
    let mut err = std::io::stderr();
    writeln!(
        err,
        "firmware-shim: {} of {n} cameras up over the driver path ({} write retries)",
        present.count_ones(),
        c.nack_retries()
    )?;
    for (camera, fault) in c.faults() {
        writeln!(err, "firmware-shim: camera {camera} left out: {fault:?}")?;
    }
    let mut server = CommandServer::new(c.destroy(), ccs::DEFAULT_I2C_ADDRESS, present, failed);
    let (mut tx, mut rx) = link()?;
    let mut reported = None;
    // The board's free-running clock, which status requests report (the host times a quiet
    // stream on it): this process's own, from bring-up.
    let powered = std::time::Instant::now();
    service::serve(
        &mut server,
        &mut tx,
        &mut rx,
        Duration::from_millis(50),
        |s| {
            let cycles = powered.elapsed().as_nanos()
                * u128::from(firmware_shim::instrument::FPGA_CLOCK_HZ)
                / 1_000_000_000;
            s.set_uptime_cycles(u64::try_from(cycles).unwrap_or(u64::MAX));
            let spread = s.bus().stream_on_spread();
            if spread.is_some() && spread != reported {
                reported = spread;
                if let Some(sp) = spread {
                    let _ = writeln!(
                        std::io::stderr(),
                        "firmware-shim: stream on: {} buses started within {:.2} us \
                         (starts {:.2} us, ends {:.2} us apart; last bus {})",
                        sp.buses,
                        sp.ns() as f64 / 1e3,
                        sp.start_ns as f64 / 1e3,
                        sp.end_ns as f64 / 1e3,
                        sp.latest
                    );
                }
            }
            true
        },
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bus_lists_parse_and_bad_ones_are_named() {
        assert_eq!(Buses::parse("sim:6").unwrap(), Buses::Sim(6));
        assert_eq!(
            Buses::parse("/dev/i2c-1,/dev/i2c-2").unwrap(),
            Buses::Devices(vec!["/dev/i2c-1".into(), "/dev/i2c-2".into()])
        );
        for (bad, says) in [
            ("sim:0", "1 to 54"),
            ("sim:x", "`x`"),
            ("/dev/i2c-1,,/dev/i2c-3", "empty bus path"),
        ] {
            let e = format!("{:#}", Buses::parse(bad).unwrap_err());
            assert!(e.contains(says), "{bad}: {e}");
        }
    }
}
