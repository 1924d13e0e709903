//! The ACT network, as LeRobot's `ACT` module (`policies/act/modeling_act.py`). In inference
//! ([`Act::forward`]) the latent is zeros and the CVAE encoder is not run; in training
//! ([`Act::forward_train`], LeRobot's `ACTPolicy.forward` in train mode) the CVAE encoder gives
//! the posterior over `[CLS, (state), actions]` (padded actions masked), the latent is drawn
//! from it with the caller's noise, and dropout acts; [`act_loss`] is `ACTPolicy.forward`'s loss
//! and [`Act::optim_groups`] its `get_optim_params` (the backbone apart).
//!
//! Encoder tokens: `[latent, (state), (env state), image pixels of camera 0, camera 1, ...]`;
//! learned 1-D positional embeddings for the 1-D tokens, 2-D sinusoidal ones for the pixels;
//! decoder queries are zeros with learned positional embeddings (`decoder_pos_embed`); the
//! action head maps each decoded query to an action. Inputs and outputs are normalised (see
//! [`super::checkpoint`] for LeRobot's processors).
//!
//! Variables live under the path given to [`Act::new`]; with `vs.root() / "model"` their names
//! are exactly the keys of LeRobot's `model.safetensors`: `model.backbone.*`,
//! `model.encoder.layers.{i}.*`, `model.decoder.layers.{i}.*`, `model.encoder_*_input_proj`,
//! `model.encoder_1d_feature_pos_embed.weight`, `model.decoder_pos_embed.weight`,
//! `model.action_head.*`, `model.vae_encoder*` (with `use_vae`). [`load_state_dict`] is strict.

use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

use super::backbone::{InferenceOptions, ResNet};
use super::config::ActConfig;
use super::transformer::{Decoder, Encoder, sinusoidal_1d, sinusoidal_2d};

/// The inputs of one forward pass, already normalised.
#[derive(Debug)]
pub struct ActInputs<'a> {
    /// `observation.state`, (B, state_dim), when the config has it.
    pub state: Option<&'a Tensor>,
    /// `observation.environment_state`, (B, env_dim), when the config has it.
    pub env_state: Option<&'a Tensor>,
    /// One (B, 3, H, W) image per camera, in the config's camera order.
    pub images: Vec<&'a Tensor>,
}

/// LeRobot's CVAE encoder (`vae_encoder*`): present in checkpoints trained with `use_vae`; only
/// training runs it, so inference loads and keeps it for strictness and export.
#[derive(Debug)]
pub struct VaeEncoder {
    /// `vae_encoder`: the transformer encoder over [CLS, (state), actions].
    pub encoder: Encoder,
    /// `vae_encoder_cls_embed.weight`, (1, D).
    pub cls_embed: Tensor,
    /// `vae_encoder_robot_state_input_proj`: state_dim -> D.
    pub robot_state_input_proj: Option<nn::Linear>,
    /// `vae_encoder_action_input_proj`: action_dim -> D.
    pub action_input_proj: nn::Linear,
    /// `vae_encoder_latent_output_proj`: D -> 2 latent_dim (mu, log sigma^2).
    pub latent_output_proj: nn::Linear,
    /// `vae_encoder_pos_enc` buffer, (1, 1 + (1) + chunk_size, D), fixed sinusoidal.
    pub pos_enc: Tensor,
}

impl VaeEncoder {
    /// (mu, log sigma^2), each (B, latent_dim), of the CVAE posterior given the state (B, S)
    /// and the action chunk (B, chunk_size, A), every action real, in eval mode.
    pub fn posterior(&self, state: Option<&Tensor>, actions: &Tensor) -> (Tensor, Tensor) {
        self.posterior_t(state, actions, None, false)
    }

