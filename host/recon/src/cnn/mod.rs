//! The CNN height method (the paper's Sec. 2.4 and Supplementary S4): a fully convolutional
//! encoder-decoder maps each camera's image, stacked with what its row neighbours see (by
//! default a plane-sweep cost volume against them, [`net::Input::Sweep`]; the paper's input,
//! their images resampled into it as if the sample were flat, is [`net::Input::Rgb`]), to a
//! height per pixel; it is trained on random patches with the
//! registration of overlapping views as the only supervision, then applied non-iteratively to
//! every camera of every frame; the per-camera heights are backprojected (through themselves)
//! into the composite, each weighted by its parallax (see [`loss::confidence`]).
//!
//! - [`net`]: the network.
//! - [`views`]: the CPU-side preparation of inputs and geometry.
//! - [`loss`]: the backproject/reproject loss in burn tensors.
//! - [`train`]: patch sampling and the Adam loop.
//! - [`clip`]: gradient clipping by the global norm.
//!
//! Backends: burn's `flex` CPU backend always; `wgpu` when the `wgpu` feature is on and a GPU
//! is there ([`device`] picks).

pub mod clip;
pub mod loss;
pub mod net;
pub mod train;
pub mod views;

use std::path::Path;

use burn::module::Module;
use burn::prelude::*;
use burn::store::{BurnpackStore, ModuleSnapshot};
use rayon::prelude::*;

use crate::camera::Camera;
use crate::canvas::{Accumulator, Canvas};
use crate::direct::HeightMap;
use crate::image::Gray;
use net::{Net, NetConfig};
use views::{FrameViews, Registration};

/// What can go wrong training, loading or applying a network.
#[derive(Debug, thiserror::Error)]
pub enum CnnError {
    /// A setting that cannot work, named.
    #[error("{0}")]
    Config(String),
    /// A model file that cannot be written or read.
    #[error("model file {}", path.display())]
    File {
        /// The file.
        path: std::path::PathBuf,
        /// What went wrong.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

/// A trained network and its shape.
#[derive(Debug, Clone)]
pub struct Model {
    /// The network (inference mode).
    pub net: Net,
    /// Its shape.
    pub config: NetConfig,
}

/// The compute device a network runs on, as every report names it.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct DeviceInfo {
    /// burn's backend: `flex` (the CPU) or `wgpu`.
    pub backend: String,
    /// The adapter: `cpu` for `flex`; for `wgpu` the name the driver gives (the GPU's, or a
    /// software renderer's such as llvmpipe).
    pub adapter: String,
    /// What kind of device: `cpu` for `flex`; for `wgpu`, wgpu's device type (`DiscreteGpu`,
    /// `IntegratedGpu`, `VirtualGpu`, `Other`, or `Cpu` for a software renderer).
    pub kind: String,
    /// The graphics API (`Vulkan`, `Metal`, `Dx12`, `Gl`) and driver, for `wgpu`.
    pub driver: String,
}

impl DeviceInfo {
    /// The CPU backend.
    pub fn cpu() -> Self {
        Self {
            backend: "flex".into(),
            adapter: "cpu".into(),
            kind: "cpu".into(),
            driver: String::new(),
        }
    }
}

/// Where to run a network.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DeviceRequest {
    /// On the GPU (a build with the `wgpu` feature); otherwise on the CPU (`flex`).
    pub gpu: bool,
    /// Accept a software adapter (a renderer on the CPU, such as llvmpipe) where no GPU is:
    /// refused otherwise, since it runs the network far slower than the CPU backend.
    pub allow_software: bool,
}

/// The compute device: `flex` (the CPU) unless `gpu` is asked for and a wgpu device is
/// compiled in (a software adapter refused).
pub fn device(gpu: bool) -> Result<Device, CnnError> {
    open_device(DeviceRequest {
        gpu,
        allow_software: false,
    })
    .map(|(d, _)| d)
}

