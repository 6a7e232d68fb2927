//! A PCIe card-to-host link model: the DMA [`ring`] behind a wire with a payload
//! bandwidth cap (default 5.25 GB/s, a PCIe Gen3 x8 link after TLP overhead).
//!
//! Each send occupies the wire for `bytes / payload_bytes_per_s` on the model's [`Clock`]; the
//! sender is held back while the wire is busy more than `max_lead` ahead of its clock, so a
//! sender that produces faster than the link is paced to the link's rate. With a
//! [`ManualClock`](super::clock::ManualClock) the pacing is exact and costs no real time. Bytes
//! that clear the wire land in the ring, whose overflow policy and counters apply.

use std::sync::Arc;
use std::time::Duration;

use bytes::Bytes;

use super::clock::Clock;
use super::ring::{self, RingConfig, RingRx, RingStats, RingTx};
use super::{LinkError, LinkRx, LinkTx};

/// The PCIe model's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PcieConfig {
    /// Host DMA ring.
    pub ring: RingConfig,
    /// Payload bandwidth of the wire, bytes per second.
    pub payload_bytes_per_s: f64,
    /// How far the wire may be booked ahead of the sender's clock before it is made to wait.
    pub max_lead: Duration,
}

impl Default for PcieConfig {
    fn default() -> Self {
        Self {
            ring: RingConfig::default(),
            payload_bytes_per_s: 5.25e9,
            max_lead: Duration::from_millis(1),
        }
    }
}

/// Counters of the wire (the ring keeps its own).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PcieStats {
    /// Bytes that crossed the wire.
    pub bytes: u64,
    /// Time the wire was busy.
    pub busy: Duration,
    /// Time the sender was held back by the bandwidth cap.
    pub throttled: Duration,
    /// The ring's counters, including overflows.
    pub ring: RingStats,
}

/// Create a PCIe link model on `clock`.
pub fn channel(config: PcieConfig, clock: Arc<dyn Clock>) -> Result<(PcieTx, PcieRx), LinkError> {
    if !(config.payload_bytes_per_s.is_finite() && config.payload_bytes_per_s > 0.0) {
        return Err(LinkError::Config(format!(
            "PCIe payload bandwidth must be a positive number of bytes per second, got {}",
            config.payload_bytes_per_s
        )));
    }
    let (tx, rx) = ring::channel(config.ring)?;
    Ok((
        PcieTx {
            ring: tx,
            config,
            clock,
            wire_free_at: Duration::ZERO,
            stats: PcieStats::default(),
        },
        PcieRx { ring: rx },
    ))
}

/// The card's sending half.
#[derive(Debug)]
pub struct PcieTx {
    ring: RingTx,
    config: PcieConfig,
    clock: Arc<dyn Clock>,
    wire_free_at: Duration,
    stats: PcieStats,
}

impl PcieTx {
    /// Wire and ring counters.
    pub fn stats(&self) -> PcieStats {
        PcieStats {
            ring: self.ring.stats(),
            ..self.stats
        }
    }

    /// Wire time for `n` bytes.
    pub fn wire_time(&self, n: usize) -> Duration {
        Duration::from_secs_f64(n as f64 / self.config.payload_bytes_per_s)
    }
}

impl LinkTx for PcieTx {
    fn send(&mut self, bytes: &[u8], timeout: Duration) -> Result<(), LinkError> {
        let now = self.clock.now();
        let start = self.wire_free_at.max(now);
        let wait = start
            .saturating_sub(now)
            .saturating_sub(self.config.max_lead);
        if wait > timeout {
            return Err(LinkError::Timeout {
                after: timeout,
                done: 0,
            });
        }
        if !wait.is_zero() {
            self.clock.sleep(wait);
            self.stats.throttled += wait;
        }
        let busy = self.wire_time(bytes.len());
        self.wire_free_at = start + busy;
        self.stats.busy += busy;
        self.stats.bytes += bytes.len() as u64;
        self.ring.send(bytes, timeout - wait)
    }
}

/// The host's receiving half.
#[derive(Debug)]
pub struct PcieRx {
    ring: RingRx,
}

impl PcieRx {
    /// The ring's counters.
    pub fn stats(&self) -> RingStats {
        self.ring.stats()
    }
}

impl LinkRx for PcieRx {
    fn recv(&mut self, timeout: Duration) -> Result<Bytes, LinkError> {
        self.ring.recv(timeout)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::clock::ManualClock;
    use crate::link::ring::Overflow;

    #[test]
    fn pacing_follows_the_bandwidth_cap_exactly() {
        let clock = ManualClock::new();
        let config = PcieConfig {
            ring: RingConfig {
                buffers: 1024,
                buffer_size: 1 << 20,
                overflow: Overflow::Backpressure,
            },
            payload_bytes_per_s: 1e9,
            max_lead: Duration::ZERO,
        };
        let (mut tx, _rx) = channel(config, Arc::new(clock.clone())).unwrap();
        let chunk = vec![0u8; 1_000_000];
        for _ in 0..100 {
            tx.send(&chunk, Duration::from_secs(1)).unwrap();
        }
        // 100 MB at 1 GB/s: the sender was held until the 99th send's wire time had passed.
        assert_eq!(clock.now(), Duration::from_millis(99));
        let s = tx.stats();
        assert_eq!(s.bytes, 100_000_000);
        assert_eq!(s.busy, Duration::from_millis(100));
        assert_eq!(s.throttled, Duration::from_millis(99));
    }

    #[test]
    fn slow_host_overflows_the_ring_and_it_is_counted() {
        let clock = ManualClock::new();
        let config = PcieConfig {
            ring: RingConfig {
                buffers: 4,
                buffer_size: 4096,
                overflow: Overflow::Overwrite,
            },
            ..PcieConfig::default()
        };
        let (mut tx, rx) = channel(config, Arc::new(clock)).unwrap();
        for _ in 0..10 {
            tx.send(&[7u8; 4096], Duration::from_secs(1)).unwrap();
        }
        let s = rx.stats();
        assert_eq!((s.buffers_completed, s.buffers_overwritten), (10, 6));
    }

    #[test]
    fn invalid_bandwidth_is_refused() {
        let err = channel(
            PcieConfig {
                payload_bytes_per_s: 0.0,
                ..PcieConfig::default()
            },
            Arc::new(ManualClock::new()),
        )
        .unwrap_err();
        assert!(err.to_string().contains("bandwidth"), "{err}");
    }
}
