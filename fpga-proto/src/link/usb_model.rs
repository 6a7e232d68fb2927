//! A USB 3 bulk-endpoint model, for instruments on smaller boards that stream over USB.
//!
//! The device side splits each send into bulk packets of `max_packet` bytes (1024 at
//! SuperSpeed); the last is short, or, when the send is a whole number of packets and
//! `zero_length_packets` is on, a zero-length packet (ZLP) follows to end the transfer, as the
//! USB specification requires of a device that ends a transfer on a packet boundary. The host side
//! submits transfers of `transfer_size` bytes (a multiple of `max_packet`): a transfer completes
//! when it is full, or early on a short packet or a ZLP. A receive that times out with part of a
//! transfer filled returns what arrived, as libusb reports the bytes transferred.

use std::time::Duration;

use bytes::{Bytes, BytesMut};

use super::ring::{self, Overflow, RingConfig, RingRx, RingTx};
use super::{LinkError, LinkRx, LinkTx};

/// The bulk model's settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UsbModelConfig {
    /// wMaxPacketSize of the bulk endpoint.
    pub max_packet: usize,
    /// Bytes per host transfer (a multiple of `max_packet`).
    pub transfer_size: usize,
    /// Packets the device can have queued before it must wait (its endpoint FIFO).
    pub queued_packets: usize,
    /// End a transfer that falls on a packet boundary with a ZLP.
    pub zero_length_packets: bool,
}

impl Default for UsbModelConfig {
    fn default() -> Self {
        Self {
            max_packet: 1024,
            transfer_size: 1 << 20,
            queued_packets: 4096,
            zero_length_packets: true,
        }
    }
}

/// Packet and transfer counters.
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct UsbModelStats {
    /// Bulk packets the device sent, ZLPs included.
    pub packets: u64,
    /// Short packets (shorter than max_packet, not zero).
    pub short_packets: u64,
    /// Zero-length packets.
    pub zero_length_packets: u64,
    /// Transfers the host completed.
    pub transfers: u64,
    /// Transfers that completed because they were full.
    pub full_transfers: u64,
}

/// Create a USB bulk link model.
pub fn channel(config: UsbModelConfig) -> Result<(UsbModelTx, UsbModelRx), LinkError> {
    if config.max_packet == 0
        || config.transfer_size == 0
        || !config.transfer_size.is_multiple_of(config.max_packet)
    {
        return Err(LinkError::Config(format!(
            "USB transfer size {} must be a non-zero multiple of the packet size {}",
            config.transfer_size, config.max_packet
        )));
    }
    let ring = RingConfig {
        buffers: config.queued_packets,
        buffer_size: config.max_packet,
        overflow: Overflow::Backpressure,
    };
    let (tx, rx) = ring::channel(ring)?;
    Ok((
        UsbModelTx {
            ring: tx,
            config,
            stats: UsbModelStats::default(),
        },
        UsbModelRx {
            ring: rx,
            config,
            partial: BytesMut::new(),
            stats: UsbModelStats::default(),
        },
    ))
}

/// The device (sending) side.
#[derive(Debug)]
pub struct UsbModelTx {
    ring: RingTx,
    config: UsbModelConfig,
    stats: UsbModelStats,
}

impl UsbModelTx {
    /// Device-side counters (packets, short packets, ZLPs).
    pub fn stats(&self) -> UsbModelStats {
        self.stats
    }
}

impl LinkTx for UsbModelTx {
    fn send(&mut self, bytes: &[u8], timeout: Duration) -> Result<(), LinkError> {
        let mp = self.config.max_packet;
        self.ring.send(bytes, timeout)?;
        let full = bytes.len() / mp;
        let short = usize::from(!bytes.len().is_multiple_of(mp));
        self.stats.packets += (full + short) as u64;
        self.stats.short_packets += short as u64;
        if short == 0 && self.config.zero_length_packets {
            // An empty send is a ZLP on its own: the ring carries it as an empty buffer.
            self.ring.send_empty(timeout)?;
            self.stats.packets += 1;
            self.stats.zero_length_packets += 1;
        }
        Ok(())
    }
}