/// The device `request` asks for, and what it is.
pub fn open_device(request: DeviceRequest) -> Result<(Device, DeviceInfo), CnnError> {
    if request.gpu {
        #[cfg(feature = "wgpu")]
        {
            return gpu_device(request.allow_software);
        }
        #[cfg(not(feature = "wgpu"))]
        return Err(CnnError::Config(
            "this build has no GPU backend: rebuild with `--features wgpu`".into(),
        ));
    }
    Ok((Device::flex(), DeviceInfo::cpu()))
}

/// What a panic said.
#[cfg(feature = "wgpu")]
fn panic_text(panic: &(dyn std::any::Any + Send)) -> String {
    panic
        .downcast_ref::<String>()
        .cloned()
        .or_else(|| panic.downcast_ref::<&str>().map(|s| (*s).to_string()))
        .unwrap_or_else(|| "unknown reason".into())
}

/// burn's wgpu device on the adapter wgpu picks for the default device, and what that
/// adapter is (name, type, API and driver), set up once per process (wgpu's runtime is
/// registered once), or why there is none.
#[cfg(feature = "wgpu")]
fn wgpu_adapter() -> Result<(Device, DeviceInfo), String> {
    static ADAPTER: std::sync::OnceLock<Result<(Device, DeviceInfo), String>> =
        std::sync::OnceLock::new();
    ADAPTER
        .get_or_init(|| {
            let hook = std::panic::take_hook();
            std::panic::set_hook(Box::new(|_| {}));
            let setup = std::panic::catch_unwind(|| Device::wgpu_options().init_with_setup());
            std::panic::set_hook(hook);
            let (device, setup) = match setup {
                Ok(Ok(pair)) => pair,
                Ok(Err(e)) => return Err(e.to_string()),
                Err(panic) => return Err(panic_text(panic.as_ref())),
            };
            let info = setup.adapter.get_info();
            let about = DeviceInfo {
                backend: "wgpu".into(),
                adapter: info.name.clone(),
                kind: format!("{:?}", info.device_type),
                driver: format!("{:?} {} {}", info.backend, info.driver, info.driver_info)
                    .trim()
                    .to_string(),
            };
            Ok((device, about))
        })
        .clone()
}

/// burn's wgpu device on the adapter [`wgpu_adapter`] found, refused where that is a software
/// renderer (unless `allow_software`), then probed with one small computation: wgpu panics
/// where no adapter works (no GPU, no driver), and that becomes an error naming the cause
/// instead of a crash.
#[cfg(feature = "wgpu")]
fn gpu_device(allow_software: bool) -> Result<(Device, DeviceInfo), CnnError> {
    let (device, info) =
        wgpu_adapter().map_err(|why| CnnError::Config(format!("no usable GPU (wgpu): {why}")))?;
    if info.kind == "Cpu" && !allow_software {
        return Err(CnnError::Config(format!(
            "the only adapter wgpu found is {} ({}), a software renderer on the CPU: it runs \
             the network far slower than the CPU backend; leave out --gpu, or pass \
             --gpu-allow-software to use it anyway",
            info.adapter, info.driver
        )));
    }
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let probe = std::panic::catch_unwind(|| {
        let x = Tensor::<1>::from_data(TensorData::new(vec![1f32, 2.0], [2]), &device);
        x.sum().into_scalar::<f32>()
    });
    std::panic::set_hook(hook);
    match probe {
        Ok(sum) if (sum - 3.0).abs() < 1e-6 => Ok((device, info)),
        Ok(sum) => Err(CnnError::Config(format!(
            "the GPU ({}) computed 1 + 2 = {sum}: its wgpu backend is not usable",
            info.adapter
        ))),
        Err(panic) => Err(CnnError::Config(format!(
            "no usable GPU (wgpu, {}): {}",
            info.adapter,
            panic_text(panic.as_ref())
        ))),
    }
}

const CONFIG_KEY: &str = "mcam-net-config";

impl Model {
    /// Save to `path` (burnpack, the network's shape in its metadata).
    pub fn save(&self, path: &Path) -> Result<(), CnnError> {
        let err = |e: Box<dyn std::error::Error + Send + Sync>| CnnError::File {
            path: path.to_path_buf(),
            source: e,
        };
        let config = serde_json::to_string(&self.config).map_err(|e| err(e.into()))?;
        let mut store = BurnpackStore::from_file(path)
            .auto_extension(false)
            .overwrite(true)
            .metadata(CONFIG_KEY, config);
        self.net.save_into(&mut store).map_err(|e| err(e.into()))
    }

