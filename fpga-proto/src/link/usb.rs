//! A real USB instrument through `rusb` (libusb): bulk IN for the stream (and control
//! responses), bulk OUT for control requests.
//!
//! Devices are found through an explicit [`rusb::Context`], never rusb's global functions (they
//! panic when the machine has no USB stack). Without a USB stack or without the device, opening
//! returns a clear [`LinkError`] naming what is missing.

use std::sync::Arc;
use std::time::Duration;

use bytes::{Bytes, BytesMut};
use rusb::{Context, DeviceHandle, UsbContext};

use super::{LinkError, LinkRx, LinkTx};

/// Which device and endpoints to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UsbConfig {
    /// Vendor id.
    pub vid: u16,
    /// Product id.
    pub pid: u16,
    /// Interface with the bulk endpoints.
    pub interface: u8,
    /// Bulk IN endpoint address (bit 7 set).
    pub endpoint_in: u8,
    /// Bulk OUT endpoint address.
    pub endpoint_out: u8,
    /// Bytes per IN transfer.
    pub transfer_size: usize,
}

impl UsbConfig {
    /// Interface 0, endpoints 0x81 / 0x01, 1 MiB transfers.
    pub fn new(vid: u16, pid: u16) -> Self {
        Self {
            vid,
            pid,
            interface: 0,
            endpoint_in: 0x81,
            endpoint_out: 0x01,
            transfer_size: 1 << 20,
        }
    }
}

/// A libusb context, or the reason there is none. A machine without a USB stack (no
/// `/dev/bus/usb`, as in most containers) has no device to open: that is a [`LinkError::NoDevice`].
pub fn context() -> Result<Context, LinkError> {
    Context::new().map_err(|e| {
        LinkError::NoDevice(format!(
            "no USB stack on this machine: libusb could not start ({e}); is /dev/bus/usb there?"
        ))
    })
}

/// Open the device and claim its interface; the halves share the handle.
pub fn open(context: &Context, config: UsbConfig) -> Result<(UsbTx, UsbRx), LinkError> {
    let devices = context.devices().map_err(|source| LinkError::Usb {
        op: "list devices",
        source,
    })?;
    let device = devices
        .iter()
        .find(|d| {
            d.device_descriptor()
                .is_ok_and(|desc| desc.vendor_id() == config.vid && desc.product_id() == config.pid)
        })
        .ok_or_else(|| {
            LinkError::NoDevice(format!(
                "no USB device {:04x}:{:04x} among the {} attached",
                config.vid,
                config.pid,
                devices.len()
            ))
        })?;
    let handle = device.open().map_err(|source| LinkError::Usb {
        op: "open device",
        source,
    })?;
    // Not every platform can detach kernel drivers; claiming tells whether it mattered.
    let _ = handle.set_auto_detach_kernel_driver(true);
    handle
        .claim_interface(config.interface)
        .map_err(|source| LinkError::Usb {
            op: "claim interface",
            source,
        })?;
    let handle = Arc::new(handle);
    Ok((
        UsbTx {
            handle: handle.clone(),
            config,
        },
        UsbRx { handle, config },
    ))
}

/// Bulk OUT half.
#[derive(Debug)]
pub struct UsbTx {
    handle: Arc<DeviceHandle<Context>>,
    config: UsbConfig,
}

impl LinkTx for UsbTx {
    fn send(&mut self, mut bytes: &[u8], timeout: Duration) -> Result<(), LinkError> {
        let total = bytes.len();
        while !bytes.is_empty() {
            match self
                .handle
                .write_bulk(self.config.endpoint_out, bytes, timeout)
            {
                Ok(n) => bytes = &bytes[n..],
                Err(rusb::Error::Timeout) => {
                    return Err(LinkError::Timeout {
                        after: timeout,
                        done: total - bytes.len(),
                    });
                }
                Err(rusb::Error::NoDevice) => return Err(LinkError::Closed),
                Err(source) => {
                    return Err(LinkError::Usb {
                        op: "bulk write",
                        source,
                    });
                }
            }
        }
        Ok(())
    }
}

/// Bulk IN half.
#[derive(Debug)]
pub struct UsbRx {
    handle: Arc<DeviceHandle<Context>>,
    config: UsbConfig,
}

impl LinkRx for UsbRx {
    fn recv(&mut self, timeout: Duration) -> Result<Bytes, LinkError> {
        let mut buf = BytesMut::zeroed(self.config.transfer_size);
        loop {
            match self
                .handle
                .read_bulk(self.config.endpoint_in, &mut buf, timeout)
            {
                Ok(0) => continue, // a ZLP with nothing before it ends an empty transfer
                Ok(n) => {
                    buf.truncate(n);
                    return Ok(buf.freeze());
                }
                Err(rusb::Error::Timeout) => {
                    return Err(LinkError::Timeout {
                        after: timeout,
                        done: 0,
                    });
                }
                Err(rusb::Error::NoDevice) => return Err(LinkError::Closed),
                Err(source) => {
                    return Err(LinkError::Usb {
                        op: "bulk read",
                        source,
                    });
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// No MCAM is plugged into a build machine: opening one must say so, not panic.
    #[test]
    fn missing_device_is_a_clear_error() {
        let result = context().and_then(|ctx| open(&ctx, UsbConfig::new(0x1d50, 0x6a4d)));
        match result {
            Err(LinkError::NoDevice(msg)) => {
                assert!(
                    msg.contains("1d50:6a4d") || msg.contains("no USB stack"),
                    "{msg}"
                );
            }
            Err(other) => panic!("expected a no-device error, got: {other}"),
            Ok(_) => panic!("a device 1d50:6a4d is attached to this machine?"),
        }
    }
}