/// The host (receiving) side.
#[derive(Debug)]
pub struct UsbModelRx {
    ring: RingRx,
    config: UsbModelConfig,
    partial: BytesMut,
    stats: UsbModelStats,
}

impl UsbModelRx {
    /// Host-side counters (transfers).
    pub fn stats(&self) -> UsbModelStats {
        self.stats
    }
}

impl LinkRx for UsbModelRx {
    fn recv(&mut self, timeout: Duration) -> Result<Bytes, LinkError> {
        let deadline = std::time::Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            let packet = match self.ring.recv(left) {
                Ok(p) => p,
                Err(e @ (LinkError::Timeout { .. } | LinkError::Closed)) => {
                    if self.partial.is_empty() {
                        return Err(e);
                    }
                    self.stats.transfers += 1;
                    return Ok(self.partial.split().freeze());
                }
                Err(e) => return Err(e),
            };
            let short = packet.len() < self.config.max_packet;
            self.partial.extend_from_slice(&packet);
            let full = self.partial.len() >= self.config.transfer_size;
            if (short || full) && !self.partial.is_empty() {
                self.stats.transfers += 1;
                self.stats.full_transfers += u64::from(full);
                return Ok(self.partial.split().freeze());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: Duration = Duration::from_millis(50);

    fn model(transfer_size: usize) -> (UsbModelTx, UsbModelRx) {
        channel(UsbModelConfig {
            max_packet: 1024,
            transfer_size,
            queued_packets: 64,
            zero_length_packets: true,
        })
        .unwrap()
    }

    #[test]
    fn short_packet_ends_the_transfer() {
        let (mut tx, mut rx) = model(8192);
        tx.send(&[1u8; 2500], T).unwrap();
        assert_eq!(rx.recv(T).unwrap().len(), 2500);
        assert_eq!(
            tx.stats(),
            UsbModelStats {
                packets: 3,
                short_packets: 1,
                ..UsbModelStats::default()
            }
        );
    }

    #[test]
    fn packet_boundary_needs_a_zlp() {
        let (mut tx, mut rx) = model(8192);
        tx.send(&[2u8; 2048], T).unwrap();
        tx.send(&[3u8; 100], T).unwrap();
        assert_eq!(
            rx.recv(T).unwrap().len(),
            2048,
            "the ZLP ended the first transfer"
        );
        assert_eq!(rx.recv(T).unwrap().len(), 100);
        assert_eq!(tx.stats().zero_length_packets, 1);
    }

    #[test]
    fn full_transfer_completes_without_a_short_packet() {
        let (mut tx, mut rx) = model(2048);
        tx.send(&[4u8; 5000], T).unwrap();
        let lens: Vec<usize> = (0..3).map(|_| rx.recv(T).unwrap().len()).collect();
        assert_eq!(lens, [2048, 2048, 904]);
        assert_eq!(rx.stats().full_transfers, 2);
    }

    #[test]
    fn without_zlps_a_boundary_transfer_waits_for_the_timeout() {
        let (mut tx, mut rx) = channel(UsbModelConfig {
            zero_length_packets: false,
            transfer_size: 8192,
            ..UsbModelConfig::default()
        })
        .unwrap();
        tx.send(&[5u8; 1024], T).unwrap();
        assert_eq!(
            rx.recv(Duration::from_millis(5)).unwrap().len(),
            1024,
            "partial transfer on timeout"
        );
    }

    #[test]
    fn transfer_size_must_be_packet_multiple() {
        assert!(
            channel(UsbModelConfig {
                transfer_size: 1000,
                ..UsbModelConfig::default()
            })
            .is_err()
        );
    }
}
