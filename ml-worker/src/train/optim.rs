//! AdamW with parameter groups and global gradient-norm clipping, as PyTorch's
//! `torch.optim.AdamW` (decoupled weight decay, bias-corrected moments) and
//! `clip_grad_norm_` compute them.
//!
//! Written here rather than taken from `tch::nn::Optimizer` because the trainer must save and
//! restore the optimiser's moments for an exact resume, and tch does not expose them.

use std::collections::HashMap;

use tch::{Kind, Tensor};

/// One parameter group: its learning rate and weight decay.
#[derive(Debug)]
pub struct ParamGroup {
    /// Parameter names, sorted.
    pub names: Vec<String>,
    params: Vec<Tensor>,
    /// Learning rate.
    pub lr: f64,
    /// Decoupled weight decay coefficient.
    pub weight_decay: f64,
}

/// A group as [`AdamW::new`] takes it: named parameters, learning rate, weight decay.
pub type GroupSpec = (Vec<(String, Tensor)>, f64, f64);

/// AdamW's state and hyper-parameters.
#[derive(Debug)]
pub struct AdamW {
    groups: Vec<ParamGroup>,
    exp_avg: Vec<Vec<Tensor>>,
    exp_avg_sq: Vec<Vec<Tensor>>,
    /// Steps taken.
    pub step: i64,
    /// (beta1, beta2).
    pub betas: (f64, f64),
    /// Denominator epsilon.
    pub eps: f64,
}

impl AdamW {
    /// Groups of named parameters `(names, tensors, lr, weight_decay)`; betas (0.9, 0.999),
    /// eps 1e-8 (PyTorch's defaults).
    pub fn new(groups: Vec<GroupSpec>) -> Self {
        let groups: Vec<ParamGroup> = groups
            .into_iter()
            .map(|(mut named, lr, weight_decay)| {
                named.sort_by(|a, b| a.0.cmp(&b.0));
                let (names, params) = named.into_iter().unzip();
                ParamGroup {
                    names,
                    params,
                    lr,
                    weight_decay,
                }
            })
            .collect();
        let zeros = |g: &ParamGroup| g.params.iter().map(Tensor::zeros_like).collect();
        AdamW {
            exp_avg: groups.iter().map(zeros).collect(),
            exp_avg_sq: groups.iter().map(zeros).collect(),
            groups,
            step: 0,
            betas: (0.9, 0.999),
            eps: 1e-8,
        }
    }

    /// The groups.
    pub fn groups(&self) -> &[ParamGroup] {
        &self.groups
    }

    /// Sets group `i`'s learning rate (a schedule's value for the next step).
    ///
    /// # Panics
    /// When `i` is not a group's index.
    pub fn set_lr(&mut self, i: usize, lr: f64) {
        self.groups[i].lr = lr;
    }

    /// Clears every gradient.
    pub fn zero_grad(&mut self) {
        for p in self.groups.iter_mut().flat_map(|g| g.params.iter_mut()) {
            p.zero_grad();
        }
    }

    /// Scales the gradients so that their global L2 norm is at most `max_norm`
    /// (`clip_grad_norm_`: factor `max_norm / (norm + 1e-6)` when below 1); returns the norm
    /// before clipping.
    pub fn clip_grad_norm(&mut self, max_norm: f64) -> f64 {
        let _guard = tch::no_grad_guard();
        let grads: Vec<Tensor> = self
            .groups
            .iter()
            .flat_map(|g| g.params.iter())
            .map(Tensor::grad)
            .filter(Tensor::defined)
            .collect();
        if grads.is_empty() {
            return 0.0;
        }
        let norms: Vec<Tensor> = grads
            .iter()
            .map(|g| g.norm().to_kind(Kind::Double))
            .collect();
        let total = Tensor::stack(&norms, 0).norm().double_value(&[]);
        let coef = max_norm / (total + 1e-6);
        if coef < 1.0 {
            for mut g in grads {
                let _ = g.g_mul_scalar_(coef);
            }
        }
        total
    }

