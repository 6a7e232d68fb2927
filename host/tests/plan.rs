//! The planner against the paper's Table 1, the rolling-shutter formula restated by hand, the
//! simulator's timing engine, and requests that must be refused.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use host::plan::{self, Crop, Exposure, Limit, ModeRequest, PlanError, Rate};
use sensor_sim::regs::RegisterFile;
use sensor_sim::timing::FrameTiming;

fn within(actual: f64, expected: f64, tol: f64) -> bool {
    ((actual - expected) / expected).abs() <= tol
}

/// Table 1: (preset, downsample, width, height, fps, exposure s, raw GP/s, composite h x w).
type Row = (&'static str, u32, u32, u32, f64, f64, f64, (u32, u32));
const TABLE_1: &[Row] = &[
    ("15fps", 1, 4096, 1536, 15.0, 0.020, 5.1, (13000, 11250)),
    ("60fps", 2, 2048, 768, 60.0, 0.005, 5.1, (6500, 5625)),
    ("230fps", 4, 1024, 384, 230.0, 0.0025, 4.9, (3250, 2810)),
];

#[test]
fn presets_reproduce_table_1() {
    for &(name, ds, w, h, fps, exposure, gps, (ch, cw)) in TABLE_1 {
        let p = plan::preset(name).unwrap();
        assert_eq!((p.downsample, p.width, p.height), (ds, w, h), "{name}");
        assert!(within(p.fps, fps, 0.02), "{name}: {} fps", p.fps);
        // Exposure exact to a line.
        assert!(
            (p.exposure_s - exposure).abs() <= p.line_time_s * 0.5,
            "{name}: {} s",
            p.exposure_s
        );
        assert!(
            within(p.raw_pixel_rate, gps * 1e9, 0.03),
            "{name}: {}",
            p.raw_pixel_rate
        );
        assert!(
            within(f64::from(p.composite_height), f64::from(ch), 0.03),
            "{name}"
        );
        assert!(
            within(f64::from(p.composite_width), f64::from(cw), 0.03),
            "{name}"
        );
        assert!(p.exposure_overlap >= 0.9 - 1e-12, "{name}");
        assert_eq!(p.cameras, 54);
    }
    // Line times implied by the paper: 20 us at 1x, 10 us at 2x and 4x.
    let lt: Vec<f64> = ["15fps", "60fps", "230fps"]
        .iter()
        .map(|n| plan::preset(n).unwrap().line_time_s * 1e6)
        .collect();
    assert!(
        (lt[0] - 20.0).abs() < 1e-9 && (lt[1] - 10.0).abs() < 1e-9 && (lt[2] - 10.0).abs() < 1e-9
    );
    // Object-side pixels 9.6 / 19.2 / 38.4 um.
    for (n, um) in [("15fps", 9.6), ("60fps", 19.2), ("230fps", 38.4)] {
        assert!((plan::preset(n).unwrap().object_pixel_um - um).abs() < 1e-9);
    }
}

#[test]
fn full_sensor_is_link_limited_near_7_fps() {
    let p = plan::preset("full").unwrap();
    assert_eq!((p.width, p.height), (4208, 3120));
    assert_eq!(p.limited_by, Limit::Link);
    assert!(p.sensor_limited_fps > 10.0);
    assert!((6.8..7.5).contains(&p.fps), "{}", p.fps);
    assert!(p.fps <= p.link_limited_fps);
    // 54 x (97 packets of 32 rows, one of the last 16, start and end), by hand: a packet is
    // its 48-byte header, the rows, the 4-byte CRC, padded to 8 bytes.
    let pad = |n: u64| n.div_ceil(8) * 8;
    let per_camera = 97 * pad(48 + 32 * 4208 + 4) + pad(48 + 16 * 4208 + 4) + 56 + 72;
    assert_eq!(p.bytes_per_snapshot, 54 * per_camera);
    assert!(p.link_bytes_per_s_used <= 5.25e9);
}

#[test]
fn auto_exposure_is_the_rolling_shutter_formula() {
    // 1x, 20 us lines: 100 rows x 20 us = 2 ms of skew; / (1 - 0.9) = 20 ms = 1000 lines.
    let base = ModeRequest {
        line_length_pck: Some(4608),
        rate: Rate::Fps(15.0),
        ..ModeRequest::default()
    };
    let p = plan::plan(&base).unwrap();
    assert_eq!(p.exposure_lines, 1000);
    assert!((p.skew_s - 2e-3).abs() < 1e-12);
    // With the design's worst-case 10 us start skew: 2.01 ms / 0.1 = 20.1 ms = 1005 lines.
    let p = plan::plan(&ModeRequest {
        start_skew_s: 10e-6,
        ..base.clone()
    })
    .unwrap();
    assert_eq!(p.exposure_lines, 1005);
    assert!(p.exposure_overlap >= 0.9);
    // 95 % overlap doubles it; rounding is up to whole lines: 2.0 ms / 0.05 = 40 ms = 2000
    // lines, and 2.01 ms / 0.07 = 28.714 ms = 1435.7 -> 1436 lines.
    let p = plan::plan(&ModeRequest {
        overlap: 0.95,
        rate: Rate::Max,
        ..base.clone()
    })
    .unwrap();
    assert_eq!(p.exposure_lines, 2000);
    let p = plan::plan(&ModeRequest {
        overlap: 0.93,
        start_skew_s: 10e-6,
        ..base.clone()
    })
    .unwrap();
    assert_eq!(p.exposure_lines, 1436);
    // Misalignment scales with downsampling: 50 rows at 2x of 10 us lines = 5 ms.
    let p = plan::plan(&ModeRequest {
        crop: Crop::centred(4096, 1536),
        downsample: 2,
        line_length_pck: None,
        ..ModeRequest::default()
    })
    .unwrap();
    assert_eq!(p.line_length_pck, 2304);
    assert_eq!(p.exposure_lines, 500);
    // The presets keep the paper's exposure only while it meets the overlap: with 10 us of
    // start skew the 60fps preset's 5 ms (89.8 %) becomes 5.1 ms.
    let p = plan::plan(&ModeRequest {
        start_skew_s: 10e-6,
        ..ModeRequest::preset("60fps").unwrap()
    })
    .unwrap();
    assert_eq!(p.exposure_lines, 510);
}

#[test]
fn plans_program_the_simulated_sensor_to_the_same_timing() {
    for name in plan::PRESETS {
        let p = plan::preset(name).unwrap();
        let mut r = RegisterFile::new();
        for (reg, v) in p.table() {
            r.set(reg, v);
        }
        let t = FrameTiming::from_registers(&r);
        assert!(t.clamps.is_empty(), "{name}: {:?}", t.clamps);
        assert_eq!(
            (u32::from(t.readout.width), u32::from(t.readout.height)),
            (p.width, p.height),
            "{name}"
        );
        let frame_s = t.frame_cycles() as f64 / plan::PIXEL_RATE_HZ;
        assert!((1.0 / frame_s - p.fps).abs() < 1e-9, "{name}");
        let exposure_s = t.exposure_cycles() as f64 / plan::PIXEL_RATE_HZ;
        assert!((exposure_s - p.exposure_s).abs() < 1e-12, "{name}");
    }
}

/// The colour filter the store will record for a plan is the one the simulated sensor,
/// programmed by that plan, puts at the frame's origin: presets, and crops whose first block
/// is odd once binned.
#[test]
fn plans_know_the_bayer_pattern_the_sensor_reads() {
    let mut seen = std::collections::HashSet::new();
    let crops = [
        None,
        Some((2, 0)),
        Some((0, 2)),
        Some((2, 2)),
        Some((4, 4)),
        Some((1052, 8)),
    ];
    for name in plan::PRESETS {
        for crop in crops {
            let mut request = ModeRequest::preset(name).unwrap();
            if let Some((x, y)) = crop {
                request.crop = Crop {
                    x,
                    y,
                    width: 1024,
                    height: 512,
                };
            }
            let p = plan::plan(&request).unwrap();
            let mut r = RegisterFile::new();
            for (reg, v) in p.table() {
                r.set(reg, v);
            }
            let sensor = FrameTiming::from_registers(&r).readout.bayer();
            assert_eq!(p.bayer_pattern(), sensor, "{name} {crop:?}");
            seen.insert(sensor);
        }
    }
    // Not one pattern everywhere: the crops above reach every layout.
    assert_eq!(seen.len(), 4, "{seen:?}");
}

#[test]
fn preset_plans_are_the_simulators_preset_tables() {
    for name in plan::PRESETS {
        let planned = plan::preset(name).unwrap().table();
        let sim = sensor_sim::modes::preset(name).unwrap();
        assert_eq!(planned, sim, "{name}");
    }
}

#[test]
fn i2c_time_is_the_bit_level_sum() {
    // 60fps: 15 16-bit registers (464.7 us each) and 3 8-bit ones (374.7 us): 8.0946 ms.
    let p = plan::preset("60fps").unwrap();
    assert_eq!(p.registers.len(), 18);
    assert!((p.i2c_time_s - 8.0946e-3).abs() < 1e-12, "{}", p.i2c_time_s);
}

#[test]
fn impossible_requests_are_refused_with_their_numbers() {
    let refuse = |r: ModeRequest| plan::plan(&r).unwrap_err();
    // Exposure longer than the frame.
    let e = refuse(ModeRequest {
        rate: Rate::Fps(230.0),
        downsample: 4,
        exposure: Exposure::Seconds(0.010),
        ..ModeRequest::default()
    });
    assert!(
        matches!(e, PlanError::ExposureTooLong { lines, .. } if lines == 1000.0),
        "{e}"
    );
    assert!(e.to_string().contains("longer than the frame"), "{e}");
    // Link over capacity.
    let e = refuse(ModeRequest {
        rate: Rate::Fps(20.0),
        line_length_pck: Some(4608),
        ..ModeRequest::default()
    });
    assert!(matches!(e, PlanError::LinkLimit { .. }), "{e}");
    assert!(e.to_string().contains("link limit of 15.4"), "{e}");
    // The 15fps readout burst at 9 x 6 with no frame buffer behind the FIFOs.
    let e = refuse(ModeRequest {
        frame_buffer_bytes: 0,
        ..ModeRequest::preset("15fps").unwrap()
    });
    let PlanError::BufferOverflow {
        line_length_pck, ..
    } = e
    else {
        panic!("{e}");
    };
    // Each FIFO keeps back a packet's rows (32) of its 256 for the arbiter's round, so it
    // holds 224 rows of the burst.
    assert_eq!(line_length_pck, 8472, "{e}");
    for part in [
        "339.9 MB in 30.72 ms",
        "11.06 GB/s against 5.25 GB/s",
        "182.0 MB to hold",
    ] {
        assert!(e.to_string().contains(part), "{part}: {e}");
    }
    // With the offered line the same FIFOs hold it; the default frame buffer holds the preset.
    let offered = plan::plan(&ModeRequest {
        frame_buffer_bytes: 0,
        line_length_pck: Some(line_length_pck),
        rate: Rate::Max,
        ..ModeRequest::preset("15fps").unwrap()
    })
    .unwrap();
    assert!(offered.readout_hold_bytes <= offered.buffer_capacity_bytes);
    let preset = plan::plan(&ModeRequest::preset("15fps").unwrap()).unwrap();
    assert!((preset.readout_hold_bytes / 1e6 - 182.0).abs() < 0.1);
    // Sensor over its limit (a small grid: the link is not the bound).
    let e = refuse(ModeRequest {
        grid: (1, 1),
        rate: Rate::Fps(100.0),
        ..ModeRequest::default()
    });
    assert!(matches!(e, PlanError::SensorLimit { .. }), "{e}");
    // Crop outside the array.
    let e = refuse(ModeRequest {
        crop: Crop {
            x: 200,
            y: 0,
            width: 4096,
            height: 1536,
        },
        ..ModeRequest::default()
    });
    assert!(e.to_string().contains("ends at column 4296"), "{e}");
    // Exposure below the overlap.
    let e = refuse(ModeRequest {
        exposure: Exposure::Seconds(0.010),
        line_length_pck: Some(4608),
        ..ModeRequest::default()
    });
    assert!(e.to_string().contains("below the required 90.00 %"), "{e}");
    // Line shorter than the sensor allows; bad downsampling; bad overlap; odd crop.
    assert!(matches!(
        refuse(ModeRequest {
            line_length_pck: Some(3000),
            ..ModeRequest::default()
        }),
        PlanError::LineTooShort { min: 4256, .. }
    ));
    for r in [
        ModeRequest {
            downsample: 3,
            ..ModeRequest::default()
        },
        ModeRequest {
            overlap: 1.0,
            ..ModeRequest::default()
        },
        ModeRequest {
            crop: Crop::centred(4095, 1536),
            ..ModeRequest::default()
        },
        ModeRequest {
            grid: (10, 6),
            ..ModeRequest::default()
        },
        ModeRequest {
            rate: Rate::Fps(f64::NAN),
            ..ModeRequest::default()
        },
        ModeRequest {
            rate: Rate::Fps(0.001),
            ..ModeRequest::default()
        },
    ] {
        let e = refuse(r);
        assert!(!e.to_string().is_empty());
    }
    assert!(matches!(
        plan::preset("120fps"),
        Err(PlanError::UnknownMode(_))
    ));
}

#[test]
fn max_rate_with_a_long_auto_exposure_lengthens_the_frame() {
    let p = plan::plan(&ModeRequest {
        grid: (1, 1),
        crop: Crop::centred(1024, 256),
        overlap: 0.99,
        ..ModeRequest::default()
    })
    .unwrap();
    assert_eq!(p.limited_by, Limit::Exposure);
    assert_eq!(p.frame_length_lines, p.exposure_lines + 10);
}

#[test]
fn an_absurd_exposure_is_refused_not_wrapped_into_the_register() {
    // 1e9 s is 4.6e13 lines at 230fps: the planner once cast it to u32 (saturating), added the
    // margin (wrapping) and programmed 0xFFFFFFFF into the 16-bit integration register.
    for (preset, seconds) in [("230fps", 1e9), ("15fps", 1e9), ("60fps", 30.0)] {
        for rate in [Rate::Max, Rate::Fps(5.0)] {
            let e = plan::plan(&ModeRequest {
                exposure: Exposure::Seconds(seconds),
                rate,
                ..ModeRequest::preset(preset).unwrap()
            })
            .unwrap_err();
            let PlanError::ExposureTooLong {
                lines,
                max_lines,
                max_ms,
                ..
            } = e
            else {
                panic!("{preset} {seconds} s: {e}")
            };
            // The message says what was asked, not a saturated u32.
            assert!(lines > f64::from(u32::MAX) || seconds < 1e3, "{e}");
            assert!(max_lines <= 0xFFFF, "{preset}: {max_lines}");
            assert!(max_ms > 0.0 && max_ms < 2_000.0, "{preset}: {max_ms} ms");
            assert!(e.to_string().contains("longer than the frame"), "{e}");
        }
    }
    // A long exposure the frame register allows is still planned, and fits its register.
    let longest = plan::plan(&ModeRequest {
        exposure: Exposure::Seconds(0.5),
        rate: Rate::Fps(1.6),
        ..ModeRequest::preset("230fps").unwrap()
    })
    .unwrap();
    assert!(longest.exposure_lines <= 0xFFFF && longest.frame_length_lines <= 0xFFFF);
}
