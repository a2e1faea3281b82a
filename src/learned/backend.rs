//! Which burn device runs the network. burn 0.22 dispatches on the `Device` at run time, so the
//! model, trainer and sweep cost are written once; this file only maps a name to a device.
//! Flex (pure-Rust CPU) is the default; `wgpu` and the deprecated `ndarray` exist behind the
//! cargo features of the same names.

use crate::error::{Error, Result};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum BackendKind {
    /// burn-flex, pure-Rust CPU (always built).
    #[default]
    Flex,
    /// burn-wgpu on the default GPU adapter (cargo feature `wgpu`).
    Wgpu,
    /// Deprecated burn-ndarray CPU backend, for comparisons (cargo feature `ndarray`).
    Ndarray,
}

impl std::fmt::Display for BackendKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            BackendKind::Flex => "flex",
            BackendKind::Wgpu => "wgpu",
            BackendKind::Ndarray => "ndarray",
        })
    }
}

impl BackendKind {
    /// The inference device (no autodiff). Errors when the backend was not compiled in.
    pub fn device(self) -> Result<Device> {
        match self {
            BackendKind::Flex => Ok(Device::flex()),
            #[cfg(feature = "wgpu")]
            BackendKind::Wgpu => Ok(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice)),
            #[cfg(feature = "ndarray")]
            #[allow(deprecated)]
            BackendKind::Ndarray => Ok(Device::ndarray()),
            #[allow(unreachable_patterns)]
            other => Err(Error::config(format!(
                "backend '{other}' is not compiled into this build; rebuild with `--features {other}`"
            ))),
        }
    }

    /// The training device: the same backend with autodiff.
    pub fn training_device(self) -> Result<Device> {
        Ok(self.device()?.autodiff())
    }
}

/// Reads a float tensor back to the host.
pub fn to_vec<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>> {
    t.into_data()
        .try_into_vec::<f32>()
        .map_err(|e| Error::config(format!("reading a tensor back failed: {e:?}")))
}
