//! The `sensor-sim` command as a user runs it.

#![allow(clippy::unwrap_used, clippy::expect_used)] // Tests fail by panicking.

use std::process::Command;

fn sensor_sim(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_sensor-sim"))
        .args(args)
        .output()
        .expect("sensor-sim runs")
}

fn fixture(name: &str) -> String {
    format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn replay_json_has_the_documented_keys() {
    let out = sensor_sim(&[
        "replay",
        "--regs",
        &fixture("imx214_4096x2304.regs"),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for key in [
        "pixel_rate_hz",
        "line_length_pck",
        "frame_length_lines",
        "line_time_s",
        "frame_time_s",
        "frame_rate_hz",
        "exposure_s",
        "output_width",
        "output_height",
        "streaming",
        "i2c_time_s",
    ] {
        assert!(v.get(key).is_some(), "missing {key}: {v}");
    }
    assert_eq!(v["streaming"], true);
    assert_eq!(v["output_width"], 4096);
    // 179 one-byte writes of 374.7 us each (START, 4 bytes, STOP, bus free) plus the 10 ms wait.
    let i2c = v["i2c_time_s"].as_f64().unwrap();
    assert!((i2c - (179.0 * 374.7e-6 + 0.010)).abs() < 1e-9, "{i2c}");
}

#[test]
fn a_bad_line_is_named() {
    let dir = std::env::temp_dir().join(format!("sensor-sim-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bad.regs");
    std::fs::write(&path, "0x0100 0x00\n# fine\n0x0340 0x1C7A\n").unwrap();
    let out = sensor_sim(&["replay", "--regs", path.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("line 3") && err.contains("0xFF"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    let out = sensor_sim(&["replay", "--regs", "/no/such/file.regs"]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot read /no/such/file.regs"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn render_writes_a_png_of_the_mode_size() {
    let dir = std::env::temp_dir().join(format!("sensor-sim-render-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let png = dir.join("ants.png");
    let out = sensor_sim(&[
        "render",
        "--scene",
        "ants",
        "--camera",
        "4,2",
        "--mode",
        "230fps",
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&png).unwrap()));
    let reader = decoder.read_info().unwrap();
    assert_eq!((reader.info().width, reader.info().height), (1024, 384));
    let err = String::from_utf8_lossy(
        &sensor_sim(&[
            "render", "--scene", "ants", "--camera", "9,0", "--out", "x.png",
        ])
        .stderr,
    )
    .to_string();
    assert!(
        err.contains("no camera 9,0") && err.contains("9 x 6"),
        "{err}"
    );
    let err = String::from_utf8_lossy(
        &sensor_sim(&[
            "render", "--scene", "nope", "--camera", "0,0", "--out", "x.png",
        ])
        .stderr,
    )
    .to_string();
    assert!(
        err.contains("no scene preset or file named `nope`"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