    /// [`VaeEncoder::posterior`] as LeRobot's training branch computes it: `action_is_pad`
    /// (B, chunk_size), `true` for padding, masks those actions' tokens as keys; `train`:
    /// dropout.
    pub fn posterior_t(
        &self,
        state: Option<&Tensor>,
        actions: &Tensor,
        action_is_pad: Option<&Tensor>,
        train: bool,
    ) -> (Tensor, Tensor) {
        let b = actions.size()[0];
        let mut tokens = vec![self.cls_embed.unsqueeze(0).expand([b, 1, -1], false)];
        if let (Some(proj), Some(s)) = (&self.robot_state_input_proj, state) {
            tokens.push(proj.forward(s).unsqueeze(1));
        }
        tokens.push(self.action_input_proj.forward(actions));
        let x = Tensor::cat(&tokens, 1);
        let key_padding_mask = action_is_pad.map(|pad| {
            let lead = tokens.len() as i64 - 1;
            let real = Tensor::zeros([b, lead], (Kind::Bool, pad.device()));
            Tensor::cat(&[real, pad.to_kind(Kind::Bool)], 1)
        });
        let out = self
            .encoder
            .forward_t(&x, Some(&self.pos_enc), key_padding_mask.as_ref(), train);
        let params = self.latent_output_proj.forward(&out.select(1, 0));
        let latent = params.size()[1] / 2;
        (
            params.narrow(1, 0, latent),
            params.narrow(1, latent, latent),
        )
    }
}

/// What one training forward pass gives ([`Act::forward_train`]).
#[derive(Debug)]
pub struct ActTrainOutput {
    /// The predicted chunk, (B, chunk_size, action_dim), normalised.
    pub actions: Tensor,
    /// The CVAE posterior (mu, log sigma^2), each (B, latent_dim); `None` without `use_vae`.
    pub posterior: Option<(Tensor, Tensor)>,
}

/// [`act_loss`]'s terms, as `ACTPolicy.forward` returns them.
#[derive(Debug)]
pub struct ActLoss {
    /// `l1_loss + kl_weight * kld_loss` (scalar, differentiable).
    pub loss: Tensor,
    /// The masked L1 term: `|a - a_hat|` with padded actions zeroed, averaged over every
    /// element (padding included, as LeRobot averages).
    pub l1: f64,
    /// The KL divergence from the standard normal, summed over the latent, averaged over the
    /// batch (0 without `use_vae`).
    pub kld: f64,
}

/// ACT's reconstruction term: `|actions - pred|` (both (B, K, A)) with the actions that
/// `action_is_pad` (B, K) marks as padding zeroed, averaged over every element, padding
/// included (as LeRobot averages), (scalar).
pub fn masked_l1(pred: &Tensor, actions: &Tensor, action_is_pad: &Tensor) -> Tensor {
    let real = action_is_pad
        .to_kind(Kind::Bool)
        .logical_not()
        .unsqueeze(-1)
        .to_kind(Kind::Float);
    ((actions - pred).abs() * real).mean(Kind::Float)
}

/// ACT's KL term: the divergence of the posterior (mu, log sigma^2), each (B, L), from the
/// standard normal, summed over the latent and averaged over the batch, (scalar).
pub fn kl_to_standard_normal(mu: &Tensor, log_sigma_x2: &Tensor) -> Tensor {
    ((log_sigma_x2 + 1.0 - mu.square() - log_sigma_x2.exp()) * -0.5)
        .sum_dim_intlist(-1, false, Kind::Float)
        .mean(Kind::Float)
}

/// `ACTPolicy.forward`'s loss of `out` against the normalised target chunk `actions` (B, K, A)
/// with `action_is_pad` (B, K), `true` for padding.
pub fn act_loss(
    out: &ActTrainOutput,
    actions: &Tensor,
    action_is_pad: &Tensor,
    kl_weight: f64,
) -> ActLoss {
    let l1 = masked_l1(&out.actions, actions, action_is_pad);
    let (loss, kld) = match &out.posterior {
        Some((mu, log_sigma_x2)) => {
            let kld = kl_to_standard_normal(mu, log_sigma_x2);
            (&l1 + &kld * kl_weight, kld.double_value(&[]))
        }
        None => (l1.shallow_clone(), 0.0),
    };
    ActLoss {
        l1: l1.double_value(&[]),
        kld,
        loss,
    }
}

