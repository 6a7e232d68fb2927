//! The register map against the datasheet, restated independently: addresses from the MIPI CCS
//! (SMIA++) specification's register table, as IMX214 drivers use them.

#![allow(clippy::unwrap_used)]

#[test]
fn standard_addresses_match_the_specification() {
    // (CCS name, address, width) typed in from the specification, not from the crate.
    let spec: &[(&str, u16, u8)] = &[
        ("model_id", 0x0000, 2),
        ("frame_count", 0x0005, 1),
        ("sensor_model_id", 0x0016, 2),
        ("mode_select", 0x0100, 1),
        ("image_orientation", 0x0101, 1),
        ("software_reset", 0x0103, 1),
        ("grouped_parameter_hold", 0x0104, 1),
        ("csi_data_format", 0x0112, 2),
        ("csi_lane_mode", 0x0114, 1),
        ("extclk_frequency_mhz", 0x0136, 2),
        ("fine_integration_time", 0x0200, 2),
        ("coarse_integration_time", 0x0202, 2),
        ("analogue_gain_code_global", 0x0204, 2),
        ("digital_gain_greenr", 0x020E, 2),
        ("digital_gain_red", 0x0210, 2),
        ("digital_gain_blue", 0x0212, 2),
        ("digital_gain_greenb", 0x0214, 2),
        ("vt_pix_clk_div", 0x0300, 2),
        ("vt_sys_clk_div", 0x0302, 2),
        ("pre_pll_clk_div", 0x0304, 2),
        ("pll_multiplier", 0x0306, 2),
        ("op_pix_clk_div", 0x0308, 2),
        ("op_sys_clk_div", 0x030A, 2),
        ("pll_mode", 0x0310, 1),
        ("frame_length_lines", 0x0340, 2),
        ("line_length_pck", 0x0342, 2),
        ("x_addr_start", 0x0344, 2),
        ("y_addr_start", 0x0346, 2),
        ("x_addr_end", 0x0348, 2),
        ("y_addr_end", 0x034A, 2),
        ("x_output_size", 0x034C, 2),
        ("y_output_size", 0x034E, 2),
        ("x_even_inc", 0x0380, 2),
        ("x_odd_inc", 0x0382, 2),
        ("y_even_inc", 0x0384, 2),
        ("y_odd_inc", 0x0386, 2),
        ("scaling_mode", 0x0400, 2),
        ("spatial_sampling", 0x0402, 2),
        ("scale_m", 0x0404, 2),
        ("scale_n", 0x0406, 2),
        ("digital_crop_x_offset", 0x0408, 2),
        ("digital_crop_y_offset", 0x040A, 2),
        ("digital_crop_image_width", 0x040C, 2),
        ("digital_crop_image_height", 0x040E, 2),
        ("test_pattern_mode", 0x0600, 2),
        ("binning_mode", 0x0900, 1),
        ("binning_type", 0x0901, 1),
        ("binning_weighting", 0x0902, 1),
        ("coarse_integration_time_min", 0x1004, 2),
        ("coarse_integration_time_max_margin", 0x1006, 2),
        ("min_frame_length_lines", 0x1140, 2),
        ("max_frame_length_lines", 0x1142, 2),
        ("min_line_length_pck", 0x1144, 2),
        ("max_line_length_pck", 0x1146, 2),
        ("min_line_blanking_pck", 0x1148, 2),
        ("min_frame_blanking_lines", 0x114A, 2),
    ];
    for &(name, addr, width) in spec {
        let r = ccs::by_name(name).unwrap_or_else(|| panic!("{name} missing from the map"));
        assert_eq!((r.addr, r.width), (addr, width), "{name}");
    }
}

#[test]
fn registers_do_not_overlap_and_lookup_finds_every_byte() {
    for (i, a) in ccs::ALL.iter().enumerate() {
        for b in &ccs::ALL[i + 1..] {
            assert!(
                a.span().end <= b.addr,
                "{} and {} overlap or are out of order",
                a.name,
                b.name
            );
        }
        for byte in a.span() {
            assert_eq!(ccs::lookup(byte).unwrap().name, a.name);
        }
    }
    assert!(ccs::lookup(0x0001).is_some(), "low byte of model_id");
    assert!(ccs::lookup(0x0006).is_none());
}

#[test]
fn identity_and_clock_defaults_are_the_imx214s() {
    let default = |r: ccs::Register| ccs::DEFAULTS.iter().find(|(d, _)| *d == r).map(|&(_, v)| v);
    assert_eq!(default(ccs::reg::SENSOR_MODEL_ID), Some(0x0214));
    assert_eq!(
        default(ccs::reg::EXTCLK_FREQUENCY_MHZ),
        Some(24 << 8),
        "24 MHz in 8.8 fixed point"
    );
    // 24 MHz / 2 x 96 / 2 / 10 x 4 paths = 230.4 Mpix/s, the MCAM's pixel rate.
    let rate = 24_000_000u64 / default(ccs::reg::PRE_PLL_CLK_DIV).unwrap() as u64
        * default(ccs::reg::PLL_MULTIPLIER).unwrap() as u64
        / default(ccs::reg::VT_SYS_CLK_DIV).unwrap() as u64
        / default(ccs::reg::VT_PIX_CLK_DIV).unwrap() as u64
        * 4;
    assert_eq!(rate, 230_400_000);
}

#[test]
fn big_endian_bytes() {
    let r = ccs::reg::FRAME_LENGTH_LINES;
    assert_eq!(r.to_bytes(0x0C7A), ([0x0C, 0x7A, 0, 0], 2));
    assert_eq!(r.from_bytes(&[0x0C, 0x7A]), 0x0C7A);
    assert_eq!(ccs::reg::MODE_SELECT.to_bytes(0x1234), ([0x34, 0, 0, 0], 1));
}
