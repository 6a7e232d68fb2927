//! Acquisition scripts in Rhai (`mcam script FILE.rhai`), on the same API as the CLI.
//!
//! What a script can call:
//!
//! | function | does |
//! |---|---|
//! | `connect(uri)` | open an instrument (`sim`, `unix:...`, ...), returns a handle |
//! | `modes()` | the preset names |
//! | `plan(name)` / `plan(map)` | a preset's / custom mode's plan as a map (nothing written) |
//! | `cam.apply(name)` / `cam.apply(map)` | plan for this instrument and apply; returns the plan |
//! | `cam.set_exposure_ms(ms)`, `cam.set_gain(g)` | change the applied mode (checked) |
//! | `cam.set_exposure_and_gain(ms, g)` | both at once, landing in the same frame |
//! | `cam.acquire(n, "store.zarr")` / `(..., map)` | acquire `n` snapshots into a new store (`compress: "zstd"` or `"zstd:LEVEL"`, `force: true` to replace one); returns the account (the store's path in `out`) |
//! | `cam.counters()`, `cam.identify()` | the firmware's counters, the sensors' identity |
//! | `cam.read_register(name)` | a CCS register (by its CCS name) from every present sensor |
//! | `reconstruct(run, calibration, out)` / `(..., map)` | `mcam reconstruct` with its options by name (`#{method: "direct", h_max: 1.5}`); returns its account |
//! | `track(recon, out)` / `track(recon, out, map)` | `mcam track` with its options by name (`kind`, `method`, `video`, ...); returns the summary |
//! | `evaluate(path, map)` | `mcam evaluate` with its options by name (`truth`, `gauge_layout`, `gauge_heights`, ...): what `--json` prints |
//! | `evaluate_tracks(tracks, run)` | `evaluate(tracks, #{truth: run})` |
//! | `arg(name, default)` | a `--set name=value` from the command line |
//! | `sleep_ms(ms)`, `log(msg)` | wait; write a log line (stderr, and `tracing`) |
//!
//! `log` always logs, numbers included (Rhai's base-10 `log(x)` is shadowed; `log(x, 10.0)`
//! and `ln(x)` remain). Scripts are bounded: [`MAX_STRING`] bytes a string,
//! [`MAX_ARRAY`] elements an array or map, [`MAX_OPERATIONS`] operations in all; going past
//! one stops the script with an error naming the limit instead of exhausting memory.
//!
//! Option maps take the commands' options by name, `_` for `-` (`true` for a flag, an array
//! for a list; paths relative to the output directory), through the commands' own parsers.
//! A custom mode map takes `crop` (`"WxH"` or `"X,Y,WxH"`), `downsample`, `fps` (number or
//! `"max"`), `exposure_ms` (number or `"auto"`), `overlap`, `gain`. Relative store paths are
//! under the output directory. Any error stops the script with `FILE:LINE:COL: message`; an
//! acquisition that was running finishes its store first, so stores are always consistent.

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use rhai::{Dynamic, Engine, EvalAltResult, Map, Position};

use crate::acquire::{self, AcquireOptions};
use crate::device::Mcam;
use crate::plan::{self, ModeRequest, Plan};
use crate::store::{StoreConfig, ZarrSink};

/// Longest string a script may build, bytes.
pub const MAX_STRING: usize = 1 << 20;
/// Most elements in one array or map of a script.
pub const MAX_ARRAY: usize = 1 << 20;
/// Most operations a script may run (a runaway loop ends without a kill -9).
pub const MAX_OPERATIONS: u64 = 50_000_000;

/// Why a script failed.
#[derive(Debug, thiserror::Error)]
#[error("{file}:{line}:{column}: {message}")]
pub struct ScriptError {
    /// Script file.
    pub file: String,
    /// Line (1-based; 0 if unknown).
    pub line: usize,
    /// Column (1-based; 0 if unknown).
    pub column: usize,
    /// What went wrong.
    pub message: String,
}

