//! Serving control requests on any `fpga-proto` link (serial pty, Unix socket, in-process).

use std::time::Duration;

use fpga_proto::control_codec::{ControlDecoder, ControlItem};
use fpga_proto::link::{LinkError, LinkRx, LinkTx};

use crate::parallel::ParallelI2c;
use crate::server::CommandServer;

/// Answer requests from `rx` on `tx` until the link closes or `keep_going` says stop (it is
/// asked after every receive attempt, at least every `poll`).
pub fn serve<P: ParallelI2c>(
    server: &mut CommandServer<P>,
    tx: &mut impl LinkTx,
    rx: &mut impl LinkRx,
    poll: Duration,
    mut keep_going: impl FnMut(&mut CommandServer<P>) -> bool,
) -> Result<(), LinkError> {
    let mut decoder = ControlDecoder::new();
    while keep_going(server) {
        match rx.recv(poll) {
            Ok(bytes) => decoder.push(&bytes),
            Err(LinkError::Timeout { .. }) => continue,
            Err(LinkError::Closed) => return Ok(()),
            Err(e) => return Err(e),
        }
        while let Some(item) = decoder.next_item() {
            let reply = match item {
                ControlItem::Frame(f) => server.handle(&f),
                ControlItem::BadBody(h) => server.crc_error(&h),
            };
            if let Some(bytes) = reply {
                tx.send(&bytes, poll.max(Duration::from_millis(100)))?;
            }
        }
    }
    Ok(())
}
