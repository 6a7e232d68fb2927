//! A seeded fault injector that wraps any link half: bit flips at a bit error rate, dropped,
//! duplicated, reordered and truncated buffers, and stalls. The same seed gives the same faults,
//! and [`FaultStats`] says exactly what was done, so tests can predict the decoder's counts.
//!
//! [`FaultInjector::apply`] works on buffers directly (offline streams, recordings);
//! [`FaultyRx`] and [`FaultyTx`] wrap a link's receive or send half.

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::Duration;

use bytes::{Bytes, BytesMut};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::clock::Clock;
use super::{LinkError, LinkRx, LinkTx};

/// Fault rates. Probabilities are per buffer, except the bit error rate (per bit).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FaultConfig {
    /// Seed of the fault sequence.
    pub seed: u64,
    /// Probability that any one bit is flipped.
    pub bit_error_rate: f64,
    /// Probability that a buffer is lost.
    pub drop: f64,
    /// Probability that a buffer is delivered twice.
    pub duplicate: f64,
    /// Probability that a buffer is held back and delivered after the next one.
    pub reorder: f64,
    /// Probability that a buffer loses a random-length tail.
    pub truncate: f64,
    /// Probability that the link stalls before a buffer.
    pub stall: f64,
    /// How long a stall lasts.
    pub stall_for: Duration,
}

impl FaultConfig {
    /// No faults, with the given seed: set the rates you need on top.
    pub fn seeded(seed: u64) -> Self {
        Self {
            seed,
            ..Self::default()
        }
    }

    fn check(&self) -> Result<(), LinkError> {
        let rates = [
            ("bit_error_rate", self.bit_error_rate),
            ("drop", self.drop),
            ("duplicate", self.duplicate),
            ("reorder", self.reorder),
            ("truncate", self.truncate),
            ("stall", self.stall),
        ];
        for (name, p) in rates {
            if !(0.0..=1.0).contains(&p) {
                return Err(LinkError::Config(format!(
                    "fault rate {name} = {p} is not a probability in [0, 1]"
                )));
            }
        }
        Ok(())
    }
}

/// What the injector did.
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FaultStats {
    /// Buffers that went in.
    pub buffers: u64,
    /// Bits flipped.
    pub bits_flipped: u64,
    /// Buffers with at least one flipped bit.
    pub buffers_corrupted: u64,
    /// Buffers dropped.
    pub dropped: u64,
    /// Bytes in dropped buffers.
    pub dropped_bytes: u64,
    /// Buffers delivered twice.
    pub duplicated: u64,
    /// Buffers swapped with their successor.
    pub reordered: u64,
    /// Buffers truncated.
    pub truncated: u64,
    /// Bytes cut off by truncation.
    pub truncated_bytes: u64,
    /// Stalls.
    pub stalls: u64,
}

/// The fault decisions, independent of any link.
#[derive(Debug, Clone)]
pub struct FaultInjector {
    config: FaultConfig,
    rng: ChaCha8Rng,
    held: Option<Bytes>,
    stats: FaultStats,
}

impl FaultInjector {
    /// An injector with `config`'s rates and seed.
    pub fn new(config: FaultConfig) -> Result<Self, LinkError> {
        config.check()?;
        Ok(Self {
            config,
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            held: None,
            stats: FaultStats::default(),
        })
    }

    /// What was done so far.
    pub fn stats(&self) -> FaultStats {
        self.stats
    }

    /// Whether a stall happens now (drawn once per buffer by the link wrappers).
    pub fn stall_now(&mut self) -> bool {
        let stall = self.chance(self.config.stall);
        self.stats.stalls += u64::from(stall);
        stall
    }

    fn chance(&mut self, p: f64) -> bool {
        p > 0.0 && self.rng.random::<f64>() < p
    }

    /// Pass one buffer through: zero, one or two buffers come out (in order), possibly a
    /// previously held one among them.
    pub fn apply(&mut self, buf: Bytes) -> Vec<Bytes> {
        let mut out = self.apply_inner(buf);
        // A buffer truncated to nothing is not delivered at all (links never deliver empties).
        out.retain(|b| !b.is_empty());
        out
    }

