//! The `firmware-shim` binary as a separate process, driven as the host drives hardware:
//! control over a Unix socket, the stream over another.

#![allow(clippy::unwrap_used, clippy::expect_used)] // Tests fail by panicking.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use fpga_proto::decoder::Decoder;
use fpga_proto::link::control::ControlClient;
use fpga_proto::link::{LinkRx, unix};
use fpga_proto::wire::control::{Request, ResponseBody, ResponseFrame, Status, Target};
use fpga_proto::wire::stream::{FrameEnd, FrameStatus, PacketType};

#[test]
fn host_drives_a_separate_firmware_process() {
    let dir = std::env::temp_dir().join(format!("fw-shim-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let ctl = dir.join("ctl.sock");
    let stream = dir.join("stream.sock");
    let mut child = Command::new(env!("CARGO_BIN_EXE_firmware-shim"))
        .args([
            "--cameras",
            "2x3",
            "--mode",
            "230fps",
            "--pixels",
            "pattern",
        ])
        .arg("--control")
        .arg(format!("unix:{}", ctl.display()))
        .arg("--stream")
        .arg(format!("unix:{}", stream.display()))
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    assert!(lines.next().unwrap().unwrap().starts_with("control: unix:"));
    assert!(lines.next().unwrap().unwrap().starts_with("stream: unix:"));

    let (tx, rx) = unix::connect(&ctl).unwrap();
    let mut client = ControlClient::new(tx, rx, Duration::from_secs(5), 2);
    let ResponseBody::Ping(p) = client.request(Request::Ping).unwrap().body else {
        panic!()
    };
    assert_eq!(p.present, 0b11_1111);
    let (_stx, mut srx) = unix::connect(&stream).unwrap();
    assert_eq!(
        client
            .request(Request::StreamStart(Target::All))
            .unwrap()
            .status,
        Status::Ok
    );

    let mut decoder = Decoder::new();
    let mut starts: std::collections::BTreeMap<u32, Vec<u64>> = Default::default();
    let mut ends = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(20);
    while ends.len() < 6 * 4 && Instant::now() < deadline {
        let Ok(b) = srx.recv(Duration::from_millis(200)) else {
            continue;
        };
        decoder.feed(b, &mut |p| match p.header.packet_type {
            PacketType::FrameStart => starts
                .entry(p.header.frame_id)
                .or_default()
                .push(p.header.timestamp),
            PacketType::FrameEnd => ends.push(FrameEnd::parse(&p.payload).unwrap()),
            PacketType::Rows => {}
        });
    }
    assert!(ends.len() >= 24, "only {} frames ended", ends.len());
    assert!(
        ends.iter()
            .all(|e| e.status == FrameStatus::Complete && e.rows_sent == 384)
    );
    assert_eq!(decoder.stats().problems(), 0);
    // The FPGA stamps each start on its own clock: the six cameras start each frame within
    // the I2C masters' stated start jitter (1 us, 230 cycles), and not all on one cycle.
    let mut spreads = Vec::new();
    for (frame, ts) in &starts {
        if ts.len() == 6 {
            let spread = ts.iter().max().unwrap() - ts.iter().min().unwrap();
            assert!(spread <= 232, "frame {frame}: {ts:?}");
            spreads.push(spread);
        }
    }
    assert!(
        !spreads.is_empty() && spreads.iter().all(|s| *s > 0),
        "{spreads:?}"
    );
    let ResponseBody::Status(st) = client.request(Request::GetStatus).unwrap().body else {
        panic!()
    };
    assert_eq!(st.streaming, 0b11_1111);
    assert!(st.packets_sent > 0);
    assert_eq!(
        client
            .request(Request::StreamStop(Target::All))
            .unwrap()
            .status,
        Status::Ok
    );
    // Hang up the stream, then the control link: the firmware exits.
    drop(srx);
    drop(_stx);
    drop(client);
    let status = child.wait().unwrap();
    assert!(status.success());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_missing_camera_is_reported_or_aborts_as_asked() {
    let out = Command::new(env!("CARGO_BIN_EXE_firmware-shim"))
        .args([
            "--stream",
            "unix:/tmp/fw-shim-abort.sock",
            "--missing",
            "2",
            "--on-fault",
            "abort",
            "--control",
            "unix:/tmp/fw-shim-abort-ctl.sock",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bring-up: camera 2: Missing"), "{err}");
}

#[test]
fn bad_options_fail_with_one_line() {
    let out = Command::new(env!("CARGO_BIN_EXE_firmware-shim"))
        .args(["--stream", "tcp:1234"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--stream must be unix:PATH"), "{err}");
    let out = Command::new(env!("CARGO_BIN_EXE_firmware-shim"))
        .args(["--stream", "unix:/tmp/x.sock", "--cameras", "10x6"])
        .output()
        .unwrap();
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("does not fit"),
        "{:?}",
        out
    );
}

/// `--i2c sim:N`: the hardware path (a thread per bus, the embedded-hal driver) in its own
/// process, driven by the host's control client; it reports the measured stream-on spread, and
/// a bus started 50 us late shows in it.
#[test]
fn the_hardware_path_runs_over_simulated_buses_and_reports_the_start_spread() {
    use std::io::Read;
    let dir = std::env::temp_dir().join(format!("fw-shim-i2c-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let ctl = dir.join("ctl.sock");
    let mut child = Command::new(env!("CARGO_BIN_EXE_firmware-shim"))
        .args([
            "--i2c",
            "sim:6",
            "--mode",
            "60fps",
            "--start-delay-us",
            "2:50",
        ])
        .arg("--control")
        .arg(format!("unix:{}", ctl.display()))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    assert!(lines.next().unwrap().unwrap().starts_with("control: unix:"));
    let (tx, rx) = unix::connect(&ctl).unwrap();
    let mut client = ControlClient::new(tx, rx, Duration::from_secs(5), 2);
    let ResponseBody::Ping(p) = client.request(Request::Ping).unwrap().body else {
        panic!()
    };
    assert_eq!(p.present, 0b11_1111);
    let r = client.request(Request::StreamStart(Target::All)).unwrap();
    assert_eq!(r.status, Status::Ok);
    // Its status carries the board's clock, which runs in real time (the host times a quiet
    // stream on it).
    let uptime = |client: &mut ControlClient<_, _>| match client.request(Request::GetStatus) {
        Ok(ResponseFrame {
            body: ResponseBody::Status(s),
            ..
        }) => s.uptime_cycles as f64 / 230.4e6,
        other => panic!("{other:?}"),
    };
    let first = uptime(&mut client);
    // Give the server a poll to log the spread, then hang up: the firmware exits.
    std::thread::sleep(Duration::from_millis(200));
    let moved = uptime(&mut client) - first;
    assert!(
        (0.1..2.0).contains(&moved),
        "the clock moved {moved} s in 0.2 s"
    );
    drop(client);
    let status = child.wait().unwrap();
    let mut err = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    assert!(status.success(), "{err}");
    assert!(
        err.contains("6 of 6 cameras up over the driver path"),
        "{err}"
    );
    let line = err
        .lines()
        .find(|l| l.contains("stream on: 6 buses started within"))
        .unwrap_or_else(|| panic!("{err}"));
    let within: f64 = line
        .split("within ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|v| v.parse().ok())
        .unwrap();
    assert!((50.0..52.0).contains(&within), "{line}");
    assert!(line.ends_with("last bus 2)"), "{line}");
}

#[test]
fn a_missing_i2c_device_is_named() {
    let out = Command::new(env!("CARGO_BIN_EXE_firmware-shim"))
        .args([
            "--i2c",
            "/dev/i2c-mcam-none",
            "--control",
            "unix:/tmp/fw-none.sock",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("/dev/i2c-mcam-none") && err.contains("no such device"),
        "{err}"
    );
}