/// The ACT network.
#[derive(Debug)]
pub struct Act {
    config: ActConfig,
    /// `backbone`: the shared ResNet trunk (with cameras).
    backbone: Option<ResNet>,
    /// `encoder`.
    encoder: Encoder,
    /// `decoder`.
    decoder: Decoder,
    /// `encoder_robot_state_input_proj`: state_dim -> D.
    encoder_robot_state_input_proj: Option<nn::Linear>,
    /// `encoder_env_state_input_proj`: env_dim -> D.
    encoder_env_state_input_proj: Option<nn::Linear>,
    /// `encoder_latent_input_proj`: latent_dim -> D.
    encoder_latent_input_proj: nn::Linear,
    /// `encoder_img_feat_input_proj`: 1x1 conv 512 -> D.
    encoder_img_feat_input_proj: Option<nn::Conv2D>,
    /// `encoder_1d_feature_pos_embed.weight`, (n_1d_tokens, D).
    encoder_1d_feature_pos_embed: Tensor,
    /// `decoder_pos_embed.weight`, (chunk_size, D).
    decoder_pos_embed: Tensor,
    /// `action_head`: D -> action_dim.
    action_head: nn::Linear,
    /// `vae_encoder*` (with `use_vae`).
    vae: Option<VaeEncoder>,
}

impl Act {
    /// Builds the network under `p` (use `vs.root() / "model"` for LeRobot's key names). The
    /// config must be valid ([`ActConfig::validate`]).
    pub fn new(p: &nn::Path<'_>, config: &ActConfig) -> Self {
        let c = config;
        let d = c.dim_model;
        let linear = |name: &str, i: i64, o: i64| nn::linear(p / name, i, o, Default::default());
        let has_images = c.image_features().next().is_some();
        let state_dim = c.state_dim();
        let env_dim = c.env_state_dim();
        let n_1d = 1 + i64::from(state_dim.is_some()) + i64::from(env_dim.is_some());
        let vae = c.use_vae.then(|| {
            let n_tokens = 1 + i64::from(state_dim.is_some()) + c.chunk_size as i64;
            // A buffer (not trained), as LeRobot registers it.
            let mut pos_enc = p.zeros_no_train("vae_encoder_pos_enc", &[1, n_tokens, d]);
            tch::no_grad(|| pos_enc.copy_(&sinusoidal_1d(n_tokens, d).unsqueeze(0)));
            VaeEncoder {
                encoder: Encoder::new(&(p / "vae_encoder"), c, c.n_vae_encoder_layers),
                cls_embed: (p / "vae_encoder_cls_embed").var("weight", &[1, d], randn()),
                robot_state_input_proj: state_dim
                    .map(|s| linear("vae_encoder_robot_state_input_proj", s, d)),
                action_input_proj: linear("vae_encoder_action_input_proj", c.action_dim(), d),
                latent_output_proj: linear("vae_encoder_latent_output_proj", d, 2 * c.latent_dim),
                pos_enc,
            }
        });
        let backbone = has_images.then(|| ResNet::new(&(p / "backbone"), c.vision_backbone));
        Act {
            config: c.clone(),
            backbone,
            encoder: Encoder::new(&(p / "encoder"), c, c.n_encoder_layers),
            decoder: Decoder::new(&(p / "decoder"), c),
            encoder_robot_state_input_proj: state_dim
                .map(|s| linear("encoder_robot_state_input_proj", s, d)),
            encoder_env_state_input_proj: env_dim
                .map(|s| linear("encoder_env_state_input_proj", s, d)),
            encoder_latent_input_proj: linear("encoder_latent_input_proj", c.latent_dim, d),
            encoder_img_feat_input_proj: has_images.then(|| {
                nn::conv2d(
                    p / "encoder_img_feat_input_proj",
                    ResNet::OUT_CHANNELS,
                    d,
                    1,
                    Default::default(),
                )
            }),
            encoder_1d_feature_pos_embed: (p / "encoder_1d_feature_pos_embed").var(
                "weight",
                &[n_1d, d],
                randn(),
            ),
            decoder_pos_embed: (p / "decoder_pos_embed").var(
                "weight",
                &[c.chunk_size as i64, d],
                randn(),
            ),
            action_head: linear("action_head", d, c.action_dim()),
            vae,
        }
    }