    fn apply_inner(&mut self, buf: Bytes) -> Vec<Bytes> {
        self.stats.buffers += 1;
        let mut out = Vec::with_capacity(2);
        if self.chance(self.config.drop) {
            self.stats.dropped += 1;
            self.stats.dropped_bytes += buf.len() as u64;
            out.extend(self.held.take());
            return out;
        }
        let mut buf = self.flip_bits(buf);
        if !buf.is_empty() && self.chance(self.config.truncate) {
            let keep = self.rng.random_range(0..buf.len());
            self.stats.truncated += 1;
            self.stats.truncated_bytes += (buf.len() - keep) as u64;
            buf.truncate(keep);
        }
        let copies = if self.chance(self.config.duplicate) {
            self.stats.duplicated += 1;
            2
        } else {
            1
        };
        if self.held.is_none() && self.chance(self.config.reorder) {
            self.stats.reordered += 1;
            self.held = Some(buf.clone());
            if copies == 2 {
                out.push(buf);
            }
            return out;
        }
        for _ in 0..copies {
            out.push(buf.clone());
        }
        out.extend(self.held.take());
        out
    }

    /// Release a buffer still held for reordering (end of stream).
    pub fn flush(&mut self) -> Option<Bytes> {
        self.held.take().filter(|b| !b.is_empty())
    }

    fn flip_bits(&mut self, buf: Bytes) -> Bytes {
        let ber = self.config.bit_error_rate;
        if ber <= 0.0 || buf.is_empty() {
            return buf;
        }
        let bits = buf.len() as u64 * 8;
        let mut at = self.next_gap(ber);
        if at >= bits {
            return buf;
        }
        let mut owned = BytesMut::from(&buf[..]);
        while at < bits {
            owned[(at / 8) as usize] ^= 1 << (at % 8);
            self.stats.bits_flipped += 1;
            at = at.saturating_add(1).saturating_add(self.next_gap(ber));
        }
        self.stats.buffers_corrupted += 1;
        owned.freeze()
    }

    /// Bits until the next error: geometric with parameter `ber`.
    fn next_gap(&mut self, ber: f64) -> u64 {
        if ber >= 1.0 {
            return 0;
        }
        let u: f64 = self.rng.random::<f64>();
        let gap = (1.0 - u).ln() / (1.0 - ber).ln();
        if gap.is_finite() && gap < u64::MAX as f64 {
            gap as u64
        } else {
            u64::MAX
        }
    }
}

/// A receive half with faults.
#[derive(Debug)]
pub struct FaultyRx<R> {
    inner: R,
    faults: FaultInjector,
    clock: Arc<dyn Clock>,
    ready: VecDeque<Bytes>,
    stall_left: Duration,
}

impl<R: LinkRx> FaultyRx<R> {
    /// Wrap `inner`; stalls pass on `clock`.
    pub fn new(inner: R, config: FaultConfig, clock: Arc<dyn Clock>) -> Result<Self, LinkError> {
        Ok(Self {
            inner,
            faults: FaultInjector::new(config)?,
            clock,
            ready: VecDeque::new(),
            stall_left: Duration::ZERO,
        })
    }

    /// What was done so far.
    pub fn stats(&self) -> FaultStats {
        self.faults.stats()
    }

    /// The wrapped half.
    pub fn into_inner(self) -> R {
        self.inner
    }
}

impl<R: LinkRx> LinkRx for FaultyRx<R> {
    fn recv(&mut self, timeout: Duration) -> Result<Bytes, LinkError> {
        loop {
            if let Some(b) = self.ready.pop_front() {
                return Ok(b);
            }
            if self.stall_left.is_zero() && self.faults.stall_now() {
                self.stall_left = self.faults.config.stall_for;
            }
            if !self.stall_left.is_zero() {
                if self.stall_left > timeout {
                    self.clock.sleep(timeout);
                    self.stall_left -= timeout;
                    return Err(LinkError::Timeout {
                        after: timeout,
                        done: 0,
                    });
                }
                self.clock.sleep(self.stall_left);
                self.stall_left = Duration::ZERO;
            }
            match self.inner.recv(timeout) {
                Ok(buf) => self.ready.extend(self.faults.apply(buf)),
                Err(LinkError::Closed) => match self.faults.flush() {
                    Some(held) => return Ok(held),
                    None => return Err(LinkError::Closed),
                },
                Err(e) => return Err(e),
            }
        }
    }
}

/// A send half with faults (each send is one buffer).
#[derive(Debug)]
pub struct FaultyTx<T> {
    inner: T,
    faults: FaultInjector,
    clock: Arc<dyn Clock>,
}

