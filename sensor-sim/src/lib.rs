//! One simulated MIPI CCS image sensor, modelled on the Sony IMX214 that the MCAM's cameras are
//! like, and (as it grows) the MCAM array geometry, optics and scenes.
//!
//! - [`regs`]: the register file over the shared register map ([`ccs`]).
//! - [`cci`]: I2C bus timing at the bit level (100 kHz, 9 clocks a byte, START/STOP, bus free).
//! - [`clock`]: the CCS clock tree, exact rational pixel clock.
//! - [`readout`] and [`timing`]: what a frame reads and how long it takes, limits clamped.
//! - [`sensor`]: the CCI target and timing engine; [`replay`]: register sequences from files.
//! - [`optics`]: the MCAM array geometry and lenses; [`lighting`]: each camera's epi-light and
//!   the surfaces' view-dependent reflection; [`scene`]: what it looks at, with ground truth; [`pixels`]: the pixel pipeline; [`modes`]: the presets as register tables.
//!
//! Time is always passed in ([`time::SimTime`], picoseconds); there is no global clock.

pub mod cci;
pub mod clock;
pub mod lighting;
pub mod modes;
pub mod optics;
pub mod organism;
pub mod pixels;
pub mod readout;
pub mod regs;
pub mod replay;
pub mod scene;
pub mod sensor;
pub mod time;
pub mod timing;

pub use sensor::{Event, Frame, Op, RowTiming, Sensor, SensorConfig};
pub use time::SimTime;
