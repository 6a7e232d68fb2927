//! A Unix-domain-socket link, for running the simulated instrument in another process. The same
//! socket can carry the stream (one direction) or control frames (both).

use std::io::{ErrorKind, Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::Path;
use std::time::Duration;

use bytes::{Bytes, BytesMut};

use super::{LinkError, LinkRx, LinkTx};

/// Receive buffer size per read.
pub const READ_SIZE: usize = 1 << 20;

/// Connect to a listening socket.
pub fn connect(path: &Path) -> Result<(UnixTx, UnixRx), LinkError> {
    let stream = UnixStream::connect(path).map_err(|source| match source.kind() {
        ErrorKind::NotFound | ErrorKind::ConnectionRefused => {
            LinkError::NoDevice(format!("nothing listens on {}: {source}", path.display()))
        }
        _ => LinkError::Io {
            op: "connect",
            source,
        },
    })?;
    split(stream)
}

/// Accept one connection on `listener`.
pub fn accept(listener: &UnixListener) -> Result<(UnixTx, UnixRx), LinkError> {
    let (stream, _) = listener.accept().map_err(|source| LinkError::Io {
        op: "accept",
        source,
    })?;
    split(stream)
}

/// Split a connected socket into halves.
pub fn split(stream: UnixStream) -> Result<(UnixTx, UnixRx), LinkError> {
    let rx = stream.try_clone().map_err(|source| LinkError::Io {
        op: "clone socket",
        source,
    })?;
    Ok((
        UnixTx { stream },
        UnixRx {
            stream: rx,
            buf: BytesMut::new(),
        },
    ))
}

/// The sending half.
#[derive(Debug)]
pub struct UnixTx {
    stream: UnixStream,
}

/// A zero timeout means "wait forever" to the socket API; the link's callers mean "don't wait".
fn socket_timeout(timeout: Duration) -> Option<Duration> {
    Some(timeout.max(Duration::from_micros(1)))
}

impl LinkTx for UnixTx {
    fn send(&mut self, bytes: &[u8], timeout: Duration) -> Result<(), LinkError> {
        self.stream
            .set_write_timeout(socket_timeout(timeout))
            .map_err(|source| LinkError::Io {
                op: "set write timeout",
                source,
            })?;
        let mut done = 0;
        while done < bytes.len() {
            match self.stream.write(&bytes[done..]) {
                Ok(0) => return Err(LinkError::Closed),
                Ok(n) => done += n,
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                    return Err(LinkError::Timeout {
                        after: timeout,
                        done,
                    });
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e)
                    if matches!(e.kind(), ErrorKind::BrokenPipe | ErrorKind::ConnectionReset) =>
                {
                    return Err(LinkError::Closed);
                }
                Err(source) => {
                    return Err(LinkError::Io {
                        op: "socket write",
                        source,
                    });
                }
            }
        }
        Ok(())
    }
}

/// The receiving half.
#[derive(Debug)]
pub struct UnixRx {
    stream: UnixStream,
    /// Space for the next reads; each read's bytes are split off it without a copy.
    buf: BytesMut,
}

impl LinkRx for UnixRx {
    fn recv(&mut self, timeout: Duration) -> Result<Bytes, LinkError> {
        self.stream
            .set_read_timeout(socket_timeout(timeout))
            .map_err(|source| LinkError::Io {
                op: "set read timeout",
                source,
            })?;
        if self.buf.len() < READ_SIZE / 16 {
            self.buf = BytesMut::zeroed(READ_SIZE);
        }
        loop {
            match self.stream.read(&mut self.buf) {
                Ok(0) => return Err(LinkError::Closed),
                Ok(n) => return Ok(self.buf.split_to(n).freeze()),
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                    return Err(LinkError::Timeout {
                        after: timeout,
                        done: 0,
                    });
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) if e.kind() == ErrorKind::ConnectionReset => return Err(LinkError::Closed),
                Err(source) => {
                    return Err(LinkError::Io {
                        op: "socket read",
                        source,
                    });
                }
            }
        }
    }
}