    /// One AdamW step over the parameters that have gradients.
    pub fn step(&mut self) {
        let _guard = tch::no_grad_guard();
        self.step += 1;
        let (b1, b2) = self.betas;
        let bc1 = 1.0 - b1.powi(self.step as i32);
        let bc2 = 1.0 - b2.powi(self.step as i32);
        for (gi, g) in self.groups.iter_mut().enumerate() {
            for (pi, p) in g.params.iter_mut().enumerate() {
                let grad = p.grad();
                if !grad.defined() {
                    continue;
                }
                // In place, as torch.optim.AdamW's single-tensor path: decay, lerp the first
                // moment, the second moment, then p -= lr / bc1 * m / (sqrt(v) / sqrt(bc2) + eps).
                let _ = p.g_mul_scalar_(1.0 - g.lr * g.weight_decay);
                let m = &mut self.exp_avg[gi][pi];
                let _ = m.lerp_(&grad, 1.0 - b1);
                let v = &mut self.exp_avg_sq[gi][pi];
                let _ = v.lerp_(&grad.square(), 1.0 - b2);
                let mut denom = v.sqrt();
                let _ = denom.g_div_scalar_(bc2.sqrt()).g_add_scalar_(self.eps);
                let _ = denom.g_mul_scalar_(-bc1 / g.lr);
                let _ = p.addcdiv_(m, &denom);
            }
        }
    }

    /// The moments by name (`exp_avg.<param>`, `exp_avg_sq.<param>`), for a checkpoint.
    pub fn state(&self) -> Vec<(String, Tensor)> {
        let mut out = Vec::new();
        for (gi, g) in self.groups.iter().enumerate() {
            for (pi, name) in g.names.iter().enumerate() {
                out.push((
                    format!("exp_avg.{name}"),
                    self.exp_avg[gi][pi].shallow_clone(),
                ));
                out.push((
                    format!("exp_avg_sq.{name}"),
                    self.exp_avg_sq[gi][pi].shallow_clone(),
                ));
            }
        }
        out
    }

    /// Restores the moments written by [`AdamW::state`] and the step count; every parameter
    /// must be present with its shape.
    pub fn load_state(&mut self, state: Vec<(String, Tensor)>, step: i64) -> Result<(), String> {
        let map: HashMap<String, Tensor> = state.into_iter().collect();
        let _guard = tch::no_grad_guard();
        for (gi, g) in self.groups.iter().enumerate() {
            for (pi, name) in g.names.iter().enumerate() {
                for (prefix, dst) in [
                    ("exp_avg", &mut self.exp_avg[gi][pi]),
                    ("exp_avg_sq", &mut self.exp_avg_sq[gi][pi]),
                ] {
                    let key = format!("{prefix}.{name}");
                    let src = map.get(&key).ok_or_else(|| format!("missing {key}"))?;
                    if src.size() != dst.size() {
                        return Err(format!(
                            "{key}: shape {:?}, expected {:?}",
                            src.size(),
                            dst.size()
                        ));
                    }
                    dst.copy_(&src.to_device(dst.device()));
                }
            }
        }
        self.step = step;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_pytorch_adamw_and_clipping() {
        // torch.optim.AdamW([p], lr=0.1, weight_decay=0.01) on loss = sum(p^2) from p = [1, -2],
        // two steps; clip_grad_norm_ to 1.0 first. Worked by hand from PyTorch's formulas:
        // step 1: g = [2, -4], |g| = 4.4721, clipped g = [0.44721, -0.89443]; m = 0.1 g,
        // v = 0.001 g^2, update = lr * g / |g| (elementwise sign) = [0.1, -0.1];
        // p = p * (1 - 0.001) - [0.1, -0.1] = [0.899, -1.898].
        let p = Tensor::from_slice(&[1.0f32, -2.0]).set_requires_grad(true);
        let mut opt = AdamW::new(vec![(vec![("p".into(), p.shallow_clone())], 0.1, 0.01)]);
        let loss = (&p * &p).sum(Kind::Float);
        loss.backward();
        let norm = opt.clip_grad_norm(1.0);
        assert!((norm - 20f64.sqrt()).abs() < 1e-5);
        opt.step();
        let got = Vec::<f32>::try_from(&p.detach()).unwrap();
        assert!(
            (got[0] - 0.899).abs() < 1e-5 && (got[1] + 1.898).abs() < 1e-5,
            "{got:?}"
        );
        // State round trip.
        let state = opt.state();
        let q = Tensor::from_slice(&[0.0f32, 0.0]).set_requires_grad(true);
        let mut other = AdamW::new(vec![(vec![("p".into(), q)], 0.1, 0.01)]);
        other
            .load_state(
                state.iter().map(|(k, t)| (k.clone(), t.copy())).collect(),
                1,
            )
            .unwrap();
        assert!(other.state()[0].1.equal(&state[0].1));
        assert!(other.load_state(vec![], 1).is_err());
    }
}