    /// Load from `path` onto `device`.
    pub fn load(path: &Path, device: &Device) -> Result<Self, CnnError> {
        let err = |e: Box<dyn std::error::Error + Send + Sync>| CnnError::File {
            path: path.to_path_buf(),
            source: e,
        };
        let reader = burn::store::burn_pack::Reader::from_file(path).map_err(|e| err(e.into()))?;
        let text = reader
            .metadata()
            .get(CONFIG_KEY)
            .ok_or_else(|| err("not an mcam height network (no network shape)".into()))?;
        let config: NetConfig = serde_json::from_str(text)
            .map_err(|e| err(format!("its network shape is not readable: {e}").into()))?;
        config
            .validate()
            .map_err(|e| err(format!("its network shape is impossible: {e}").into()))?;
        let mut net = Net::new(&config, device);
        let mut store = BurnpackStore::from_file(path).auto_extension(false);
        let applied = net.load_from(&mut store).map_err(|e| err(e.into()))?;
        if !applied.errors.is_empty() || !applied.missing.is_empty() {
            return Err(err(format!(
                "does not match its network shape ({} missing, {} errors)",
                applied.missing.len(),
                applied.errors.len()
            )
            .into()));
        }
        Ok(Self {
            net: net.valid(),
            config,
        })
    }

    /// Heights (mm) of every pixel of view `k` of `frame` (row-major), and the crop they
    /// came from (its geometry on `canvas`).
    pub fn view_heights(
        &self,
        frame: &FrameViews,
        k: usize,
        canvas: &Canvas,
        device: &Device,
    ) -> (Gray, views::Crop) {
        let v = &frame.views[k];
        let (w, h) = (v.width(), v.height());
        let (pw, ph) = self.config.padded(w, h);
        let crop = frame.crop(k, (0, 0), (w, h), canvas);
        let channels = self.config.input.channels();
        let mut input = vec![0f32; channels * pw * ph];
        for ch in 0..channels {
            for y in 0..h {
                let src = &crop.input[ch * w * h + y * w..ch * w * h + (y + 1) * w];
                input[ch * pw * ph + y * pw..ch * pw * ph + y * pw + w].copy_from_slice(src);
            }
        }
        let values = self.net.infer(input, (ph, pw), device);
        let mut g = Gray::new(w, h);
        if values.len() == pw * ph {
            for y in 0..h {
                g.data[y * w..(y + 1) * w].copy_from_slice(&values[y * pw..y * pw + w]);
            }
        }
        (g, crop)
    }

    /// The height map of one frame on `canvas`: every camera's heights backprojected through
    /// themselves (Eq. 2: `flat + h * shift`) and averaged where views overlap, weighted by
    /// [`loss::confidence`]. The map's confidence is the views' agreement there:
    /// `1 / (1 + (s / 50 um)^2)` with `s` their weighted standard deviation. Points fewer than
    /// two cameras see get no height (NaN).
    pub fn infer(
        &self,
        rgb: &[Option<[Gray; 3]>],
        cameras: &[Camera],
        canvas: &Canvas,
        device: &Device,
    ) -> HeightMap {
        let frame = FrameViews::new(rgb, cameras, Registration::HighPass, 0, self.config.input);
        let mut acc = Accumulator::new(*canvas);
        let mut squares = Accumulator::new(*canvas);
        // Views a few at a time, as many as there are threads (each one's cost volume and
        // input are tens of megabytes at 4x, four times that at 1x), splatted in order.
        let all: Vec<usize> = (0..frame.views.len()).collect();
        let at_once = rayon::current_num_threads().max(1);
        for chunk in all.chunks(at_once) {
            let done: Vec<(Gray, views::Crop)> = chunk
                .par_iter()
                .map(|&k| self.view_heights(&frame, k, canvas, device))
                .collect();
            for (hk, crop) in done {
                splat_view(&mut acc, &mut squares, &hk, &crop);
            }
        }
        let (height, _) = acc.finish();
        let (mean_square, _) = squares.finish();
        let mut confidence = canvas.image();
        for (c, (m, m2)) in confidence
            .data
            .iter_mut()
            .zip(height.data.iter().zip(&mean_square.data))
        {
            let var = (m2 - m * m).max(0.0);
            *c = 1.0 / (1.0 + var / (0.05 * 0.05));
        }
        let mut views = vec![0u8; canvas.width * canvas.height];
        for j in 0..canvas.height {
            for i in 0..canvas.width {
                let (x, y) = canvas.center(i, j);
                views[j * canvas.width + i] = frame.seeing(x, y).len().min(255) as u8;
            }
        }
        let mut height = height;
        for (k, v) in views.iter().enumerate() {
            if *v < 2 {
                height.data[k] = f32::NAN;
                confidence.data[k] = 0.0;
            }
        }
        HeightMap {
            canvas: *canvas,
            height,
            views,
            cost: canvas.image(),
            confidence,
        }
    }
}

