//! Instrument addresses: what `--connect` accepts.
//!
//! - `sim` (the in-process instrument; options `cameras=RxC`, `scene=NAME|PATH`,
//!   `pixels=scene|pattern`, `seed=N`, `missing=I`, `frame_buffer_mib=N`, `i2c_jitter_us=N`,
//!   `start_delay_us=CAMERA:US[,...]`, `trigger_delay_ns=CAMERA:NS[,...]`, transient I2C
//!   faults `i2c_nacks=CAMERA:WRITES[,...]` (the sensor refuses its next register writes), faults on the
//!   stream link `link_ber=RATE` (bit errors per bit) and `link_drop=P` (buffers lost), as
//!   `sim?cameras=2x3&pixels=pattern`),
//! - `unix:CONTROL?stream=STREAM` (a `firmware-shim` process; the stream socket defaults to
//!   `CONTROL.stream`),
//! - `serial:DEVICE?stream=unix:PATH&baud=N` (control on a serial line, stream on a socket),
//! - `usb:VID:PID` (hex ids; control on interface 0, endpoints 0x01/0x81; the stream on
//!   interface 1, endpoint 0x82).
//!
//! Every form also takes `cameras=RxC`, the grid behind the link. Paths and values are
//! percent-decoded (`%20` a space, `%23` a `#`; a `+` stays a plus; [`encode_value`] escapes
//! a value); an option given twice, a `//host` part and a `#fragment` are refused. Paths are
//! read as URL paths: `unix:/a/b/../c` is `/a/c`.

use std::path::PathBuf;

// Parsed by the `url` crate (scheme, percent-decoded path and `KEY=VALUE` query): every form
// is a URL without an authority but `sim`, which is read as `sim:`.

/// A parsed instrument address.
#[derive(Debug, Clone, PartialEq)]
pub enum Uri {
    /// The in-process simulated instrument.
    Sim(SimSpec),
    /// A `firmware-shim` (or board) on Unix sockets.
    Unix {
        /// Control socket.
        control: PathBuf,
        /// Stream socket.
        stream: PathBuf,
        /// Camera grid, when given.
        grid: Option<(usize, usize)>,
    },
    /// Control on a serial line, stream on a Unix socket.
    Serial {
        /// Serial device.
        device: String,
        /// Baud rate.
        baud: u32,
        /// Stream socket.
        stream: PathBuf,
        /// Camera grid, when given.
        grid: Option<(usize, usize)>,
    },
    /// A USB board.
    Usb {
        /// Vendor id.
        vid: u16,
        /// Product id.
        pid: u16,
        /// Camera grid, when given.
        grid: Option<(usize, usize)>,
    },
}

/// Options of the simulated instrument.
#[derive(Debug, Clone, PartialEq)]
pub struct SimSpec {
    /// Camera grid.
    pub grid: (usize, usize),
    /// Scene preset or TOML path.
    pub scene: String,
    /// `true`: rendered scene pixels; `false`: the cheap test pattern.
    pub render: bool,
    /// Instrument seed.
    pub seed: u64,
    /// A camera to leave out (fault injection).
    pub missing: Option<usize>,
    /// The simulated FPGA's frame buffer, bytes (`frame_buffer_mib=N`; 0: FIFOs only).
    pub frame_buffer_bytes: u64,
    /// The I2C masters' start jitter (`i2c_jitter_us=N`) and cameras whose bus starts late
    /// (`start_delay_us=CAMERA:US[,...]`), and cameras the trigger edge reaches late
    /// (`trigger_delay_ns=CAMERA:NS[,...]`); fault injection.
    pub buses: firmware_shim::instrument::BusTiming,
    /// Faults on the stream link, seeded by the instrument's seed (`link_ber=RATE`, bit errors
    /// per bit; `link_drop=P`, buffers lost): fault injection.
    pub link_faults: Option<fpga_proto::link::fault::FaultConfig>,
}

impl Default for SimSpec {
    /// 2 x 3 cameras over the calibration target, rendered, seed 1.
    fn default() -> Self {
        Self {
            grid: (2, 3),
            scene: "calibration-target".into(),
            render: true,
            seed: 1,
            missing: None,
            frame_buffer_bytes: firmware_shim::buffering::DEFAULT_FRAME_BUFFER_BYTES,
            buses: Default::default(),
            link_faults: None,
        }
    }
}

/// A malformed address.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "bad instrument address `{uri}`: {why} (forms: sim, unix:PATH, serial:DEVICE?stream=unix:PATH, usb:VID:PID)"
)]
pub struct UriError {
    /// The address.
    pub uri: String,
    /// What is wrong.
    pub why: String,
}

/// What [`encode_value`] escapes: controls and the characters that would end or split a
/// value (`#`, `&`, `?`), the escape itself (`%`) and space.
const VALUE: &percent_encoding::AsciiSet = &percent_encoding::CONTROLS
    .add(b' ')
    .add(b'#')
    .add(b'%')
    .add(b'&')
    .add(b'?');