/// How to run a script.
#[derive(Debug, Clone, Default)]
pub struct ScriptConfig {
    /// Where relative store paths go.
    pub out_dir: PathBuf,
    /// `--set name=value` pairs, read with `arg(name, default)`.
    pub args: BTreeMap<String, String>,
    /// Where each log line also goes as it is logged (the CLI prints it to stderr); every
    /// line is kept in the report and traced under `mcam::script` either way.
    pub echo: Option<fn(&str)>,
}

/// What a script did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ScriptReport {
    /// Its `log(...)` lines.
    pub log: Vec<String>,
    /// Stores it wrote.
    pub stores: Vec<PathBuf>,
    /// Its acquisitions that did not get every snapshot whole, one line each.
    pub incomplete: Vec<String>,
}

#[derive(Clone)]
struct Cam(Rc<RefCell<Mcam>>);

type Res<T> = Result<T, Box<EvalAltResult>>;

fn fail<T>(message: impl std::fmt::Display) -> Res<T> {
    Err(message.to_string().into())
}

/// A script error from `e` and its causes, on one line.
fn failed<T>(e: impl std::error::Error) -> Res<T> {
    Err(crate::error_chain(&e).into())
}

fn to_dyn(v: &impl serde::Serialize) -> Res<Dynamic> {
    rhai::serde::to_dynamic(v)
}

/// A script's option map as command-line words, the convention Python's keywords follow too:
/// `h_max: 1.5` is `--h-max=1.5`, `true` a flag, `false` `--flag=false` (left off where the
/// command has the flag, refused by name where not: [`crate::words::parse`]), `()` nothing,
/// an array its items joined by commas.
fn words_of_map(m: Map) -> Vec<String> {
    let mut words = Vec::new();
    for (key, value) in m {
        let flag = format!("--{}", key.replace('_', "-"));
        if value.is_unit() {
            continue;
        }
        if let Some(b) = value.clone().try_cast::<bool>() {
            words.push(if b { flag } else { format!("{flag}=false") });
            continue;
        }
        let text = match value.clone().try_cast::<rhai::Array>() {
            Some(items) => items
                .iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join(","),
            None => value.to_string(),
        };
        words.push(format!("{flag}={text}"));
    }
    words
}

/// The analysis verbs: reconstruct, track, evaluate (paths relative to `out_dir`), their
/// options parsed by the commands' own parsers.
fn register_analysis(engine: &mut Engine, out_dir: &Path) {
    let under = {
        let out_dir = out_dir.to_path_buf();
        move |p: &Path| {
            if p.is_absolute() {
                p.to_path_buf()
            } else {
                out_dir.join(p)
            }
        }
    };
    let at = under.clone();
    let reconstruct = move |run: &str, cal: &str, out: &str, m: Map| -> Res<Dynamic> {
        use crate::reconstruction::options::ReconstructOptions;
        let mut o = ReconstructOptions::from_words(words_of_map(m))
            .or_else(|e| fail(format!("reconstruct options: {e}")))?;
        for p in [&mut o.model, &mut o.save_model, &mut o.png]
            .into_iter()
            .flatten()
        {
            *p = at(p);
        }
        let r = o.resolve(&at(Path::new(cal))).or_else(failed)?;
        let report = crate::reconstruction::reconstruct_stage(
            &at(Path::new(run)),
            &r.calibration,
            &at(Path::new(out)),
            &r.stage,
            &r.method,
            r.previews.as_ref(),
            &mut |_| {},
        )
        .or_else(failed)?;
        to_dyn(&report)
    };
    let r2 = reconstruct.clone();
    engine.register_fn("reconstruct", move |run: &str, cal: &str, out: &str| {
        r2(run, cal, out, Map::new())
    });
    engine.register_fn("reconstruct", reconstruct);
    let at = under.clone();
    let track = move |recon: &str, out: &str, m: Map| -> Res<Dynamic> {
        let mut flags = crate::track::options::TrackFlags::from_words(words_of_map(m))
            .or_else(|e| fail(format!("track options: {e}")))?;
        if let Some(v) = &mut flags.video {
            *v = at(v);
        }
        let report = crate::track::options::track(
            &at(Path::new(recon)),
            &at(Path::new(out)),
            &flags,
            &mut |w| tracing::warn!("{w}"),
        )
        .or_else(failed)?;
        to_dyn(&report.json)
    };
    let t2 = track.clone();
    engine.register_fn("track", move |recon: &str, out: &str| {
        t2(recon, out, Map::new())
    });
    engine.register_fn("track", track);
    let at = under;
    let evaluate = move |path: &str, m: Map| -> Res<Dynamic> {
        let mut o = crate::evaluation::EvaluateOptions::from_words(words_of_map(m))
            .or_else(|e| fail(format!("evaluate options: {e}")))?;
        for p in [&mut o.truth, &mut o.gauge_layout, &mut o.png]
            .into_iter()
            .flatten()
        {
            *p = at(p);
        }
        let outcome =
            crate::evaluation::evaluate(&at(Path::new(path)), &o, &mut |w| tracing::warn!("{w}"))
                .or_else(failed)?;
        to_dyn(&outcome.to_json())
    };
    let e2 = evaluate.clone();
    engine.register_fn("evaluate_tracks", move |tracks: &str, run: &str| {
        let mut m = Map::new();
        m.insert("truth".into(), run.into());
        e2(tracks, m)
    });
    engine.register_fn("evaluate", evaluate);
}

