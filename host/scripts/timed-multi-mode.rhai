// A timed multi-mode acquisition: a fast 230 fps burst, then 60 fps, then a full-resolution
// 15 fps snapshot, with a pause between, timing each step.
//
//   mcam script host/scripts/timed-multi-mode.rhai --out-dir runs/ --set pause_ms=500

let uri = arg("uri", "sim");
let pause = arg("pause_ms", 100);
let cam = connect(uri);
log(`presets: ${modes()}`);

let steps = [
    #{ mode: "230fps", frames: 4 },
    #{ mode: "60fps", frames: 2 },
    #{ mode: "15fps", frames: 1 },
];

let total = 0;
for step in steps {
    let t = timestamp();
    let p = cam.apply(step.mode);
    let r = cam.acquire(step.frames, `${step.mode}.zarr`);
    total += r.frames_complete;
    log(`${step.mode}: ${r.snapshots} snapshots of ${p.width}x${p.height} (${r.frames_complete} complete camera frames) in ${t.elapsed} s, I2C ${p.i2c_time_s * 1000.0} ms`);
    sleep_ms(pause);
}

// A custom mode between the presets: a 2048x1024 window, 2x binning, as fast as it goes.
let p = plan(#{ crop: "2048x1024", downsample: 2, fps: "max" });
log(`custom window would run at ${p.fps} fps (limited by ${p.limited_by})`);
log(`done: ${total} complete camera frames`);
