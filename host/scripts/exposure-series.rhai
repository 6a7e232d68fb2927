// Exposure series: the same mode at several exposures, one store each.
//
//   mcam script host/scripts/exposure-series.rhai --out-dir runs/
//   mcam script host/scripts/exposure-series.rhai --set uri=unix:/tmp/ctl --set frames=10
//
// Exposures below the rolling-shutter minimum (2.5 ms at 230 fps) are refused by the planner,
// so the series starts there.

let uri = arg("uri", "sim");
let frames = arg("frames", 2);
let cam = connect(uri);
let id = cam.identify();
log(`connected to ${id.uri}: ${id.models.len()} sensors, grid ${id.grid}`);

let p = cam.apply("230fps");
log(`230fps: ${p.width}x${p.height} at ${p.fps} fps, minimum exposure ${p.required_exposure_s * 1000.0} ms`);

for ms in [2.5, 3.0, 3.5, 4.0] {
    let p = cam.set_exposure_ms(ms);
    let lines = cam.read_register("coarse_integration_time");
    let r = cam.acquire(frames, `exposure-${ms}ms.zarr`);
    log(`exposure ${p.exposure_s * 1000.0} ms (${p.exposure_lines} lines; sensors report ${lines}): ${r.frames_complete} complete, ${r.frames_incomplete} incomplete -> ${r.out}`);
}

let c = cam.counters();
log(`firmware: ${c.packets_sent} packets, ${c.rows_dropped} rows dropped, ${c.i2c_errors} I2C errors`);
