//! `mcam acquire` against a separate `firmware-shim` process, as against hardware: every
//! preset on a small sub-array, control and stream over Unix sockets; and a recording of that
//! link replayed with injected corruption, counted exactly.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use crate::common;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use bytes::Bytes;
use common::{Store, mcam_json as mcam, pattern, python_check};
use fpga_proto::decoder::decode_all;
use fpga_proto::wire::stream::{DEFAULT_ROWS_PER_PACKET, PacketType, packet_len};
use serde_json::{Value, json};

fn firmware_shim() -> PathBuf {
    // Built beside `mcam` by `cargo test --workspace` (the firmware-shim package's own tests
    // need it too).
    let p = Path::new(env!("CARGO_BIN_EXE_mcam")).with_file_name("firmware-shim");
    assert!(
        p.exists(),
        "{} not built: run `cargo build -p firmware-shim` (cargo test --workspace does)",
        p.display()
    );
    p
}

struct Shim {
    child: Child,
    uri: String,
}

impl Drop for Shim {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn spawn_shim(dir: &Path, grid: &str) -> Shim {
    let ctl = dir.join("ctl.sock");
    let stream = dir.join("stream.sock");
    let mut child = Command::new(firmware_shim())
        .args(["--cameras", grid, "--pixels", "pattern"])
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
    Shim {
        child,
        uri: format!(
            "unix:{}?stream={}&cameras={grid}",
            ctl.display(),
            stream.display()
        ),
    }
}

#[test]
fn every_preset_acquires_through_a_firmware_shim_process() {
    let dir = tempfile::tempdir().unwrap();
    for mode in ["15fps", "60fps", "230fps", "full"] {
        let sub = dir.path().join(mode);
        std::fs::create_dir_all(&sub).unwrap();
        let shim = spawn_shim(&sub, "1x2");
        let out = sub.join("run.zarr");
        let v = mcam(&[
            "acquire",
            "--connect",
            &shim.uri,
            "--mode",
            mode,
            "--frames",
            "2",
            "--out",
            out.to_str().unwrap(),
            "--json",
        ]);
        for key in [
            "frames_complete",
            "frames_incomplete",
            "snapshots",
            "bytes",
            "gigapixels_per_s",
            "start_skew_s",
        ] {
            assert!(v.get(key).is_some(), "{mode}: {key}");
        }
        assert_eq!(
            (
                &v["snapshots"],
                &v["frames_complete"],
                &v["frames_incomplete"]
            ),
            (&json!(2), &json!(4), &json!(0)),
            "{mode}: {v}"
        );
        // Measured on the FPGA's clock: within the I2C masters' 1 us start jitter.
        let skew = v["start_skew_s"].as_f64().unwrap();
        assert!(skew > 0.0 && skew <= 1.01e-6, "{mode}: {skew}");
        let s = Store::open(&out);
        let shape = s.shape();
        let (h, w) = (shape[3] as usize, shape[4] as usize);
        let px = s.frame(1, 0, 1);
        assert_eq!(px[(h - 1) * w + w / 2], pattern(1, h - 1, w / 2), "{mode}");
        if mode == "60fps" {
            python_check(
                &out,
                &json!({
                    "frames": 2, "grid": [1, 2], "size": [w, h],
                    "complete": [[[true, true]], [[true, true]]],
                    "pixels": [[1, 0, 0, 5, 7, pattern(0, 5, 7)]],
                }),
            );
        }
    }
}

/// Offsets and headers of every packet of a clean recording.
fn packets(bytes: &[u8]) -> Vec<(usize, fpga_proto::wire::stream::StreamRepr)> {
    let (decoded, stats) = decode_all(Bytes::copy_from_slice(bytes));
    assert_eq!(stats.problems(), 0);
    let mut at = 0;
    decoded
        .iter()
        .map(|d| {
            let here = at;
            at += packet_len(d.payload.len());
            (here, d.header)
        })
        .collect()
}

#[test]
fn a_corrupted_recording_replays_with_exact_counts() {
    let dir = tempfile::tempdir().unwrap();
    let shim = spawn_shim(dir.path(), "1x2");
    let out = dir.path().join("live.zarr");
    let raw = dir.path().join("link.bin");
    let live = mcam(&[
        "acquire",
        "--connect",
        &shim.uri,
        "--mode",
        "230fps",
        "--frames",
        "4",
        "--out",
        out.to_str().unwrap(),
        "--record-raw",
        raw.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(live["frames_complete"], json!(8));
    // A clean replay gives the live acquisition's frames.
    let clean = mcam(&[
        "replay",
        raw.to_str().unwrap(),
        "--out",
        dir.path().join("clean.zarr").to_str().unwrap(),
        "--frames",
        "4",
        "--json",
    ]);
    assert_eq!(clean["frames_complete"], json!(8));
    assert_eq!(clean["decoder"]["packets"], live["decoder"]["packets"]);

    // Inject three faults into the first four snapshots.
    let mut bytes = std::fs::read(&raw).unwrap();
    let list = packets(&bytes);
    // The snapshots' frame ids in order (the two cameras' packets interleave).
    let frames: Vec<u32> = list
        .iter()
        .map(|(_, h)| h.frame_id)
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .collect();
    let find = |cam: u8, frame: u32, ty: PacketType, row: u16| {
        list.iter()
            .find(|(_, h)| {
                h.camera == cam && h.frame_id == frame && h.packet_type == ty && h.first_row == row
            })
            .copied()
            .unwrap()
    };
    // The firmware's packets of `ROWS` rows (the default the plan leaves).
    const ROWS: u16 = DEFAULT_ROWS_PER_PACKET;
    let rows = usize::from(ROWS);
    // 1. A payload bit flip: camera 1, second snapshot, its second packet (rows ROWS..2 ROWS).
    let (at, _) = find(1, frames[1], PacketType::Rows, ROWS);
    bytes[at + 48 + 100] ^= 0x10;
    // 2. A header byte: camera 0, third snapshot, its seventh packet.
    let (at, _) = find(0, frames[2], PacketType::Rows, 6 * ROWS);
    bytes[at + 13] ^= 0x01;
    // 3. A lost frame-end record: camera 1, fourth snapshot (its rows all arrive).
    let (at, h) = find(1, frames[3], PacketType::FrameEnd, 0);
    // A lost packet shows in the link's sequence only if a later one arrives.
    let followed = list.last().is_some_and(|(last, _)| *last != at);
    let len = packet_len(h.payload_len as usize);
    bytes.drain(at..at + len);
    let bad = dir.path().join("bad.bin");
    std::fs::write(&bad, &bytes).unwrap();
    std::fs::copy(
        dir.path().join("link.bin.json"),
        dir.path().join("bad.bin.json"),
    )
    .unwrap();
    let store = dir.path().join("bad.zarr");
    let v = mcam(&[
        "replay",
        bad.to_str().unwrap(),
        "--out",
        store.to_str().unwrap(),
        "--frames",
        "4",
        "--json",
    ]);
    let d = &v["decoder"];
    assert_eq!(d["bad_payload_crc"], json!(1), "{v}");
    assert_eq!(d["bad_headers"], json!(1), "{v}");
    assert_eq!(d["resyncs"], json!(1), "{v}");
    // Two row packets are not delivered: the one whose payload failed its CRC (dropped whole
    // once its header verified) and the one skipped while resynchronizing past its header.
    assert_eq!(
        d["bytes_skipped"],
        json!(2 * packet_len(rows * 1024)),
        "{v}"
    );
    // Gaps in the link's sequence: the header-damaged packet, the bad-payload one (dropped
    // whole, its number unused), and the removed frame-end record when a later packet (of
    // camera 0) reveals it. Per camera: camera 0's damaged packet and camera 1's bad-payload
    // one; camera 1's frame end is its last packet, so nothing of camera 1 reveals its loss.
    assert_eq!(d["seq_missing"], json!(2 + u64::from(followed)), "{v}");
    assert_eq!(d["camera_seq_gaps"], json!(2), "{v}");
    assert_eq!(v["frames_incomplete"], json!(3), "{v}");
    assert_eq!(v["frames_complete"], json!(5), "{v}");
    assert_eq!(v["rows_missing"], json!(2 * rows), "{v}");
    // No corrupted frame is marked complete.
    let s = Store::open(&store);
    assert_eq!(s.complete(0), vec![true, true]);
    assert_eq!(s.complete(1), vec![true, false]);
    assert_eq!(s.complete(2), vec![false, true]);
    assert_eq!(s.complete(3), vec![true, false]);
    // What did arrive is kept: the damaged frames' other rows are intact.
    let px = s.frame(1, 0, 1);
    assert_eq!(px[(rows - 1) * 1024 + 3], pattern(1, rows - 1, 3));
    assert_eq!(px[2 * rows * 1024 + 3], pattern(1, 2 * rows, 3));
    assert_eq!(px[rows * 1024 + 3], 0, "missing rows read as 0");
    assert_eq!(px[(2 * rows - 1) * 1024 + 3], 0, "missing rows read as 0");
}

fn snapshots_in(store: &Path) -> u64 {
    std::fs::read_to_string(store.join("raw/zarr.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<Value>(&t).ok())
        .and_then(|v| v["shape"][0].as_u64())
        .unwrap_or(0)
}

fn long_acquisition(store: &Path) -> Child {
    Command::new(env!("CARGO_BIN_EXE_mcam"))
        .args([
            "acquire",
            "--connect",
            "sim?cameras=1x2&pixels=pattern",
            "--mode",
            "230fps",
            "--frames",
            "10000000",
            "--json",
            "--out",
        ])
        .arg(store)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn wait_for_snapshots(store: &Path, n: u64) {
    let t = std::time::Instant::now();
    while snapshots_in(store) < n {
        assert!(t.elapsed().as_secs() < 60, "no snapshots arrived");
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
}

#[test]
fn ctrl_c_stops_cleanly_and_finalizes_the_store() {
    stops_cleanly_on("INT");
}

#[test]
fn sigterm_and_sighup_stop_cleanly_and_finalize_the_store() {
    // Issue 19: a scheduler's SIGTERM or a closed terminal's SIGHUP killed the process with
    // the store unfinished.
    stops_cleanly_on("TERM");
    stops_cleanly_on("HUP");
}

/// An acquisition sent `signal` stops, exits 1 saying so, and finishes its store.
fn stops_cleanly_on(signal: &str) {
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("run.zarr");
    let child = long_acquisition(&store);
    wait_for_snapshots(&store, 3);
    let status = Command::new("kill")
        .args([&format!("-{signal}"), &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let out = child.wait_with_output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(1),
        "interrupted runs are not successes"
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("interrupted after"), "{err}");
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["interrupted"], json!(true));
    let s = Store::open(&store);
    let n = s.shape()[0];
    assert_eq!(json!(n), v["snapshots"]);
    let attrs = s.attrs(&store);
    assert_eq!(attrs["finished"], json!(true));
    assert_eq!(attrs["frames_written"], json!(n));
    let complete: usize = (0..n)
        .map(|f| s.complete(f).iter().filter(|c| **c).count())
        .sum();
    assert_eq!(json!(complete), v["frames_complete"]);
}

#[test]
fn a_killed_acquisition_leaves_a_store_readable_up_to_its_last_snapshot() {
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("run.zarr");
    let mut child = long_acquisition(&store);
    wait_for_snapshots(&store, 5);
    child.kill().unwrap(); // SIGKILL: nothing gets to finish anything
    child.wait().unwrap();
    let s = Store::open(&store);
    let n = s.shape()[0];
    assert!(n >= 5);
    // Every snapshot the store admits to is whole: pixels, then bookkeeping, then the shape.
    for f in 0..n {
        assert_eq!(s.complete(f), vec![true, true], "snapshot {f}");
        let px = s.frame(f, 0, 1);
        assert_eq!(px[383 * 1024 + 1000], pattern(1, 383, 1000));
    }
    assert_eq!(s.attrs(&store)["finished"], json!(false));
    let expect_complete: Vec<Value> = (0..n).map(|_| json!([[true, true]])).collect();
    python_check(
        &store,
        &json!({
            "frames": n, "grid": [1, 2], "size": [1024, 384],
            "complete": expect_complete,
            "pixels": [[n - 1, 0, 0, 1, 1, pattern(0, 1, 1)]],
            "frames_written": 0,
        }),
    );
}

#[test]
fn control_over_a_serial_line_with_the_stream_on_a_socket() {
    let dir = tempfile::tempdir().unwrap();
    let stream = dir.path().join("stream.sock");
    let mut child = Command::new(firmware_shim())
        .args([
            "--cameras",
            "1x2",
            "--pixels",
            "pattern",
            "--control",
            "pty",
        ])
        .arg("--stream")
        .arg(format!("unix:{}", stream.display()))
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let control = lines.next().unwrap().unwrap();
    let tty = control.strip_prefix("control: ").unwrap().to_string();
    assert!(lines.next().unwrap().unwrap().starts_with("stream: unix:"));
    let shim = Shim {
        child,
        uri: format!("serial:{tty}?stream=unix:{}&cameras=1x2", stream.display()),
    };
    let out = dir.path().join("serial.zarr");
    let v = mcam(&[
        "acquire",
        "--connect",
        &shim.uri,
        "--mode",
        "230fps",
        "--frames",
        "2",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(v["frames_complete"], json!(4), "{v}");
}

/// One run of the fault campaign: what was injected and what came of it.
#[derive(Debug, Default)]
struct CampaignTally {
    runs: usize,
    killed: usize,
    frames_checked: u64,
    frames_incomplete: u64,
    cameras_lost: usize,
}

/// Check a store the campaign wrote: every camera frame marked complete is exactly the
/// fault-free run's (the firmware's pattern, which a clean run reproduces byte for byte), and
/// with the run's account, every other frame is counted as incomplete, dropped or absent.
fn check_campaign_store(store: &Path, account: Option<&Value>, tally: &mut CampaignTally) {
    let raw = store.join("raw/zarr.json");
    if !raw.exists() {
        // Killed before the store's metadata was written: nothing claimed to be there.
        assert!(account.is_none());
        return;
    }
    let s = Store::open(store);
    let shape = s.shape();
    let (n, cams, h, w) = (
        shape[0],
        (shape[1] * shape[2]) as usize,
        shape[3] as usize,
        shape[4] as usize,
    );
    let mut complete = 0u64;
    for f in 0..n {
        for (c, ok) in s.complete(f).into_iter().enumerate() {
            if !ok {
                continue;
            }
            complete += 1;
            let px = s.frame(f, 0, c as u64);
            for row in 0..h {
                for x in 0..w {
                    assert_eq!(
                        px[row * w + x],
                        pattern(c, row, x),
                        "{}: snapshot {f} camera {c} marked complete differs at row {row}, x {x}",
                        store.display()
                    );
                }
            }
        }
    }
    tally.frames_checked += complete;
    if let Some(v) = account {
        let get = |k: &str| v[k].as_u64().unwrap();
        assert_eq!(get("snapshots"), n, "{v}");
        assert_eq!(get("frames_complete"), complete, "{v}");
        let absent = v["cameras_absent"].as_array().unwrap().len() as u64;
        assert_eq!(
            get("frames_complete") + get("frames_incomplete") + get("frames_dropped") + absent * n,
            n * cams as u64,
            "every camera frame of every snapshot accounted for: {v}"
        );
        tally.frames_incomplete += get("frames_incomplete") + get("frames_dropped");
        tally.cameras_lost += absent as usize;
    }
}

#[test]
fn a_seeded_fault_campaign_keeps_complete_frames_exact_and_accounts_for_the_rest() {
    // Issue 19: acquisitions with link bit errors and lost buffers, transient I2C NACKs (up to
    // the retries, and beyond them, which loses the camera) and kills at random instants.
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(19);
    let dir = tempfile::tempdir().unwrap();
    let mut tally = CampaignTally::default();
    for run in 0..16 {
        let clean = run == 0;
        let ber = if clean {
            0.0
        } else {
            [0.0, 1e-7, 1e-6][rng.random_range(0..3)]
        };
        let drop = if clean {
            0.0
        } else {
            [0.0, 0.0, 0.01][rng.random_range(0..3)]
        };
        // Run 1 always loses a camera (more NACKs than bring-up retries).
        let nacks = match run {
            0 => 0,
            1 => 3,
            _ => [0, 0, 1, 2, 3][rng.random_range(0..5)],
        };
        let kill_ms = (run > 1 && rng.random_bool(0.3)).then(|| rng.random_range(20..600));
        let uri = format!(
            "sim?cameras=1x2&pixels=pattern&seed={}&link_ber={ber}&link_drop={drop}&i2c_nacks={}:{nacks}",
            rng.random_range(1..1000u32),
            rng.random_range(0..2u32),
        );
        let store = dir.path().join(format!("run{run}.zarr"));
        let child = Command::new(env!("CARGO_BIN_EXE_mcam"))
            .args([
                "acquire",
                "--connect",
                &uri,
                "--mode",
                "230fps",
                "--frames",
                "8",
            ])
            .args(["--json", "--out"])
            .arg(&store)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        tally.runs += 1;
        let account = match kill_ms {
            Some(ms) => {
                let mut child = child;
                std::thread::sleep(std::time::Duration::from_millis(ms));
                let _ = child.kill();
                let out = child.wait_with_output().unwrap();
                // It may have finished first; then its account must hold too.
                if out.status.success() {
                    Some(serde_json::from_slice::<Value>(&out.stdout).unwrap())
                } else {
                    tally.killed += 1;
                    None
                }
            }
            None => {
                let out = child.wait_with_output().unwrap();
                assert!(
                    out.status.success(),
                    "{uri}: {}",
                    String::from_utf8_lossy(&out.stderr)
                );
                Some(serde_json::from_slice::<Value>(&out.stdout).unwrap())
            }
        };
        if clean {
            let v = account.as_ref().unwrap();
            assert_eq!(
                v["frames_complete"],
                json!(16),
                "the fault-free run is whole: {v}"
            );
        }
        check_campaign_store(&store, account.as_ref(), &mut tally);
    }
    // The campaign did hit what it set out to: damaged frames, a lost camera, kills.
    assert!(tally.frames_incomplete > 0, "{tally:?}");
    assert!(tally.cameras_lost > 0, "{tally:?}");
    assert!(tally.killed > 0, "{tally:?}");
    assert!(tally.frames_checked > 100, "{tally:?}");
    eprintln!("fault campaign: {tally:?}");
}

/// An acquisition from `shim` into `store` that runs until something stops it, with its
/// account as JSON on stdout, once it has written 3 snapshots.
fn endless_acquisition(shim: &Shim, store: &Path) -> Child {
    let child = Command::new(env!("CARGO_BIN_EXE_mcam"))
        .args(["acquire", "--connect", &shim.uri, "--mode", "230fps"])
        .args(["--frames", "10000000", "--json", "--out"])
        .arg(store)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_snapshots(store, 3);
    child
}

#[test]
fn when_the_firmware_dies_the_account_is_printed_and_the_store_finished() {
    // Issue 19: every exit path prints the acquisition's account, the link dying included.
    let dir = tempfile::tempdir().unwrap();
    let mut shim = spawn_shim(dir.path(), "1x2");
    let store = dir.path().join("run.zarr");
    let child = endless_acquisition(&shim, &store);
    shim.child.kill().unwrap();
    let _ = shim.child.wait();
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("failed after") && err.contains("the store holds them"),
        "{err}"
    );
    let v: Value = serde_json::from_slice(&out.stdout).expect("the account, as JSON");
    let s = Store::open(&store);
    let n = s.shape()[0];
    assert!(n >= 3);
    assert_eq!(v["snapshots"], json!(n), "{v}");
    assert_eq!(s.attrs(&store)["finished"], json!(true));
}

#[test]
fn when_the_firmware_stalls_it_is_reported_in_seconds_and_the_store_finished() {
    // Issue 19: a hung board (here the firmware process stopped with SIGSTOP) used to be
    // noticed only after the 30 s idle timeout, as "no response to StreamStop". The quiet
    // stream now makes the host ask for the instrument's status, which gets no answer.
    let dir = tempfile::tempdir().unwrap();
    let shim = spawn_shim(dir.path(), "1x2");
    let store = dir.path().join("run.zarr");
    let child = endless_acquisition(&shim, &store);
    let pid = shim.child.id().to_string();
    assert!(
        Command::new("kill")
            .args(["-STOP", &pid])
            .status()
            .unwrap()
            .success()
    );
    let stalled = std::time::Instant::now();
    let out = child.wait_with_output().unwrap();
    let took = stalled.elapsed();
    let _ = Command::new("kill").args(["-CONT", &pid]).status();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("stopped responding"), "{err}");
    // Two seconds of quiet, a status request's retries, a stop's retries: well inside the
    // 30 s idle timeout that used to be the only limit.
    assert!(took.as_secs_f64() < 15.0, "reported after {took:?}: {err}");
    let v: Value = serde_json::from_slice(&out.stdout).expect("the account, as JSON");
    let s = Store::open(&store);
    assert!(s.shape()[0] >= 3);
    assert_eq!(v["snapshots"], json!(s.shape()[0]), "{v}");
    assert_eq!(s.attrs(&store)["finished"], json!(true));
}
