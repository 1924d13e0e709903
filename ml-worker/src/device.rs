//! Which device the models run on: `auto` (the first CUDA GPU if libtorch sees one, else the
//! CPU), `cpu`, `cuda` or `cuda:N`, as the robot config's worker section and `--device` name it.

use std::fmt;
use std::str::FromStr;

use tch::Device;

/// A device as the user asks for it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DeviceRequest {
    /// The first CUDA device if there is one, else the CPU.
    #[default]
    Auto,
    /// The CPU.
    Cpu,
    /// CUDA device `N`.
    Cuda(usize),
}

/// A device that cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DeviceError {
    /// Not one of `auto`, `cpu`, `cuda`, `cuda:N`.
    #[error("device {0:?} is not one of auto, cpu, cuda, cuda:N")]
    Unknown(String),
    /// CUDA device `index` does not exist (`count` are visible to libtorch).
    #[error(
        "cuda:{index} requested but libtorch sees {count} CUDA device(s){hint}",
        hint = if *.count == 0 { " (no GPU, or the driver is missing; use --device cpu)" } else { "" }
    )]
    NoSuchCuda {
        /// Requested index.
        index: usize,
        /// Devices visible.
        count: usize,
    },
}

impl FromStr for DeviceRequest {
    type Err = DeviceError;

    fn from_str(s: &str) -> Result<Self, DeviceError> {
        match s.trim() {
            "auto" => Ok(DeviceRequest::Auto),
            "cpu" => Ok(DeviceRequest::Cpu),
            "cuda" => Ok(DeviceRequest::Cuda(0)),
            other => other
                .strip_prefix("cuda:")
                .and_then(|n| n.parse().ok())
                .map(DeviceRequest::Cuda)
                .ok_or_else(|| DeviceError::Unknown(s.to_owned())),
        }
    }
}

impl fmt::Display for DeviceRequest {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DeviceRequest::Auto => f.write_str("auto"),
            DeviceRequest::Cpu => f.write_str("cpu"),
            DeviceRequest::Cuda(n) => write!(f, "cuda:{n}"),
        }
    }
}

/// Number of CUDA devices libtorch can use.
pub fn cuda_device_count() -> usize {
    if tch::Cuda::is_available() {
        usize::try_from(tch::Cuda::device_count()).unwrap_or(0)
    } else {
        0
    }
}

impl DeviceRequest {
    /// The libtorch device this request names on this machine.
    pub fn resolve(self) -> Result<Device, DeviceError> {
        let count = cuda_device_count();
        match self {
            DeviceRequest::Cpu => Ok(Device::Cpu),
            DeviceRequest::Auto if count > 0 => Ok(Device::Cuda(0)),
            DeviceRequest::Auto => Ok(Device::Cpu),
            DeviceRequest::Cuda(index) if index < count => Ok(Device::Cuda(index)),
            DeviceRequest::Cuda(index) => Err(DeviceError::NoSuchCuda { index, count }),
        }
    }
}

/// How the worker reports a device (`WorkerHealth.device`): `cpu (2 threads)` or `cuda:0`.
pub fn describe(device: Device) -> String {
    match device {
        Device::Cpu => format!("cpu ({} threads)", tch::get_num_threads()),
        Device::Cuda(n) => format!("cuda:{n}"),
        other => format!("{other:?}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Kind, Tensor};

    #[test]
    fn parses_what_users_write() {
        assert_eq!("auto".parse(), Ok(DeviceRequest::Auto));
        assert_eq!("cpu".parse(), Ok(DeviceRequest::Cpu));
        assert_eq!("cuda".parse(), Ok(DeviceRequest::Cuda(0)));
        assert_eq!(" cuda:3".parse(), Ok(DeviceRequest::Cuda(3)));
        for bad in ["gpu", "cuda:", "cuda:x", "CPU", ""] {
            assert!(bad.parse::<DeviceRequest>().is_err(), "{bad:?}");
        }
        assert_eq!(DeviceRequest::Cuda(2).to_string(), "cuda:2");
    }

    #[test]
    fn a_missing_gpu_is_a_clear_error() {
        let count = cuda_device_count();
        let e = DeviceRequest::Cuda(count).resolve().unwrap_err();
        assert_eq!(
            e,
            DeviceError::NoSuchCuda {
                index: count,
                count
            }
        );
        assert!(e.to_string().contains(&format!("cuda:{count}")));
        let auto = DeviceRequest::Auto.resolve().unwrap();
        assert_eq!(auto.is_cuda(), count > 0);
    }

    #[test]
    fn libtorch_computes_on_the_resolved_device() {
        let device = DeviceRequest::Auto.resolve().unwrap();
        let a = Tensor::from_slice(&[1.0f32, 2.0, 3.0, 4.0])
            .view([2, 2])
            .to_device(device);
        let b = Tensor::from_slice(&[5.0f32, 6.0, 7.0, 8.0])
            .view([2, 2])
            .to_device(device);
        let c = a.matmul(&b).to_device(Device::Cpu);
        let got: Vec<f32> = Vec::try_from(c.flatten(0, -1)).unwrap();
        assert_eq!(got, [19.0, 22.0, 43.0, 50.0]);
        assert_eq!(c.kind(), Kind::Float);
        assert!(describe(device).starts_with(if device.is_cuda() { "cuda:" } else { "cpu (" }));
    }
}
