//! `[ml] precision`: the numeric precision both models run at, `f32`, `f16` or `bf16`, applied
//! after loading and checked at start with a probe forward pass, so that a precision the
//! device or the model cannot run is refused at start with the reason instead of failing on
//! the first frame.
//!
//! What runs where (the models' own code decides; this module does not rewrite them):
//! - **CPU**: `f32` only. The policy computes in f32 on the CPU whatever its config says
//!   (`VcaPolicy`: its reduced-precision paths are CUDA only), and the tracker's forward casts
//!   its inputs to f32, so bf16 or f16 weights fail in the first convolution; both are refused.
//! - **CUDA**: `f16` runs both models under libtorch's CUDA autocast (f16 matrix products and
//!   convolutions, f32 reductions; weights stay f32); `bf16` casts the policy's weights and
//!   inputs to bf16 (its `Precision::Bf16`), and is refused for the tracker (autocast in `tch`
//!   is f16 only and the tracker's forward is f32). Not verified on a GPU in CI: the start probe
//!   is what guards it.

use tch::{Device, Kind, Tensor};

use super::fatal::{first_line, guarded};
use crate::policy::vca::Precision;
use crate::tracker::Tracker;

/// A precision named in `[ml] precision`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ServicePrecision {
    /// fp32 everywhere (the default).
    #[default]
    F32,
    /// fp16 through CUDA autocast (`autocast-f16` is accepted as a synonym).
    F16,
    /// bfloat16.
    Bf16,
}

impl std::str::FromStr for ServicePrecision {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "f32" => Ok(ServicePrecision::F32),
            "f16" | "autocast-f16" => Ok(ServicePrecision::F16),
            "bf16" => Ok(ServicePrecision::Bf16),
            other => Err(format!("unknown precision {other:?} (f32, f16, bf16)")),
        }
    }
}

impl std::fmt::Display for ServicePrecision {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            ServicePrecision::F32 => "f32",
            ServicePrecision::F16 => "f16",
            ServicePrecision::Bf16 => "bf16",
        })
    }
}

/// The policy's precision for `p` on `device`, or why it cannot run there.
pub fn policy_precision(p: ServicePrecision, device: Device) -> Result<Precision, String> {
    match (p, device.is_cuda()) {
        (ServicePrecision::F32, _) => Ok(Precision::F32),
        (ServicePrecision::F16, true) => Ok(Precision::AutocastF16),
        (ServicePrecision::Bf16, true) => Ok(Precision::Bf16),
        (_, false) => Err(format!(
            "precision {p} is not available for the policy on the CPU: VcaPolicy computes in f32 \
             there (its f16 autocast and bf16 paths are CUDA only); use precision = \"f32\" or a \
             cuda device"
        )),
    }
}

/// How the tracker runs at `p`: casts its weights where that is the method and probes one
/// forward pass of the image encoder on a blank frame. `Ok(true)`: run its calls under CUDA
/// autocast.
pub fn apply_tracker_precision(
    tracker: &Tracker,
    var_store: &mut tch::nn::VarStore,
    p: ServicePrecision,
    device: Device,
) -> Result<bool, String> {
    let autocast = match (p, device.is_cuda()) {
        (ServicePrecision::F32, _) => return Ok(false),
        (ServicePrecision::F16, true) => true,
        (ServicePrecision::F16, false) => {
            var_store.half();
            false
        }
        (ServicePrecision::Bf16, _) => {
            var_store.bfloat16();
            false
        }
    };
    let model = tracker.model();
    let s = model.config().image_size;
    let probe = guarded(|| {
        let _g = tch::no_grad_guard();
        tch::autocast(autocast, || {
            let blank = Tensor::zeros([1, 3, s, s], (Kind::Float, device));
            let _ = model.encode_image(&model.normalize(&blank));
        })
    });
    probe.map(|()| autocast).map_err(|e| {
        let first = first_line(&e);
        format!(
            "precision {p} does not run for the tracker on {device:?} (the tracker computes in \
             f32{}): the probe forward pass failed: {first}",
            if device.is_cuda() {
                "; on CUDA use f16 (autocast)"
            } else {
                "; on the CPU use f32"
            }
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_cpu_policy_precisions() {
        assert_eq!("autocast-f16".parse(), Ok(ServicePrecision::F16));
        assert_eq!("bf16".parse(), Ok(ServicePrecision::Bf16));
        assert!("fp8".parse::<ServicePrecision>().is_err());
        assert_eq!(
            policy_precision(ServicePrecision::F32, Device::Cpu),
            Ok(Precision::F32)
        );
        let e = policy_precision(ServicePrecision::Bf16, Device::Cpu).unwrap_err();
        assert!(e.contains("bf16") && e.contains("CPU"), "{e}");
        assert_eq!(
            policy_precision(ServicePrecision::F16, Device::Cuda(0)),
            Ok(Precision::AutocastF16)
        );
    }
}
