//! Which burn backend computes: chosen at run time.

use std::fmt;
use std::str::FromStr;

use burn::tensor::Device;
use serde::{Deserialize, Serialize};

/// The backends delaylab can run on. All but flex exist when the crate is
/// built with the matching cargo feature (`ndarray`, `cuda`, `wgpu`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DeviceKind {
    /// burn's flex CPU backend: the default, the faster on CPUs here.
    #[default]
    Flex,
    /// burn's ndarray CPU backend (feature `ndarray`).
    Ndarray,
    /// NVIDIA GPUs (feature `cuda`).
    Cuda,
    /// GPUs through wgpu (feature `wgpu`).
    Wgpu,
}

#[derive(Debug, thiserror::Error)]
pub enum DeviceError {
    #[error("unknown device `{0}`; expected flex, ndarray, cuda or wgpu")]
    Unknown(String),
    #[error("device `{0}` needs delaylab built with `--features {0}`")]
    NotBuilt(&'static str),
}

impl DeviceKind {
    pub fn name(self) -> &'static str {
        match self {
            DeviceKind::Flex => "flex",
            DeviceKind::Ndarray => "ndarray",
            DeviceKind::Cuda => "cuda",
            DeviceKind::Wgpu => "wgpu",
        }
    }

    /// The device, without autodiff (acting, evaluation).
    pub fn device(self) -> Result<Device, DeviceError> {
        match self {
            DeviceKind::Flex => Ok(Device::flex()),
            #[cfg(feature = "ndarray")]
            #[allow(deprecated)]
            DeviceKind::Ndarray => Ok(Device::ndarray()),
            #[cfg(not(feature = "ndarray"))]
            DeviceKind::Ndarray => Err(DeviceError::NotBuilt("ndarray")),
            #[cfg(feature = "cuda")]
            DeviceKind::Cuda => Ok(Device::cuda(0)),
            #[cfg(not(feature = "cuda"))]
            DeviceKind::Cuda => Err(DeviceError::NotBuilt("cuda")),
            #[cfg(feature = "wgpu")]
            DeviceKind::Wgpu => Ok(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice)),
            #[cfg(not(feature = "wgpu"))]
            DeviceKind::Wgpu => Err(DeviceError::NotBuilt("wgpu")),
        }
    }

    /// The device with autodiff (training).
    pub fn training_device(self) -> Result<Device, DeviceError> {
        Ok(self.device()?.autodiff())
    }
}

impl fmt::Display for DeviceKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for DeviceKind {
    type Err = DeviceError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        [
            DeviceKind::Flex,
            DeviceKind::Ndarray,
            DeviceKind::Cuda,
            DeviceKind::Wgpu,
        ]
        .into_iter()
        .find(|d| d.name() == s)
        .ok_or_else(|| DeviceError::Unknown(s.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_devices_exist_and_gpu_ones_say_how_to_get_them() {
        assert!(DeviceKind::Flex.training_device().is_ok());
        assert_eq!(DeviceKind::Ndarray.device().is_ok(), cfg!(feature = "ndarray"));
        assert_eq!("ndarray".parse::<DeviceKind>().unwrap(), DeviceKind::Ndarray);
        assert!(
            "tpu"
                .parse::<DeviceKind>()
                .unwrap_err()
                .to_string()
                .contains("expected flex")
        );
        #[cfg(not(feature = "cuda"))]
        assert!(
            DeviceKind::Cuda
                .device()
                .unwrap_err()
                .to_string()
                .contains("--features cuda")
        );
    }
}
