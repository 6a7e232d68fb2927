//! An in-process ring of fixed-size DMA-like buffers (the host memory a PCIe card writes into).
//!
//! The sender's bytes fill buffers of `buffer_size`; a buffer is completed when it is full or
//! when a [`LinkTx::send`] call ends (the end of an AXI-stream packet, as XDMA's C2H channel
//! completes a descriptor early on TLAST). Completed buffers wait in a ring of `buffers` slots
//! until the host takes them. When the ring is full the [`Overflow`] policy, chosen at run time,
//! applies: [`Overflow::Backpressure`] makes the sender wait (up to its timeout);
//! [`Overflow::Overwrite`] drops the oldest unread buffer and counts it (LitePCIe's loop mode).

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use bytes::{Bytes, BytesMut};

use super::{LinkError, LinkRx, LinkTx};

/// What happens when the sender completes a buffer and every slot is full.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Overflow {
    /// The sender waits for the host to free a slot.
    #[default]
    Backpressure,
    /// The oldest unread buffer is overwritten; the loss is counted.
    Overwrite,
}

/// Ring geometry and overflow policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RingConfig {
    /// Number of slots.
    pub buffers: usize,
    /// Bytes per slot.
    pub buffer_size: usize,
    /// Policy when all slots are full.
    pub overflow: Overflow,
}

impl Default for RingConfig {
    /// 64 slots of 4 MiB with backpressure.
    fn default() -> Self {
        Self {
            buffers: 64,
            buffer_size: 4 << 20,
            overflow: Overflow::Backpressure,
        }
    }
}

impl RingConfig {
    fn check(&self) -> Result<(), LinkError> {
        if self.buffers == 0 || self.buffer_size == 0 {
            return Err(LinkError::Config(format!(
                "ring needs at least one buffer of at least one byte (got {} x {} bytes)",
                self.buffers, self.buffer_size
            )));
        }
        Ok(())
    }
}

/// Ring counters.
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RingStats {
    /// Buffers completed by the sender.
    pub buffers_completed: u64,
    /// Bytes completed by the sender.
    pub bytes_completed: u64,
    /// Buffers taken by the host.
    pub buffers_received: u64,
    /// Bytes taken by the host.
    pub bytes_received: u64,
    /// Buffers overwritten before the host read them.
    pub buffers_overwritten: u64,
    /// Bytes in overwritten buffers.
    pub bytes_overwritten: u64,
    /// Times the sender had to wait for a free slot.
    pub backpressure_waits: u64,
    /// Most slots in use at once.
    pub high_water: u64,
}

#[derive(Debug, Default)]
struct State {
    slots: VecDeque<Bytes>,
    tx_closed: bool,
    rx_closed: bool,
    stats: RingStats,
}

#[derive(Debug, Default)]
struct Shared {
    state: Mutex<State>,
    readable: Condvar,
    writable: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        // A panic while holding the lock cannot leave the queue half-updated; keep going.
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// Create a ring; the sender half is the FPGA's DMA engine, the receiver half the host.
pub fn channel(config: RingConfig) -> Result<(RingTx, RingRx), LinkError> {
    config.check()?;
    let shared = Arc::new(Shared::default());
    Ok((
        RingTx {
            shared: shared.clone(),
            config,
            fill: BytesMut::with_capacity(config.buffer_size),
        },
        RingRx { shared },
    ))
}

/// The sending (device) half of a ring.
#[derive(Debug)]
pub struct RingTx {
    shared: Arc<Shared>,
    config: RingConfig,
    fill: BytesMut,
}

impl RingTx {
    /// Counters so far.
    pub fn stats(&self) -> RingStats {
        self.shared.lock().stats
    }

    /// The ring's configuration.
    pub fn config(&self) -> RingConfig {
        self.config
    }

    /// Complete the buffer being filled, if any.
    fn complete(&mut self, deadline: Instant, timeout: Duration) -> Result<(), LinkError> {
        self.push_fill(deadline, timeout, false)
    }

