//! Strict loading of a PyTorch state dict (`load_state_dict(strict=True)`) into a tch
//! [`nn::VarStore`], shared by the policy (LeRobot ACT, VCA) and the tracker checkpoints.

use std::collections::{BTreeSet, HashMap};

use tch::{TchError, Tensor, nn};

/// A state dict that does not fit the network.
#[derive(Debug, thiserror::Error)]
pub enum StateDictError {
    /// Keys the network has and the file lacks, or the file has and the network lacks.
    #[error(
        "state dict does not match the network: missing keys {missing:?}, unexpected keys {unexpected:?}"
    )]
    Keys {
        /// In the network, not in the file (sorted).
        missing: Vec<String>,
        /// In the file, not in the network (sorted).
        unexpected: Vec<String>,
    },
    /// A key whose tensor has another shape.
    #[error("{key}: the checkpoint has shape {found:?}, the network expects {expected:?}")]
    Shape {
        /// The key.
        key: String,
        /// The network's shape.
        expected: Vec<i64>,
        /// The file's shape.
        found: Vec<i64>,
    },
    /// libtorch failed while copying.
    #[error("libtorch: {0}")]
    Torch(#[from] TchError),
}

/// Copies `tensors` into the variables of `vs`, strictly: every variable must be present with
/// its shape and no other key may be (all missing and unexpected keys are reported, sorted;
/// then the first shape mismatch in key order); nothing is copied unless all match. Each
/// tensor is moved to its variable's device and converted to its variable's element kind (a
/// float16 or bfloat16 file loads into float32 variables), as `Tensor::copy_` does in PyTorch.
pub fn load_strict(
    vs: &nn::VarStore,
    tensors: Vec<(String, Tensor)>,
) -> Result<(), StateDictError> {
    let vars = vs.variables();
    let file: HashMap<String, Tensor> = tensors.into_iter().collect();
    let var_keys: BTreeSet<&String> = vars.keys().collect();
    let file_keys: BTreeSet<&String> = file.keys().collect();
    let missing: Vec<String> = var_keys
        .difference(&file_keys)
        .map(|k| k.to_string())
        .collect();
    let unexpected: Vec<String> = file_keys
        .difference(&var_keys)
        .map(|k| k.to_string())
        .collect();
    if !missing.is_empty() || !unexpected.is_empty() {
        return Err(StateDictError::Keys {
            missing,
            unexpected,
        });
    }
    let sorted: BTreeSet<&String> = vars.keys().collect();
    for key in sorted {
        let (src, var) = (&file[key], &vars[key]);
        if src.size() != var.size() {
            return Err(StateDictError::Shape {
                key: key.clone(),
                expected: var.size(),
                found: src.size(),
            });
        }
    }
    tch::no_grad(|| {
        for (key, var) in &vars {
            let mut var = var.shallow_clone();
            var.f_copy_(&file[key].to_device(var.device()).to_kind(var.kind()))?;
        }
        Ok::<_, TchError>(())
    })?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use tch::{Device, Kind};

    use super::*;

    fn store() -> nn::VarStore {
        let vs = nn::VarStore::new(Device::Cpu);
        let root = vs.root();
        let _ = root.zeros("a", &[2, 3]);
        let _ = root.zeros("b", &[4]);
        vs
    }

    fn t(shape: &[i64], kind: Kind) -> Tensor {
        Tensor::ones(shape, (kind, Device::Cpu))
    }

    #[test]
    fn complete_dict_loads_and_casts() {
        let vs = store();
        load_strict(
            &vs,
            vec![
                ("a".into(), t(&[2, 3], Kind::BFloat16) * 2.0),
                ("b".into(), t(&[4], Kind::Float) * 3.0),
            ],
        )
        .unwrap();
        let v = vs.variables();
        assert_eq!(v["a"].kind(), Kind::Float);
        assert_eq!(v["a"].sum(Kind::Float).double_value(&[]), 12.0);
        assert_eq!(v["b"].sum(Kind::Float).double_value(&[]), 12.0);
    }

    #[test]
    fn missing_and_unexpected_keys_are_named_and_nothing_is_copied() {
        let vs = store();
        let err = load_strict(
            &vs,
            vec![
                ("a".into(), t(&[2, 3], Kind::Float)),
                ("c".into(), t(&[1], Kind::Float)),
                ("d".into(), t(&[1], Kind::Float)),
            ],
        )
        .unwrap_err();
        match &err {
            StateDictError::Keys {
                missing,
                unexpected,
            } => {
                assert_eq!(missing, &["b"]);
                assert_eq!(unexpected, &["c", "d"]);
            }
            other => panic!("{other:?}"),
        }
        let msg = err.to_string();
        assert!(msg.contains("\"b\"") && msg.contains("\"c\""), "{msg}");
        assert_eq!(vs.variables()["a"].sum(Kind::Float).double_value(&[]), 0.0);
    }

    #[test]
    fn shape_mismatch_names_key_and_shapes() {
        let vs = store();
        let err = load_strict(
            &vs,
            vec![
                ("a".into(), t(&[3, 2], Kind::Float)),
                ("b".into(), t(&[4], Kind::Float)),
            ],
        )
        .unwrap_err();
        match &err {
            StateDictError::Shape {
                key,
                expected,
                found,
            } => {
                assert_eq!(key, "a");
                assert_eq!(expected, &[2, 3]);
                assert_eq!(found, &[3, 2]);
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(vs.variables()["b"].sum(Kind::Float).double_value(&[]), 0.0);
    }
}
