// Acquire swimming larvae, reconstruct, track them, and score the tracks against the
// simulator's truth: the whole chain in one script.
//
//   mcam script host/scripts/track-larvae.rhai --set calibration=calib.json --out-dir runs/
//
// `calibration` is a calibration of the same instrument and mode (`mcam calibrate`); the
// other settings: `uri`, `frames`, `method` (`direct` or `cnn`), `linker` (`lap` or `paper`).
// Option maps take the commands' options by name (`no_figures: true` is `--no-figures`).

let uri = arg("uri", "sim?cameras=1x3&scene=zebrafish-tracking");
let frames = arg("frames", 6);
let calibration = arg("calibration", "calib.json");
let cam = connect(uri);
let p = cam.apply("230fps");
log(`230fps: ${p.width}x${p.height}`);
let run = cam.acquire(frames, "larvae.zarr", #{ compress: "zstd" });
log(`acquired ${run.frames_complete} camera frames -> ${run.out}`);

let r = reconstruct("larvae.zarr", calibration, "larvae-recon.zarr", #{ method: arg("method", "direct") });
log(`reconstructed ${r.frames} snapshots, ${r.seconds_per_frame} s each`);

let t = track("larvae-recon.zarr", "tracks", #{ method: arg("linker", "lap"), no_figures: true });
log(`${t.tracks} tracks from ${t.detections} detections in ${t.snapshots} snapshots`);

let s = evaluate("tracks", #{ truth: "larvae.zarr" });
log(`precision ${s.precision}, recall ${s.recall}, IDF1 ${s.idf1}, ${s.id_switches} identity switches`);
log(`position error ${s.position_um.median_abs} um (median), heading ${s.heading_deg.rmse} deg (rms)`);
