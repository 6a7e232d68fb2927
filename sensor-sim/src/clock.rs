//! The clock tree as MIPI CCS defines it:
//! `pixel rate = EXTCLK / pre_pll_clk_div x pll_multiplier / vt_sys_clk_div / vt_pix_clk_div x
//! pixel paths`. Held as an exact rational so that cycle counts convert to and from
//! picoseconds without drift.

use crate::time::{PS_PER_S, SimTime};

/// The pixel clock: `num / den` pixels per second.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PixelClock {
    num: u128,
    den: u128,
}

/// The PLL settings that make a pixel clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pll {
    /// External clock, Hz.
    pub extclk_hz: u64,
    /// pre_pll_clk_div.
    pub pre_pll_clk_div: u32,
    /// pll_multiplier.
    pub pll_multiplier: u32,
    /// vt_sys_clk_div.
    pub vt_sys_clk_div: u32,
    /// vt_pix_clk_div.
    pub vt_pix_clk_div: u32,
    /// Parallel pixel paths.
    pub pixel_paths: u32,
}

impl Pll {
    /// The pixel clock, or `None` if a divider or the multiplier is zero.
    pub fn pixel_clock(&self) -> Option<PixelClock> {
        let den = u128::from(self.pre_pll_clk_div)
            * u128::from(self.vt_sys_clk_div)
            * u128::from(self.vt_pix_clk_div);
        let num = u128::from(self.extclk_hz)
            * u128::from(self.pll_multiplier)
            * u128::from(self.pixel_paths);
        (den != 0 && num != 0).then_some(PixelClock { num, den })
    }
}

impl PixelClock {
    /// Pixels per second.
    pub fn hz(&self) -> f64 {
        self.num as f64 / self.den as f64
    }

    /// Whole cycles that fit in `span` (rounded down).
    pub fn cycles_in(&self, span: SimTime) -> u64 {
        let c = u128::from(span.as_ps()) * self.num / (self.den * u128::from(PS_PER_S));
        u64::try_from(c).unwrap_or(u64::MAX)
    }

    /// The time `cycles` take (rounded down to a picosecond).
    pub fn span_of(&self, cycles: u64) -> SimTime {
        let ps = u128::from(cycles) * self.den * u128::from(PS_PER_S) / self.num;
        SimTime(u64::try_from(ps).unwrap_or(u64::MAX))
    }

    /// The time `cycles` take, rounded up: the first picosecond at or after the cycle edge.
    pub fn span_of_ceil(&self, cycles: u64) -> SimTime {
        let n = u128::from(cycles) * self.den * u128::from(PS_PER_S);
        SimTime(u64::try_from(n.div_ceil(self.num)).unwrap_or(u64::MAX))
    }

    /// Seconds that `cycles` take, as a float (for reports).
    pub fn seconds(&self, cycles: u64) -> f64 {
        cycles as f64 * self.den as f64 / self.num as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mcam() -> Pll {
        Pll {
            extclk_hz: 24_000_000,
            pre_pll_clk_div: 2,
            pll_multiplier: 96,
            vt_sys_clk_div: 2,
            vt_pix_clk_div: 10,
            pixel_paths: 4,
        }
    }

    #[test]
    fn mcam_clock_is_230_4_mhz() {
        let c = mcam().pixel_clock().unwrap();
        assert_eq!(c.hz(), 230_400_000.0);
        // One 100 kHz SCL period is exactly 2304 pixel clocks.
        assert_eq!(c.cycles_in(SimTime::from_us(10)), 2304);
        // 4.34 ns per pixel, rounded down; 230.4 million cycles are one second exactly.
        assert_eq!(c.span_of(1), SimTime(4340));
        assert_eq!(c.span_of(230_400_000), SimTime::from_ms(1000));
    }

    #[test]
    fn zero_divider_has_no_clock() {
        assert!(
            Pll {
                vt_pix_clk_div: 0,
                ..mcam()
            }
            .pixel_clock()
            .is_none()
        );
    }
}