/// `value` (a scene file's path, say) escaped to be an option value in an address, so that
/// [`Uri::parse`] gives it back unchanged.
pub fn encode_value(value: &str) -> String {
    percent_encoding::utf8_percent_encode(value, VALUE).to_string()
}

impl Uri {
    /// Parse an address.
    pub fn parse(s: &str) -> Result<Self, UriError> {
        let err = |why: String| UriError {
            uri: s.to_string(),
            why,
        };
        // `sim` and `sim?...` are the one form without a colon: as `sim:` they are URLs too.
        let normalized = match s.strip_prefix("sim") {
            Some(rest) if rest.is_empty() || rest.starts_with('?') => format!("sim:{rest}"),
            _ => s.to_string(),
        };
        let url = url::Url::parse(&normalized).map_err(|e| match e {
            url::ParseError::RelativeUrlWithoutBase => err("no scheme".into()),
            e => err(e.to_string()),
        })?;
        if url.fragment().is_some() {
            return Err(err("an address has no #fragment".into()));
        }
        if url.host_str().is_some_and(|h| !h.is_empty()) {
            return Err(err(format!(
                "no host part (`//{}`): write {}:PATH",
                url.host_str().unwrap_or_default(),
                url.scheme()
            )));
        }
        // Percent-decoded, but `+` stays a plus (a file name may hold one): these are paths
        // and numbers, not HTML form fields.
        let decode = |what: &str, text: &str| {
            percent_encoding::percent_decode_str(text)
                .decode_utf8()
                .map(|t| t.into_owned())
                .map_err(|_| err(format!("{what} is not UTF-8 once percent-decoded")))
        };
        let path = decode("the path", url.path())?;
        let mut opts: Vec<(String, String)> = Vec::new();
        for kv in url
            .query()
            .unwrap_or("")
            .split('&')
            .filter(|p| !p.is_empty())
        {
            let Some((k, v)) = kv.split_once('=') else {
                return Err(err(format!("option `{kv}` is not KEY=VALUE")));
            };
            let (k, v) = (
                decode("an option's name", k)?,
                decode("an option's value", v)?,
            );
            if opts.iter().any(|(seen, _)| *seen == k) {
                return Err(err(format!("option `{k}` is given twice")));
            }
            opts.push((k, v));
        }
        let mut take = |key: &str| -> Option<String> {
            let i = opts.iter().position(|(k, _)| k == key)?;
            Some(opts.remove(i).1)
        };
        let grid = match take("cameras") {
            Some(g) => {
                let (r, c) =
                    datasheet::grid::parse(&g).map_err(|e| err(format!("cameras={g}: {e}")))?;
                if !datasheet::grid::fits((r, c)) {
                    return Err(err(format!("a {r}x{c} grid does not fit the 9x6 MCAM")));
                }
                Some((r, c))
            }
            None => None,
        };
        let uri = match url.scheme() {
            "sim" => {
                if !path.is_empty() {
                    return Err(err(format!("sim takes no path, got `{path}`")));
                }
                let mut spec = SimSpec::default();
                if let Some(g) = grid {
                    spec.grid = g;
                }
                if let Some(scene) = take("scene") {
                    spec.scene = scene;
                }
                match take("pixels").as_deref() {
                    None | Some("scene") => {}
                    Some("pattern") => spec.render = false,
                    Some(p) => {
                        return Err(err(format!("pixels must be scene or pattern, got `{p}`")));
                    }
                }
                if let Some(seed) = take("seed") {
                    spec.seed = seed
                        .parse()
                        .map_err(|_| err(format!("seed `{seed}` is not a whole number")))?;
                }
                if let Some(m) = take("frame_buffer_mib") {
                    let mib: u64 = m.parse().ok().filter(|v| *v <= 1 << 20).ok_or_else(|| {
                        err(format!("frame_buffer_mib `{m}` is not 0 to 1048576"))
                    })?;
                    spec.frame_buffer_bytes = mib << 20;
                }
                if let Some(d) = take("start_delay_us") {
                    spec.buses.start_delays =
                        firmware_shim::instrument::BusTiming::parse_delays(&d).map_err(err)?;
                }
                if let Some(d) = take("trigger_delay_ns") {
                    spec.buses.trigger_delays =
                        firmware_shim::instrument::BusTiming::parse_trigger_delays(&d)
                            .map_err(err)?;
                }
                if let Some(n) = take("i2c_nacks") {
                    spec.buses.nacks =
                        firmware_shim::instrument::BusTiming::parse_nacks(&n).map_err(err)?;
                }
                if let Some(j) = take("i2c_jitter_us") {
                    spec.buses.start_jitter =
                        firmware_shim::instrument::BusTiming::parse_start_jitter(&j)
                            .map_err(|m| err(format!("i2c_jitter_us {m}")))?;
                }
                let rate = |key: &str, v: &str| -> Result<f64, UriError> {
                    v.parse::<f64>()
                        .ok()
                        .filter(|r| (0.0..=1.0).contains(r))
                        .ok_or_else(|| err(format!("{key} `{v}` is not a probability from 0 to 1")))
                };
                let ber = take("link_ber").map(|v| rate("link_ber", &v)).transpose()?;
                let drop = take("link_drop")
                    .map(|v| rate("link_drop", &v))
                    .transpose()?;
                if ber.is_some() || drop.is_some() {
                    spec.link_faults = Some(fpga_proto::link::fault::FaultConfig {
                        bit_error_rate: ber.unwrap_or(0.0),
                        drop: drop.unwrap_or(0.0),
                        ..fpga_proto::link::fault::FaultConfig::seeded(spec.seed)
                    });
                }
                if let Some(m) = take("missing") {
                    spec.missing = Some(
                        m.parse()
                            .map_err(|_| err(format!("missing `{m}` is not a camera index")))?,
                    );
                }
                Uri::Sim(spec)
            }
            "unix" => {
                if path.is_empty() {
                    return Err(err("no socket path".into()));
                }
                let stream = match take("stream") {
                    Some(p) => PathBuf::from(p.strip_prefix("unix:").unwrap_or(&p)),
                    None => PathBuf::from(format!("{path}.stream")),
                };
                Uri::Unix {
                    control: PathBuf::from(&path),
                    stream,
                    grid,
                }
            }
            "serial" => {
                let device = path;
                if device.is_empty() {
                    return Err(err("no serial device".into()));
                }
                let stream = take("stream")
                    .ok_or_else(|| err("a serial control link needs stream=unix:PATH".into()))?;
                let stream = PathBuf::from(stream.strip_prefix("unix:").unwrap_or(&stream));
                let baud = match take("baud") {
                    Some(b) => b
                        .parse()
                        .map_err(|_| err(format!("baud `{b}` is not a whole number")))?,
                    None => 115_200,
                };
                Uri::Serial {
                    device,
                    baud,
                    stream,
                    grid,
                }
            }
            "usb" => {
                let (v, p) = path
                    .split_once(':')
                    .ok_or_else(|| err("usb needs VID:PID".into()))?;
                let hex = |t: &str| {
                    u16::from_str_radix(t.trim_start_matches("0x"), 16)
                        .map_err(|_| err(format!("`{t}` is not a 16-bit hex id")))
                };
                Uri::Usb {
                    vid: hex(v)?,
                    pid: hex(p)?,
                    grid,
                }
            }
            other => return Err(err(format!("unknown scheme `{other}`"))),
        };
        if let Some((k, _)) = opts.first() {
            return Err(err(format!("unknown option `{k}`")));
        }
        Ok(uri)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A scene path with the characters an address gives meaning to comes back unchanged.
    #[test]
    fn encoded_values_come_back() {
        for scene in ["scenes/#2 a&b?.toml", "a%20b+c.toml", "/tmp/x=y.toml"] {
            let uri = format!("sim?scene={}&seed=3", encode_value(scene));
            let Uri::Sim(s) = Uri::parse(&uri).unwrap() else {
                panic!()
            };
            assert_eq!((s.scene.as_str(), s.seed), (scene, 3), "{uri}");
        }
    }

    #[test]
    fn forms() {
        assert_eq!(Uri::parse("sim").unwrap(), Uri::Sim(SimSpec::default()));
        let Uri::Sim(s) = Uri::parse("sim?cameras=3x2&pixels=pattern&seed=7").unwrap() else {
            panic!()
        };
        assert_eq!((s.grid, s.render, s.seed), ((3, 2), false, 7));
        assert_eq!(
            Uri::parse("unix:/tmp/c").unwrap(),
            Uri::Unix {
                control: "/tmp/c".into(),
                stream: "/tmp/c.stream".into(),
                grid: None
            }
        );
        // Percent-encoded paths and values are decoded.
        assert_eq!(
            Uri::parse("unix:/tmp/my%20dir/c?stream=unix:/tmp/s%26t+u").unwrap(),
            Uri::Unix {
                control: "/tmp/my dir/c".into(),
                stream: "/tmp/s&t+u".into(),
                grid: None
            }
        );
        assert!(matches!(
            Uri::parse("serial:/dev/ttyUSB0?stream=unix:/tmp/s&baud=9600&cameras=1x3").unwrap(),
            Uri::Serial {
                baud: 9600,
                grid: Some((1, 3)),
                ..
            }
        ));
        assert!(matches!(
            Uri::parse("usb:1d50:6018").unwrap(),
            Uri::Usb {
                vid: 0x1d50,
                pid: 0x6018,
                ..
            }
        ));
        for bad in [
            "tcp:1",
            "sim?pixels=x",
            "sim?colour=1",
            "unix:",
            "serial:/dev/ttyS0",
            "usb:zz:1",
            "sim?cameras=10x1",
            "sim?seed=1&seed=2",
            "sim?seed",
            "sim/x",
            "unix://host/tmp/c",
            "unix:/tmp/c#x",
            "no-scheme",
        ] {
            let e = Uri::parse(bad).unwrap_err();
            assert!(e.to_string().contains(bad), "{e}");
        }
    }
}
