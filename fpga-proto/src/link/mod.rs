//! Links: how bytes travel between the FPGA and the host.
//!
//! One small pair of traits, [`LinkTx`] (send half) and [`LinkRx`] (receive half), each call with
//! an explicit timeout. Stream links hand received bytes over as [`Bytes`] buffers, which the
//! [`Decoder`](crate::Decoder) slices without copying. Implementations:
//! - [`ring`]: an in-process ring of fixed-size DMA-like buffers, backpressure or
//!   overwrite-and-count on overflow (as XDMA's descriptor ring and LitePCIe's loop mode);
//! - [`pcie`]: a PCIe model on the ring: payload bandwidth cap and overflow counters;
//! - [`usb_model`]: a USB 3 bulk model: 1024-byte packets, transfers ended by a short or
//!   zero-length packet;
//! - [`usb`]: a real USB device through `rusb`;
//! - [`serial`]: a control transport over a serial port through `serialport`;
//! - [`unix`]: a Unix-domain-socket link to a simulated instrument in another process;
//! - [`fault`]: a seeded fault injector that wraps any receive or send half.
//!
//! [`control`] runs request/response exchanges with retries over any pair of halves.

pub mod clock;
pub mod control;
pub mod fault;
pub mod pcie;
pub mod ring;
pub mod serial;
pub mod unix;
pub mod usb;
pub mod usb_model;

use std::time::Duration;

use bytes::Bytes;

/// Why a link operation failed.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// Nothing arrived, or there was no room, within the timeout. `done` bytes of a send were
    /// accepted before it expired (the caller resends the rest).
    #[error("timed out after {after:?} ({done} bytes done)")]
    Timeout {
        /// The timeout that expired.
        after: Duration,
        /// Bytes of the send accepted before it expired (0 for receives).
        done: usize,
    },
    /// The other end has gone away.
    #[error("link closed by the other end")]
    Closed,
    /// The device to open is not there.
    #[error("no device: {0}")]
    NoDevice(String),
    /// A USB operation failed.
    #[error("USB {op}: {source}")]
    Usb {
        /// What was being done.
        op: &'static str,
        /// libusb's error.
        source: rusb::Error,
    },
    /// A serial-port operation failed.
    #[error("serial port {op}: {source}")]
    Serial {
        /// What was being done.
        op: &'static str,
        /// The serialport crate's error.
        source: serialport::Error,
    },
    /// An I/O operation failed.
    #[error("{op}: {source}")]
    Io {
        /// What was being done.
        op: &'static str,
        /// The OS error.
        source: std::io::Error,
    },
    /// A configuration value is out of range.
    #[error("invalid link configuration: {0}")]
    Config(String),
}

impl LinkError {
    /// Whether this is a timeout (worth retrying).
    pub fn is_timeout(&self) -> bool {
        matches!(self, Self::Timeout { .. })
    }
}

/// The send half of a link.
pub trait LinkTx: Send {
    /// Send all of `bytes`, waiting at most `timeout` for room. On timeout the error says how
    /// many bytes were accepted.
    fn send(&mut self, bytes: &[u8], timeout: Duration) -> Result<(), LinkError>;
}

/// The receive half of a link.
pub trait LinkRx: Send {
    /// The next received buffer (never empty), waiting at most `timeout`.
    fn recv(&mut self, timeout: Duration) -> Result<Bytes, LinkError>;
}

impl<T: LinkTx + ?Sized> LinkTx for Box<T> {
    fn send(&mut self, bytes: &[u8], timeout: Duration) -> Result<(), LinkError> {
        (**self).send(bytes, timeout)
    }
}

impl<R: LinkRx + ?Sized> LinkRx for Box<R> {
    fn recv(&mut self, timeout: Duration) -> Result<Bytes, LinkError> {
        (**self).recv(timeout)
    }
}
