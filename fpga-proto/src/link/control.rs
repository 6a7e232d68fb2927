//! Request/response exchanges over any pair of link halves, with request ids and retries.
//!
//! [`ControlClient::request`] gives each request a fresh non-zero id, sends it, and waits for the
//! response that echoes that id; responses to older ids (late answers to a retried request) are
//! counted and ignored. On a timeout it resends the same frame with the same id, which the
//! protocol makes safe (see the crate docs).

use std::num::NonZeroU32;
use std::time::{Duration, Instant};

use super::{LinkError, LinkRx, LinkTx};
use crate::control_codec::{ControlDecoder, ControlStats};
use crate::wire::control::{ControlError, Opcode, Request, RequestFrame, ResponseFrame};

/// Why a request got no usable answer.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The link failed (other than by timing out).
    #[error("control link: {0}")]
    Link(#[from] LinkError),
    /// The request could not be encoded.
    #[error("cannot encode request: {0}")]
    Encode(ControlError),
    /// No response after every attempt.
    #[error("no response to {opcode:?} (request id {id}) after {attempts} attempts of {timeout:?}")]
    NoResponse {
        /// The request's opcode.
        opcode: Opcode,
        /// The request id.
        id: u32,
        /// Attempts made.
        attempts: u32,
        /// Timeout of each attempt.
        timeout: Duration,
    },
}

/// Client counters.
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ClientStats {
    /// Requests made.
    pub requests: u64,
    /// Resends after a timeout.
    pub retries: u64,
    /// Verified frames that were not a response to the pending request.
    pub stale_responses: u64,
    /// Verified frames that did not parse as responses.
    pub bad_responses: u64,
    /// Framing counters of the byte stream.
    pub framing: ControlStats,
}

/// The host's end of a control channel.
#[derive(Debug)]
pub struct ControlClient<T, R> {
    tx: T,
    rx: R,
    decoder: ControlDecoder,
    last_id: u32,
    timeout: Duration,
    attempts: u32,
    stats: ClientStats,
}

impl<T: LinkTx, R: LinkRx> ControlClient<T, R> {
    /// A client that waits `timeout` per attempt and makes up to `attempts` attempts (at least 1).
    pub fn new(tx: T, rx: R, timeout: Duration, attempts: u32) -> Self {
        Self {
            tx,
            rx,
            decoder: ControlDecoder::new(),
            last_id: 0,
            timeout,
            attempts: attempts.max(1),
            stats: ClientStats::default(),
        }
    }

    /// Counters so far.
    pub fn stats(&self) -> ClientStats {
        ClientStats {
            framing: *self.decoder.stats(),
            ..self.stats
        }
    }

    /// Give the link halves back.
    pub fn into_inner(self) -> (T, R) {
        (self.tx, self.rx)
    }

    fn next_id(&mut self) -> NonZeroU32 {
        self.last_id = self.last_id.wrapping_add(1);
        match NonZeroU32::new(self.last_id) {
            Some(id) => id,
            None => {
                self.last_id = 1;
                NonZeroU32::MIN
            }
        }
    }

    /// Send `request` and wait for its response, resending on timeouts.
    pub fn request(&mut self, request: Request) -> Result<ResponseFrame, ClientError> {
        let frame = RequestFrame {
            id: self.next_id(),
            request,
        };
        let mut bytes = Vec::new();
        frame.emit(&mut bytes).map_err(ClientError::Encode)?;
        self.stats.requests += 1;
        for attempt in 0..self.attempts {
            if attempt > 0 {
                self.stats.retries += 1;
            }
            match self.tx.send(&bytes, self.timeout) {
                Ok(()) => {}
                Err(e) if e.is_timeout() => continue,
                Err(e) => return Err(e.into()),
            }
            if let Some(resp) = self.await_response(frame.id)? {
                return Ok(resp);
            }
        }
        Err(ClientError::NoResponse {
            opcode: frame.request.opcode(),
            id: frame.id.get(),
            attempts: self.attempts,
            timeout: self.timeout,
        })
    }

    fn await_response(&mut self, id: NonZeroU32) -> Result<Option<ResponseFrame>, ClientError> {
        let deadline = Instant::now() + self.timeout;
        loop {
            while let Some(raw) = self.decoder.next_frame() {
                match ResponseFrame::parse(&raw) {
                    Ok(resp) if resp.id == id => return Ok(Some(resp)),
                    Ok(_) => self.stats.stale_responses += 1,
                    Err(_) => self.stats.bad_responses += 1,
                }
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            match self.rx.recv(left) {
                Ok(bytes) => self.decoder.push(&bytes),
                Err(e) if e.is_timeout() => return Ok(None),
                Err(e) => return Err(e.into()),
            }
        }
    }
}