fn request_of_map(m: Map) -> Res<ModeRequest> {
    let o: crate::plan::custom::ModeOptions = rhai::serde::from_dynamic(&Dynamic::from_map(m))?;
    o.request().or_else(failed)
}

fn request_of_name(name: &str) -> Res<ModeRequest> {
    ModeRequest::preset(name).map_or_else(|| failed(plan::PlanError::UnknownMode(name.into())), Ok)
}

fn plan_map(p: &Plan) -> Res<Dynamic> {
    to_dyn(p)
}

/// Acquire into `path`: the account, and a line saying what was missing unless every
/// snapshot arrived whole.
fn acquire_into(
    cam: &Cam,
    frames: i64,
    path: PathBuf,
    options: Map,
) -> Res<(Dynamic, Option<String>)> {
    let mut compression = crate::store::Compression::None;
    let mut overwrite = None;
    for (key, value) in options {
        match key.as_str() {
            "compress" => {
                compression = crate::store::Compression::parse(&value.to_string())
                    .or_else(|e| fail(format!("compress: {e}")))?;
            }
            "force" => match value.as_bool() {
                Ok(force) => overwrite = Some(crate::store::output::Overwrite::from_force(force)),
                Err(t) => return fail(format!("force must be true or false, got a {t}")),
            },
            other => return fail(format!("acquire option `{other}`: compress or force")),
        }
    }
    let Ok(frames) = u64::try_from(frames) else {
        return fail(format!("frames must be positive, got {frames}"));
    };
    if frames == 0 {
        return fail("frames must be at least 1");
    }
    let mut m = cam.0.borrow_mut();
    let identity = m.identify().or_else(failed)?;
    let Some(plan) = m.plan().cloned() else {
        return fail("no mode applied yet: call cam.apply(...) first");
    };
    let mut config = StoreConfig::for_acquisition(path.clone(), &m, &identity, &plan);
    config.compression = compression;
    if let Some(o) = overwrite {
        config.overwrite = o;
    }
    let sink = ZarrSink::create(config).or_else(failed)?;
    let stats = acquire::acquire(
        &mut m,
        frames,
        Box::new(sink),
        &AcquireOptions::default(),
        Arc::new(AtomicBool::new(false)),
    )
    .or_else(failed)?;
    let mut out = to_dyn(&stats)?;
    if let Some(map) = out.write_lock::<Map>().as_deref_mut() {
        map.insert("out".into(), path.display().to_string().into());
    }
    let missing = (stats.snapshots_complete < frames).then(|| {
        format!(
            "{}: {} of {frames} snapshots whole ({} camera frames incomplete, {} dropped)",
            path.display(),
            stats.snapshots_complete,
            stats.frames_incomplete,
            stats.frames_dropped
        )
    });
    Ok((out, missing))
}