/// Splat view heights `hk` (row-major over `crop`) through themselves onto the canvas
/// (Eq. 2: `flat + h * shift`), weighted by [`loss::confidence`]: the heights into `acc`,
/// their squares into `squares`.
fn splat_view(acc: &mut Accumulator, squares: &mut Accumulator, hk: &Gray, crop: &views::Crop) {
    for (p, &h) in hk.data.iter().enumerate() {
        let (sx, sy) = (crop.shift_x[p], crop.shift_y[p]);
        let cx = f64::from(crop.flat_x[p] + sx * h);
        let cy = f64::from(crop.flat_y[p] + sy * h);
        let w = loss::confidence(sx, sy);
        acc.splat_weighted(cx, cy, h, w);
        squares.splat_weighted(cx, cy, h * h, w);
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn the_device_says_what_it_is() {
        let (_, info) = open_device(DeviceRequest::default()).unwrap();
        assert_eq!(info, DeviceInfo::cpu());
        assert_eq!((info.backend.as_str(), info.kind.as_str()), ("flex", "cpu"));
        // Without the wgpu backend compiled in, asking for the GPU says how to get it.
        #[cfg(not(feature = "wgpu"))]
        {
            let e = open_device(DeviceRequest {
                gpu: true,
                allow_software: true,
            })
            .unwrap_err();
            assert!(
                e.to_string().contains("rebuild with `--features wgpu`"),
                "{e}"
            );
        }
    }

    #[test]
    fn a_model_file_with_an_impossible_shape_is_refused_before_it_is_built() {
        // Issue 19: the shape in a model file's metadata sizes the network built from it; a
        // depth of 60 overflowed the padding's shift, a width of 10^9 exhausted memory.
        let device = device(false).unwrap();
        let small = NetConfig {
            depth: 1,
            width: 2,
            ..NetConfig::default()
        };
        let mut model = Model {
            net: Net::new(&small, &device).valid(),
            config: small,
        };
        let dir = tempfile::tempdir().unwrap();
        let cases = [
            ("depth 60", NetConfig { depth: 60, ..small }),
            (
                "width 1000000000",
                NetConfig {
                    width: 1_000_000_000,
                    ..small
                },
            ),
            (
                "height scale -1 mm",
                NetConfig {
                    height_scale_mm: -1.0,
                    ..small
                },
            ),
        ];
        for (i, (needle, bad)) in cases.into_iter().enumerate() {
            model.config = bad;
            let path = dir.path().join(format!("{i}.bpk"));
            model.save(&path).unwrap();
            let err = Model::load(&path, &device).unwrap_err();
            let why = std::error::Error::source(&err).map(ToString::to_string);
            let e = format!("{err}: {}", why.unwrap_or_default());
            assert!(e.contains("impossible") && e.contains(needle), "{e}");
        }
        model.config = small;
        let path = dir.path().join("ok.bpk");
        model.save(&path).unwrap();
        assert_eq!(Model::load(&path, &device).unwrap().config, model.config);
    }
}