    /// The configuration the network was built from.
    pub fn config(&self) -> &ActConfig {
        &self.config
    }

    /// Inference-only rewrites of the backbone (see [`InferenceOptions`]); call after loading.
    pub fn optimize_for_inference(&mut self, options: InferenceOptions) {
        if let Some(b) = &mut self.backbone {
            b.optimize_for_inference(options);
        }
    }

    /// The CVAE encoder, when the config uses it.
    pub fn vae_encoder(&self) -> Option<&VaeEncoder> {
        self.vae.as_ref()
    }

    /// One chunk per batch element, in normalised action space: (B, chunk_size, action_dim).
    /// Run it under `tch::no_grad` (the checkpoint's `predict_action_chunk` does).
    ///
    /// The inputs must match the config (the checkpoint layer checks them with typed errors);
    /// here a mismatch panics inside libtorch.
    pub fn forward(&self, inputs: &ActInputs<'_>) -> Tensor {
        let (b, device) = batch_of(inputs);
        let latent = Tensor::zeros([b, self.config.latent_dim], (Kind::Float, device));
        self.decode(inputs, &latent, false)
    }

    /// One training pass (`ACTPolicy.forward` in train mode): with `use_vae` the CVAE
    /// posterior of the target chunk `actions` (B, chunk_size, action_dim; normalised) with
    /// `action_is_pad` (B, chunk_size), and the latent `mu + exp(log sigma^2 / 2) * noise`
    /// (`noise` (B, latent_dim) standard normal, drawn by the caller so that a run is
    /// reproducible and comparable); without it the latent is zeros. `train`: dropout (false
    /// for a validation pass, which LeRobot runs in eval mode).
    pub fn forward_train(
        &self,
        inputs: &ActInputs<'_>,
        actions: &Tensor,
        action_is_pad: &Tensor,
        noise: &Tensor,
        train: bool,
    ) -> ActTrainOutput {
        let (b, device) = batch_of(inputs);
        let (latent, posterior) = match &self.vae {
            Some(vae) => {
                let (mu, log_sigma_x2) =
                    vae.posterior_t(inputs.state, actions, Some(action_is_pad), train);
                let latent = &mu + (&log_sigma_x2 / 2.0).exp() * noise;
                (latent, Some((mu, log_sigma_x2)))
            }
            None => (
                Tensor::zeros([b, self.config.latent_dim], (Kind::Float, device)),
                None,
            ),
        };
        ActTrainOutput {
            actions: self.decode(inputs, &latent, train),
            posterior,
        }
    }

    /// The parameters `ACTPolicy.get_optim_params` groups: (everything but the backbone, the
    /// backbone), each the trainable variables of `vs` by name (the frozen batch norms are
    /// buffers, not among them). `vs` must hold this network under `model` (as
    /// [`new_lerobot_act`] builds it).
    pub fn optim_groups(vs: &nn::VarStore) -> [Vec<(String, Tensor)>; 2] {
        let mut groups: [Vec<(String, Tensor)>; 2] = Default::default();
        for (name, t) in vs.variables() {
            if t.requires_grad() {
                groups[usize::from(name.starts_with("model.backbone"))].push((name, t));
            }
        }
        groups
    }

