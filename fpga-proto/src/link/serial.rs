//! A control transport over a serial port (UART to the instrument's controller) through
//! `serialport`, without its default features (no libudev). The halves are clones of one port.

use std::io::{ErrorKind, Read, Write};
use std::time::Duration;

use bytes::Bytes;
use serialport::{SerialPort, TTYPort};

use super::{LinkError, LinkRx, LinkTx};

/// Open a serial device (e.g. `/dev/ttyUSB0`) at `baud`, 8N1, no flow control.
pub fn open(path: &str, baud: u32) -> Result<(SerialTx, SerialRx), LinkError> {
    let port = serialport::new(path, baud)
        .open_native()
        .map_err(|source| LinkError::Serial { op: "open", source })?;
    split(port)
}

/// Split an open port into send and receive halves.
pub fn split(port: TTYPort) -> Result<(SerialTx, SerialRx), LinkError> {
    let rx = port
        .try_clone_native()
        .map_err(|source| LinkError::Serial {
            op: "clone port",
            source,
        })?;
    Ok((
        SerialTx { port },
        SerialRx {
            port: rx,
            buf: vec![0; 4096],
        },
    ))
}

/// A pseudo-terminal pair: two connected ports, for tests and for a simulated instrument in
/// another process (the second port's name is what that process opens).
pub fn pty_pair() -> Result<(TTYPort, TTYPort), LinkError> {
    TTYPort::pair().map_err(|source| LinkError::Serial {
        op: "create pseudo-terminal pair",
        source,
    })
}

/// The sending half.
#[derive(Debug)]
pub struct SerialTx {
    port: TTYPort,
}

impl LinkTx for SerialTx {
    fn send(&mut self, bytes: &[u8], timeout: Duration) -> Result<(), LinkError> {
        self.port
            .set_timeout(timeout)
            .map_err(|source| LinkError::Serial {
                op: "set timeout",
                source,
            })?;
        let mut done = 0;
        while done < bytes.len() {
            match self.port.write(&bytes[done..]) {
                Ok(0) => return Err(LinkError::Closed),
                Ok(n) => done += n,
                Err(e) if e.kind() == ErrorKind::TimedOut => {
                    return Err(LinkError::Timeout {
                        after: timeout,
                        done,
                    });
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(source) => {
                    return Err(LinkError::Io {
                        op: "serial write",
                        source,
                    });
                }
            }
        }
        self.port.flush().map_err(|source| LinkError::Io {
            op: "serial flush",
            source,
        })
    }
}

/// The receiving half.
#[derive(Debug)]
pub struct SerialRx {
    port: TTYPort,
    buf: Vec<u8>,
}

impl LinkRx for SerialRx {
    fn recv(&mut self, timeout: Duration) -> Result<Bytes, LinkError> {
        self.port
            .set_timeout(timeout)
            .map_err(|source| LinkError::Serial {
                op: "set timeout",
                source,
            })?;
        loop {
            match self.port.read(&mut self.buf) {
                Ok(0) => return Err(LinkError::Closed),
                Ok(n) => return Ok(Bytes::copy_from_slice(&self.buf[..n])),
                Err(e) if e.kind() == ErrorKind::TimedOut => {
                    return Err(LinkError::Timeout {
                        after: timeout,
                        done: 0,
                    });
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) if e.kind() == ErrorKind::BrokenPipe => return Err(LinkError::Closed),
                Err(source) => {
                    return Err(LinkError::Io {
                        op: "serial read",
                        source,
                    });
                }
            }
        }
    }
}
