//! The closed choices of `mcam reconstruct`, `bench` and `demo`, as clap value enums: clap lists
//! them in `--help` and refuses anything else naming the possible values (on the command line
//! and in the Python package's keyword options alike). Each maps onto the library's type.

use clap::ValueEnum;
use recon::cnn::net::{Input, Norm};
use recon::cnn::train::Light;
use recon::cnn::views::Registration;

/// The height method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MethodArg {
    /// The height network (trained on the run, or `--model`), then every frame inferred.
    Cnn,
    /// The per-frame height search.
    Direct,
}

/// How the sample was lit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum LightArg {
    /// From above: gauge blocks, insects.
    Reflection,
    /// From below through a diffuser: zebrafish.
    Transmission,
}

impl From<LightArg> for Light {
    fn from(l: LightArg) -> Self {
        match l {
            LightArg::Reflection => Light::Reflection,
            LightArg::Transmission => Light::Transmission,
        }
    }
}

/// Where the network normalizes over the batch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum NormArg {
    /// The encoder blocks only.
    Encoder,
    /// Every block (the reference's layout).
    Batch,
    /// Nowhere.
    None,
}

impl From<NormArg> for Norm {
    fn from(n: NormArg) -> Self {
        match n {
            NormArg::Encoder => Norm::Encoder,
            NormArg::Batch => Norm::Batch,
            NormArg::None => Norm::None,
        }
    }
}

/// What the network sees of each camera.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum InputArg {
    /// Its RGB and a plane-sweep cost volume.
    Sweep,
    /// Its RGB and its neighbours' (the paper's).
    Rgb,
    /// Each colour plane's normalized high-pass.
    HighPass,
}

impl From<InputArg> for Input {
    fn from(i: InputArg) -> Self {
        match i {
            InputArg::Sweep => Input::Sweep,
            InputArg::Rgb => Input::Rgb,
            InputArg::HighPass => Input::HighPass,
        }
    }
}

/// What the registration compares.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RegistrationArg {
    /// The grey level's normalized high-pass.
    HighPass,
    /// RGB with the cameras' gains divided out.
    Intensity,
}

impl From<RegistrationArg> for Registration {
    fn from(r: RegistrationArg) -> Self {
        match r {
            RegistrationArg::HighPass => Registration::HighPass,
            RegistrationArg::Intensity => Registration::Intensity,
        }
    }
}

/// The height previews' colormap (`--cmap`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum CmapArg {
    /// Turbo (the paper's height maps).
    Turbo,
    /// Viridis.
    Viridis,
}

impl From<CmapArg> for crate::reconstruction::figure::Colormap {
    fn from(c: CmapArg) -> Self {
        match c {
            CmapArg::Turbo => Self::Turbo,
            CmapArg::Viridis => Self::Viridis,
        }
    }
}

/// The output's layout (`--format`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FormatArg {
    /// OME-Zarr 0.5 images (`mcam-recon/2`).
    Ome,
    /// Every array at the root (`mcam-recon/1`).
    Plain,
}

impl From<FormatArg> for crate::reconstruction::ome::Layout {
    fn from(f: FormatArg) -> Self {
        match f {
            FormatArg::Ome => Self::Ome,
            FormatArg::Plain => Self::Plain,
        }
    }
}