    /// The encoder and decoder over the inputs with `latent` (B, latent_dim).
    fn decode(&self, inputs: &ActInputs<'_>, latent: &Tensor, train: bool) -> Tensor {
        let c = &self.config;
        let (b, device) = batch_of(inputs);

        // 1-D tokens, (B, 1, D) each.
        let mut tokens = vec![self.encoder_latent_input_proj.forward(latent).unsqueeze(1)];
        if let (Some(proj), Some(s)) = (&self.encoder_robot_state_input_proj, inputs.state) {
            tokens.push(proj.forward(s).unsqueeze(1));
        }
        if let (Some(proj), Some(s)) = (&self.encoder_env_state_input_proj, inputs.env_state) {
            tokens.push(proj.forward(s).unsqueeze(1));
        }
        let mut pos = vec![self.encoder_1d_feature_pos_embed.unsqueeze(0)];

        // Image tokens: (B, h*w, D) per camera, with (1, h*w, D) sinusoidal positions.
        if let (Some(backbone), Some(proj)) = (&self.backbone, &self.encoder_img_feat_input_proj) {
            for feat in self.camera_features(backbone, &inputs.images) {
                let (_, _, h, w) = feat.size4().expect("(B, 512, h, w)");
                pos.push(sinusoidal_2d(h, w, c.dim_model, device));
                tokens.push(proj.forward(&feat).flatten(2, 3).transpose(1, 2));
            }
        }
        let tokens = Tensor::cat(&tokens, 1);
        let pos = Tensor::cat(&pos, 1);
        let memory = self.encoder.forward_t(&tokens, Some(&pos), None, train);

        let queries = Tensor::zeros([b, c.chunk_size as i64, c.dim_model], (Kind::Float, device));
        let query_pos = self.decoder_pos_embed.unsqueeze(0);
        let out = self
            .decoder
            .forward_t(&queries, &memory, Some(&query_pos), Some(&pos), train);
        self.action_head.forward(&out)
    }

    /// layer4 of every camera, (B, 512, h, w) each. Cameras of one size go through the shared
    /// backbone as one batch (frozen batch norm makes that exact).
    fn camera_features(&self, backbone: &ResNet, images: &[&Tensor]) -> Vec<Tensor> {
        let same_size = images.windows(2).all(|w| w[0].size() == w[1].size());
        if images.len() > 1 && same_size {
            let b = images[0].size()[0];
            let all = backbone.layer4(&Tensor::cat(images, 0));
            (0..images.len() as i64)
                .map(|i| all.narrow(0, i * b, b))
                .collect()
        } else {
            images.iter().map(|img| backbone.layer4(img)).collect()
        }
    }
}

/// The batch size and device of the inputs (the first image, else a state).
fn batch_of(inputs: &ActInputs<'_>) -> (i64, Device) {
    let first = inputs
        .images
        .first()
        .copied()
        .or(inputs.env_state)
        .or(inputs.state)
        .expect("at least one input");
    (first.size()[0], first.device())
}

fn randn() -> nn::Init {
    nn::Init::Randn {
        mean: 0.,
        stdev: 1.,
    }
}

pub use crate::state_dict::StateDictError;

/// Copies `tensors` into the variables of `vs`, strictly as PyTorch's
/// `load_state_dict(strict=True)`: every variable must be present with its shape and no other
/// key may be; nothing is copied unless all match ([`crate::state_dict::load_strict`]).
pub fn load_state_dict(
    vs: &nn::VarStore,
    tensors: Vec<(String, Tensor)>,
) -> Result<(), StateDictError> {
    crate::state_dict::load_strict(vs, tensors)
}