/// Run the script at `path`.
pub fn run(path: &Path, config: &ScriptConfig) -> Result<ScriptReport, ScriptError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| ScriptError {
        file: file.clone(),
        line: 0,
        column: 0,
        message: format!("cannot read: {e}"),
    })?;
    run_text(&text, &file, config)
}

/// Run script `text` (named `file` in errors).
pub fn run_text(
    text: &str,
    file: &str,
    config: &ScriptConfig,
) -> Result<ScriptReport, ScriptError> {
    let report = Rc::new(RefCell::new(ScriptReport::default()));
    let mut engine = Engine::new();
    // Scripts are the user's, but a runaway loop or a doubling string should not need a
    // kill -9 or exhaust memory.
    engine.set_max_operations(MAX_OPERATIONS);
    engine.set_max_string_size(MAX_STRING);
    engine.set_max_array_size(MAX_ARRAY);
    engine.set_max_map_size(MAX_ARRAY);
    // `print` goes to stdout without panicking when its reader has gone (`| head`).
    engine.on_print(|text| {
        use std::io::Write;
        let _ = writeln!(std::io::stdout().lock(), "{text}");
    });
    engine.register_type_with_name::<Cam>("Mcam");
    engine.register_fn("connect", |uri: &str| -> Res<Cam> {
        Mcam::open(uri)
            .map(|m| Cam(Rc::new(RefCell::new(m))))
            .or_else(failed)
    });
    engine.register_fn("modes", || -> rhai::Array {
        plan::PRESETS
            .iter()
            .map(|n| Dynamic::from(n.to_string()))
            .collect()
    });
    engine.register_fn("plan", |name: &str| -> Res<Dynamic> {
        plan_map(&plan::plan(&request_of_name(name)?).or_else(failed)?)
    });
    engine.register_fn("plan", |m: Map| -> Res<Dynamic> {
        plan_map(&plan::plan(&request_of_map(m)?).or_else(failed)?)
    });
    let apply = |cam: &mut Cam, r: ModeRequest| -> Res<Dynamic> {
        let mut m = cam.0.borrow_mut();
        let p = m.plan_for(&r).or_else(failed)?;
        m.apply(&p).or_else(failed)?;
        plan_map(&p)
    };
    engine.register_fn("apply", move |cam: &mut Cam, name: &str| -> Res<Dynamic> {
        apply(cam, request_of_name(name)?)
    });
    engine.register_fn("apply", move |cam: &mut Cam, m: Map| -> Res<Dynamic> {
        apply(cam, request_of_map(m)?)
    });
    engine.register_fn(
        "set_exposure_ms",
        |cam: &mut Cam, ms: f64| -> Res<Dynamic> {
            plan_map(&cam.0.borrow_mut().set_exposure(ms * 1e-3).or_else(failed)?)
        },
    );
    engine.register_fn(
        "set_exposure_ms",
        |cam: &mut Cam, ms: i64| -> Res<Dynamic> {
            plan_map(
                &cam.0
                    .borrow_mut()
                    .set_exposure(ms as f64 * 1e-3)
                    .or_else(failed)?,
            )
        },
    );
    engine.register_fn("set_gain", |cam: &mut Cam, g: f64| -> Res<Dynamic> {
        plan_map(&cam.0.borrow_mut().set_gain(g).or_else(failed)?)
    });
    engine.register_fn("set_gain", |cam: &mut Cam, g: i64| -> Res<Dynamic> {
        plan_map(&cam.0.borrow_mut().set_gain(g as f64).or_else(failed)?)
    });
    engine.register_fn(
        "set_exposure_and_gain",
        |cam: &mut Cam, ms: f64, g: f64| -> Res<Dynamic> {
            plan_map(
                &cam.0
                    .borrow_mut()
                    .set_exposure_and_gain(ms * 1e-3, g)
                    .or_else(failed)?,
            )
        },
    );
    engine.register_fn("counters", |cam: &mut Cam| -> Res<Dynamic> {
        let s = cam.0.borrow_mut().status().or_else(failed)?;
        let mut m = Map::new();
        for (k, v) in s.counters() {
            m.insert(k.into(), Dynamic::from(v as i64));
        }
        Ok(Dynamic::from_map(m))
    });
    engine.register_fn(
        "read_register",
        |cam: &mut Cam, name: &str| -> Res<rhai::Array> {
            let Some(reg) = ccs::by_name(name) else {
                return fail(format!("no CCS register named `{name}`"));
            };
            let values = cam.0.borrow_mut().read_register(*reg).or_else(failed)?;
            Ok(values
                .into_iter()
                .map(|(_, v)| Dynamic::from(i64::from(v)))
                .collect())
        },
    );
    engine.register_fn("identify", |cam: &mut Cam| -> Res<Dynamic> {
        to_dyn(&cam.0.borrow_mut().identify().or_else(failed)?)
    });
    let out_dir = config.out_dir.clone();
    let stores = report.clone();
    let acquire = move |cam: &mut Cam, frames: i64, store: &str, options: Map| -> Res<Dynamic> {
        let p = Path::new(store);
        let path = if p.is_absolute() {
            p.to_path_buf()
        } else {
            out_dir.join(p)
        };
        let (account, missing) = acquire_into(cam, frames, path.clone(), options)?;
        let mut report = stores.borrow_mut();
        report.stores.push(path);
        report.incomplete.extend(missing);
        Ok(account)
    };
    let a2 = acquire.clone();
    engine.register_fn("acquire", move |cam: &mut Cam, frames: i64, store: &str| {
        a2(cam, frames, store, Map::new())
    });
    engine.register_fn("acquire", acquire);
    register_analysis(&mut engine, &config.out_dir);
    let args = config.args.clone();
    engine.register_fn("arg", move |name: &str, default: Dynamic| -> Dynamic {
        match args.get(name) {
            None => default,
            Some(v) => {
                // Keep the default's type where the value allows it.
                if default.is_int() {
                    v.parse::<i64>()
                        .map_or_else(|_| v.clone().into(), Dynamic::from)
                } else if default.is_float() {
                    v.parse::<f64>()
                        .map_or_else(|_| v.clone().into(), Dynamic::from)
                } else {
                    v.clone().into()
                }
            }
        }
    });
    engine.register_fn("sleep_ms", |ms: i64| {
        std::thread::sleep(Duration::from_millis(u64::try_from(ms).unwrap_or(0)));
    });
    let log = report.clone();
    let echo = config.echo;
    let write_log = Rc::new(move |line: String| {
        tracing::info!(target: "mcam::script", "{line}");
        if let Some(echo) = echo {
            echo(&line);
        }
        log.borrow_mut().log.push(line);
    });
    let w = write_log.clone();
    engine.register_fn("log", move |msg: Dynamic| w(msg.to_string()));
    // Exact-type overloads, so that Rhai's base-10 logarithm does not take numbers.
    let w = write_log.clone();
    engine.register_fn("log", move |x: rhai::INT| {
        w(Dynamic::from_int(x).to_string())
    });
    let w = write_log;
    engine.register_fn("log", move |x: rhai::FLOAT| {
        w(Dynamic::from_float(x).to_string())
    });
    let result = engine.run(text);
    drop(engine);
    if let Err(mut e) = result {
        let pos: Position = e.take_position();
        return Err(ScriptError {
            file: file.to_string(),
            line: pos.line().unwrap_or(0),
            column: pos.position().unwrap_or(0),
            message: e.to_string(),
        });
    }
    let r = report.borrow().clone();
    Ok(r)
}