impl<T: LinkTx> FaultyTx<T> {
    /// Wrap `inner`; stalls pass on `clock`.
    pub fn new(inner: T, config: FaultConfig, clock: Arc<dyn Clock>) -> Result<Self, LinkError> {
        Ok(Self {
            inner,
            faults: FaultInjector::new(config)?,
            clock,
        })
    }

    /// What was done so far.
    pub fn stats(&self) -> FaultStats {
        self.faults.stats()
    }

    /// Send a buffer held for reordering, then give the wrapped half back.
    pub fn finish(mut self, timeout: Duration) -> Result<T, LinkError> {
        if let Some(held) = self.faults.flush() {
            self.inner.send(&held, timeout)?;
        }
        Ok(self.inner)
    }
}

impl<T: LinkTx> LinkTx for FaultyTx<T> {
    fn send(&mut self, bytes: &[u8], timeout: Duration) -> Result<(), LinkError> {
        if self.faults.stall_now() {
            self.clock.sleep(self.faults.config.stall_for);
        }
        for buf in self.faults.apply(Bytes::copy_from_slice(bytes)) {
            self.inner.send(&buf, timeout)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn buffers(n: u8) -> Vec<Bytes> {
        (0..n).map(|i| Bytes::from(vec![i; 100])).collect()
    }

    fn run(config: FaultConfig, input: Vec<Bytes>) -> (Vec<Bytes>, FaultStats) {
        let mut f = FaultInjector::new(config).unwrap();
        let mut out: Vec<Bytes> = input.into_iter().flat_map(|b| f.apply(b)).collect();
        out.extend(f.flush());
        (out, f.stats())
    }

    #[test]
    fn same_seed_same_faults() {
        let cfg = FaultConfig {
            bit_error_rate: 1e-3,
            drop: 0.1,
            duplicate: 0.1,
            reorder: 0.1,
            truncate: 0.1,
            ..FaultConfig::seeded(7)
        };
        assert_eq!(run(cfg, buffers(50)), run(cfg, buffers(50)));
        let other = FaultConfig { seed: 8, ..cfg };
        assert_ne!(run(cfg, buffers(50)).0, run(other, buffers(50)).0);
    }

    #[test]
    fn bit_error_rate_is_respected() {
        let cfg = FaultConfig {
            bit_error_rate: 1e-4,
            ..FaultConfig::seeded(1)
        };
        let input: Vec<Bytes> = (0..100).map(|_| Bytes::from(vec![0u8; 12_500])).collect(); // 10 Mbit
        let (out, stats) = run(cfg, input);
        let ones: u64 = out
            .iter()
            .flat_map(|b| b.iter())
            .map(|b| u64::from(b.count_ones()))
            .sum();
        assert_eq!(ones, stats.bits_flipped);
        assert!(
            (800..1200).contains(&stats.bits_flipped),
            "expected ~1000 flips, got {}",
            stats.bits_flipped
        );
    }

    #[test]
    fn drop_duplicate_reorder_truncate_are_counted() {
        let cfg = FaultConfig {
            drop: 0.2,
            duplicate: 0.2,
            reorder: 0.2,
            truncate: 0.2,
            ..FaultConfig::seeded(3)
        };
        let (out, s) = run(cfg, buffers(200));
        let delivered_bytes: u64 = out.iter().map(|b| b.len() as u64).sum();
        assert!(
            s.dropped > 0 && s.duplicated > 0 && s.reordered > 0 && s.truncated > 0,
            "{s:?}"
        );
        // Every byte is accounted for: in minus dropped minus cut plus duplicated copies. Empty
        // truncations vanish, so compare with what the copies actually carried.
        let dup_extra: u64 = {
            let mut seen = std::collections::HashSet::new();
            out.iter()
                .filter(|b| !seen.insert((b.as_ptr(), b.len())))
                .map(|b| b.len() as u64)
                .sum()
        };
        assert_eq!(
            delivered_bytes,
            200 * 100 - s.dropped_bytes - s.truncated_bytes + dup_extra
        );
    }

    #[test]
    fn rates_outside_0_1_are_refused() {
        let err = FaultInjector::new(FaultConfig {
            drop: 1.5,
            ..FaultConfig::default()
        })
        .unwrap_err();
        assert!(err.to_string().contains("drop"), "{err}");
    }
}