    /// Complete an empty buffer (a USB zero-length packet in the bulk model).
    pub(crate) fn send_empty(&mut self, timeout: Duration) -> Result<(), LinkError> {
        self.push_fill(Instant::now() + timeout, timeout, true)
    }

    fn push_fill(
        &mut self,
        deadline: Instant,
        timeout: Duration,
        even_empty: bool,
    ) -> Result<(), LinkError> {
        if self.fill.is_empty() && !even_empty {
            return Ok(());
        }
        let mut st = self.shared.lock();
        if st.rx_closed {
            return Err(LinkError::Closed);
        }
        while st.slots.len() >= self.config.buffers {
            match self.config.overflow {
                Overflow::Overwrite => {
                    if let Some(old) = st.slots.pop_front() {
                        st.stats.buffers_overwritten += 1;
                        st.stats.bytes_overwritten += old.len() as u64;
                    }
                }
                Overflow::Backpressure => {
                    let now = Instant::now();
                    if now >= deadline {
                        return Err(LinkError::Timeout {
                            after: timeout,
                            done: 0,
                        });
                    }
                    st.stats.backpressure_waits += 1;
                    st = self
                        .shared
                        .writable
                        .wait_timeout(st, deadline - now)
                        .unwrap_or_else(|p| p.into_inner())
                        .0;
                    if st.rx_closed {
                        return Err(LinkError::Closed);
                    }
                }
            }
        }
        let buf = self.fill.split().freeze();
        st.stats.buffers_completed += 1;
        st.stats.bytes_completed += buf.len() as u64;
        st.slots.push_back(buf);
        st.stats.high_water = st.stats.high_water.max(st.slots.len() as u64);
        drop(st);
        self.shared.readable.notify_one();
        self.fill.reserve(self.config.buffer_size);
        Ok(())
    }
}

impl LinkTx for RingTx {
    fn send(&mut self, mut bytes: &[u8], timeout: Duration) -> Result<(), LinkError> {
        let deadline = Instant::now() + timeout;
        let total = bytes.len();
        while !bytes.is_empty() {
            let room = self.config.buffer_size - self.fill.len();
            let n = room.min(bytes.len());
            self.fill.extend_from_slice(&bytes[..n]);
            bytes = &bytes[n..];
            if self.fill.len() == self.config.buffer_size {
                self.complete(deadline, timeout)
                    .map_err(|e| self.abandon(e, total - bytes.len()))?;
            }
        }
        self.complete(deadline, timeout)
            .map_err(|e| self.abandon(e, total))
    }
}

impl RingTx {
    /// A send failed with the bytes up to `consumed` taken from the caller: the buffer being
    /// filled was not accepted, so drop it and report exactly the bytes that were.
    fn abandon(&mut self, e: LinkError, consumed: usize) -> LinkError {
        let done = consumed - self.fill.len();
        self.fill.clear();
        with_done(e, done)
    }
}

fn with_done(e: LinkError, done: usize) -> LinkError {
    match e {
        LinkError::Timeout { after, .. } => LinkError::Timeout { after, done },
        other => other,
    }
}

impl Drop for RingTx {
    fn drop(&mut self) {
        self.shared.lock().tx_closed = true;
        self.shared.readable.notify_all();
    }
}

/// The receiving (host) half of a ring.
#[derive(Debug)]
pub struct RingRx {
    shared: Arc<Shared>,
}

impl RingRx {
    /// Counters so far.
    pub fn stats(&self) -> RingStats {
        self.shared.lock().stats
    }