/// A new var store on `device` holding an ACT network with LeRobot's key names (under `model`).
pub fn new_lerobot_act(config: &ActConfig, device: Device) -> (nn::VarStore, Act) {
    let vs = nn::VarStore::new(device);
    let act = Act::new(&(vs.root() / "model"), config);
    (vs, act)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> ActConfig {
        let mut c = ActConfig {
            chunk_size: 5,
            n_action_steps: 5,
            dim_model: 32,
            n_heads: 4,
            dim_feedforward: 64,
            n_encoder_layers: 1,
            n_vae_encoder_layers: 1,
            latent_dim: 8,
            ..ActConfig::lerobot_default()
        };
        c.input_features.0[1].1.shape = vec![3, 64, 64];
        c
    }

    #[test]
    fn key_names_are_lerobot_s() {
        let (vs, _) = new_lerobot_act(&tiny(), Device::Cpu);
        let vars = vs.variables();
        for key in [
            "model.backbone.layer4.1.bn2.running_mean",
            "model.encoder.layers.0.self_attn.in_proj_weight",
            "model.encoder.layers.0.self_attn.out_proj.bias",
            "model.encoder.layers.0.linear1.weight",
            "model.decoder.layers.0.multihead_attn.in_proj_bias",
            "model.decoder.layers.0.norm3.weight",
            "model.decoder.norm.weight",
            "model.encoder_robot_state_input_proj.weight",
            "model.encoder_latent_input_proj.bias",
            "model.encoder_img_feat_input_proj.weight",
            "model.encoder_1d_feature_pos_embed.weight",
            "model.decoder_pos_embed.weight",
            "model.action_head.weight",
            "model.vae_encoder.layers.0.norm2.bias",
            "model.vae_encoder_cls_embed.weight",
            "model.vae_encoder_robot_state_input_proj.weight",
            "model.vae_encoder_action_input_proj.weight",
            "model.vae_encoder_latent_output_proj.weight",
            "model.vae_encoder_pos_enc",
        ] {
            assert!(vars.contains_key(key), "{key}");
        }
        assert!(
            !vars.contains_key("model.encoder.norm.weight"),
            "post-norm has no final norm"
        );
        assert_eq!(vars["model.vae_encoder_pos_enc"].size(), [1, 7, 32]);
        assert_eq!(
            vars["model.encoder_1d_feature_pos_embed.weight"].size(),
            [2, 32]
        );
    }

    #[test]
    fn forward_gives_a_chunk_per_batch_element_and_uses_every_input() {
        tch::manual_seed(0);
        let c = tiny();
        let (_vs, act) = new_lerobot_act(&c, Device::Cpu);
        let state = Tensor::randn([2, 14], (Kind::Float, Device::Cpu));
        let image = Tensor::randn([2, 3, 64, 64], (Kind::Float, Device::Cpu));
        let run = |s: &Tensor, i: &Tensor| {
            tch::no_grad(|| {
                act.forward(&ActInputs {
                    state: Some(s),
                    env_state: None,
                    images: vec![i],
                })
            })
        };
        let a = run(&state, &image);
        assert_eq!(a.size(), [2, 5, 14]);
        assert!(!a.allclose(&run(&(&state + 1.0), &image), 1e-4, 1e-4, false));
        assert!(!a.allclose(&run(&state, &(&image + 1.0)), 1e-4, 1e-4, false));
        // Batch elements are independent.
        let one = run(&state.narrow(0, 1, 1), &image.narrow(0, 1, 1));
        assert!(one.allclose(&a.narrow(0, 1, 1), 1e-5, 1e-5, false));
        let vae = act.vae_encoder().unwrap();
        let (mu, logvar) = tch::no_grad(|| vae.posterior(Some(&state), &a));
        assert_eq!((mu.size(), logvar.size()), (vec![2, 8], vec![2, 8]));
    }

    #[test]
    fn strict_loading_names_missing_and_unexpected_keys() {
        let c = tiny();
        let (src, _) = new_lerobot_act(&c, Device::Cpu);
        let mut tensors: Vec<(String, Tensor)> = src.variables().into_iter().collect();
        let (dst, _) = new_lerobot_act(&c, Device::Cpu);
        // Complete: loads and copies.
        load_state_dict(
            &dst,
            tensors.iter().map(|(k, t)| (k.clone(), t.copy())).collect(),
        )
        .unwrap();
        let key = "model.action_head.weight";
        assert!(dst.variables()[key].equal(&src.variables()[key]));
        tensors.retain(|(k, _)| k != "model.decoder.norm.bias");
        tensors.push((
            "model.extra.weight".into(),
            Tensor::zeros([1], (Kind::Float, Device::Cpu)),
        ));
        match load_state_dict(&dst, tensors) {
            Err(StateDictError::Keys {
                missing,
                unexpected,
            }) => {
                assert_eq!(missing, ["model.decoder.norm.bias"]);
                assert_eq!(unexpected, ["model.extra.weight"]);
            }
            other => panic!("{other:?}"),
        }
    }
}