    /// Slots holding unread buffers.
    pub fn pending(&self) -> usize {
        self.shared.lock().slots.len()
    }
}

impl LinkRx for RingRx {
    fn recv(&mut self, timeout: Duration) -> Result<Bytes, LinkError> {
        let deadline = Instant::now() + timeout;
        let mut st = self.shared.lock();
        loop {
            if let Some(buf) = st.slots.pop_front() {
                st.stats.buffers_received += 1;
                st.stats.bytes_received += buf.len() as u64;
                drop(st);
                self.shared.writable.notify_one();
                return Ok(buf);
            }
            if st.tx_closed {
                return Err(LinkError::Closed);
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(LinkError::Timeout {
                    after: timeout,
                    done: 0,
                });
            }
            st = self
                .shared
                .readable
                .wait_timeout(st, deadline - now)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }
}

impl Drop for RingRx {
    fn drop(&mut self) {
        self.shared.lock().rx_closed = true;
        self.shared.writable.notify_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: Duration = Duration::from_millis(50);

    #[test]
    fn buffers_fill_and_complete_at_end_of_send() {
        let (mut tx, mut rx) = channel(RingConfig {
            buffers: 8,
            buffer_size: 10,
            overflow: Overflow::Backpressure,
        })
        .unwrap();
        tx.send(&[1u8; 25], T).unwrap();
        let lens: Vec<usize> = (0..3).map(|_| rx.recv(T).unwrap().len()).collect();
        assert_eq!(lens, [10, 10, 5]);
        assert!(rx.recv(Duration::from_millis(1)).unwrap_err().is_timeout());
        assert_eq!(tx.stats().buffers_completed, 3);
        assert_eq!(rx.stats().bytes_received, 25);
    }

    #[test]
    fn backpressure_times_out_and_reports_bytes_done() {
        let (mut tx, _rx) = channel(RingConfig {
            buffers: 2,
            buffer_size: 4,
            overflow: Overflow::Backpressure,
        })
        .unwrap();
        let err = tx.send(&[0u8; 12], Duration::from_millis(5)).unwrap_err();
        match err {
            LinkError::Timeout { done, .. } => assert_eq!(done, 8, "two slots of 4 bytes went in"),
            other => panic!("expected a timeout, got {other}"),
        }
        assert_eq!(tx.stats().backpressure_waits, 1);
    }

    #[test]
    fn overwrite_drops_oldest_and_counts() {
        let (mut tx, mut rx) = channel(RingConfig {
            buffers: 2,
            buffer_size: 4,
            overflow: Overflow::Overwrite,
        })
        .unwrap();
        for i in 0..5u8 {
            tx.send(&[i; 4], T).unwrap();
        }
        assert_eq!(rx.recv(T).unwrap()[0], 3);
        assert_eq!(rx.recv(T).unwrap()[0], 4);
        let s = rx.stats();
        assert_eq!((s.buffers_overwritten, s.bytes_overwritten), (3, 12));
    }

    #[test]
    fn closing_either_end_is_seen() {
        let (tx, mut rx) = channel(RingConfig::default()).unwrap();
        drop(tx);
        assert!(matches!(rx.recv(T), Err(LinkError::Closed)));
        let (mut tx, rx) = channel(RingConfig::default()).unwrap();
        drop(rx);
        assert!(matches!(tx.send(b"x", T), Err(LinkError::Closed)));
    }

    #[test]
    fn zero_sized_ring_is_refused() {
        let err = channel(RingConfig {
            buffers: 0,
            buffer_size: 8,
            overflow: Overflow::Overwrite,
        })
        .unwrap_err();
        assert!(err.to_string().contains("at least one buffer"), "{err}");
    }

    #[test]
    fn threads_stream_through_a_small_ring() {
        let (mut tx, mut rx) = channel(RingConfig {
            buffers: 3,
            buffer_size: 1000,
            overflow: Overflow::Backpressure,
        })
        .unwrap();
        let sender = std::thread::spawn(move || {
            for i in 0..200u32 {
                tx.send(&i.to_le_bytes().repeat(300), Duration::from_secs(5))
                    .unwrap();
            }
        });
        let mut got = Vec::new();
        while let Ok(b) = rx.recv(Duration::from_secs(5)) {
            got.extend_from_slice(&b);
        }
        sender.join().unwrap();
        assert_eq!(got.len(), 200 * 1200);
        assert!(
            got.chunks(1200)
                .enumerate()
                .all(|(i, c)| c[..4] == (i as u32).to_le_bytes())
        );
    }
}
