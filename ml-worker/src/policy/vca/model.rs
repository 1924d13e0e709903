//! The VCA network (the paper's "VCA Architecture Details"): ACT's CVAE transformer with a
//! dedicated image encoder per view and a mask encoder per masked view.
//!
//! Encoder tokens, in order: `[latent, proprio, image tokens of view 0, view 1, ..., mask tokens
//! of masked view 0, ...]`. The latent and proprio tokens have learned 1-D positional embeddings
//! (`pos_1d`, (2, D)); each view's h x w feature map gets the 2-D sinusoidal embedding of ACT,
//! the same for every view (shared), and a view's mask tokens get exactly its image tokens'
//! embeddings. Positional embeddings go on queries and keys. The decoder's learned action
//! queries (`decoder_pos_embed`, (K, D)) read the encoder output; `action_head` maps each to an
//! action (and, with [`VcaConfig::handover_head`], `handover_head` to a handover logit).
//! Training runs the CVAE encoder over `[CLS, proprio, actions]` (padding masked) for the
//! latent; inference uses z = 0 (the prior mean).
//!
//! Inputs are already normalised (images with the image statistics, proprio and actions with
//! theirs); masks are binary {0, 1} and never normalised.

use tch::nn::{self, Module};
use tch::{Kind, Tensor};

use super::config::{ProprioEncoder, VcaConfig};
use super::encoder::ImageEncoder;
use super::mask_encoder::MaskEncoder;
use crate::policy::act::backbone::InferenceOptions;
use crate::policy::act::transformer::{Decoder, Encoder, sinusoidal_1d, sinusoidal_2d};

/// One forward pass's inputs, batched and normalised.
#[derive(Debug)]
pub struct VcaInputs<'a> {
    /// One (B, 3, H, W) normalised image per view, in config order.
    pub images: Vec<&'a Tensor>,
    /// One (B, 1, H, W) binary mask per masked view, in config order.
    pub masks: Vec<&'a Tensor>,
    /// (B, proprio_dim), normalised.
    pub proprio: &'a Tensor,
}

/// [`VcaInputs`] that own their tensors: what the trainer's batches and
/// [`VcaPolicy::inputs`](super::VcaPolicy::inputs) build from samples and observations through
/// the one normalisation of [`NormStats`](super::NormStats), so that the two can be compared
/// value for value.
#[derive(Debug)]
pub struct ModelInputs {
    /// One (B, 3, H, W) normalised image per view, in config order.
    pub images: Vec<Tensor>,
    /// One (B, 1, H, W) binary mask per masked view, in config order.
    pub masks: Vec<Tensor>,
    /// (B, proprio_dim), normalised.
    pub proprio: Tensor,
}

impl ModelInputs {
    /// The borrowed form the network takes.
    pub fn as_inputs(&self) -> VcaInputs<'_> {
        VcaInputs {
            images: self.images.iter().collect(),
            masks: self.masks.iter().collect(),
            proprio: &self.proprio,
        }
    }
}

/// What training needs from one forward pass.
#[derive(Debug)]
pub struct TrainingOutput {
    /// Predicted chunk, (B, K, A), normalised.
    pub actions: Tensor,
    /// With a handover head: the handover logit of every action, (B, K).
    pub handover_logits: Option<Tensor>,
    /// Posterior mean, (B, latent).
    pub mu: Tensor,
    /// Posterior log variance, (B, latent).
    pub log_sigma_x2: Tensor,
}

/// The CVAE encoder (`vae_encoder*`, as LeRobot names it): a transformer encoder over
/// `[CLS, proprio, actions]` with fixed sinusoidal positions.
#[derive(Debug)]
struct Cvae {
    encoder: Encoder,
    cls_embed: Tensor,
    proprio_proj: nn::Linear,
    action_proj: nn::Linear,
    latent_out: nn::Linear,
    pos_enc: Tensor,
}

impl Cvae {
    /// (mu, log sigma^2) of q(z | proprio, actions); `is_pad` (B, K) masks padded actions out.
    fn posterior(&self, proprio: &Tensor, actions: &Tensor, is_pad: &Tensor) -> (Tensor, Tensor) {
        let b = actions.size()[0];
        let tokens = Tensor::cat(
            &[
                self.cls_embed.unsqueeze(0).expand([b, 1, -1], false),
                self.proprio_proj.forward(proprio).unsqueeze(1),
                self.action_proj.forward(actions),
            ],
            1,
        );
        let real = Tensor::zeros([b, 2], (Kind::Bool, actions.device()));
        let pad = Tensor::cat(&[real, is_pad.to_kind(Kind::Bool)], 1);
        let out = self
            .encoder
            .forward_masked(&tokens, Some(&self.pos_enc), Some(&pad));
        let params = self.latent_out.forward(&out.select(1, 0));
        let l = params.size()[1] / 2;
        (params.narrow(1, 0, l), params.narrow(1, l, l))
    }
}

/// The proprio token's encoder.
#[derive(Debug)]
enum Proprio {
    Mlp(nn::Linear, nn::Linear),
    Linear(nn::Linear),
}

impl Module for Proprio {
    fn forward(&self, x: &Tensor) -> Tensor {
        match self {
            Proprio::Mlp(a, b) => b.forward(&a.forward(x).relu()),
            Proprio::Linear(a) => a.forward(x),
        }
    }
}

/// The VCA network (also `vca-nomask`, with no masked view).
#[derive(Debug)]
pub struct Vca {
    config: VcaConfig,
    image_encoders: Vec<ImageEncoder>,
    mask_encoders: Vec<MaskEncoder>,
    proprio: Proprio,
    latent_proj: nn::Linear,
    pos_1d: Tensor,
    encoder: Encoder,
    decoder: Decoder,
    decoder_pos_embed: Tensor,
    action_head: nn::Linear,
    handover_head: Option<nn::Linear>,
    cvae: Cvae,
}

/// The var-store path prefixes of the trunks, for pretrained weights and the backbone
/// learning rate: `image_encoders.{i}.trunk` and `mask_encoders.{j}.trunk`.
pub fn trunk_prefixes(config: &VcaConfig) -> (Vec<String>, Vec<String>) {
    (
        (0..config.cameras.len())
            .map(|i| format!("image_encoders.{i}.trunk."))
            .collect(),
        (0..config.masked_cameras().count())
            .map(|j| format!("mask_encoders.{j}.trunk."))
            .collect(),
    )
}

impl Vca {
    /// Builds the network under `p` (variable names in the module docs). The config must be
    /// valid ([`VcaConfig::validate`]).
    pub fn new(p: &nn::Path<'_>, config: &VcaConfig) -> Self {
        let c = config;
        let d = c.dim_model;
        let t = c.transformer_config();
        let linear = |p: nn::Path<'_>, i: i64, o: i64| nn::linear(p, i, o, Default::default());
        let randn = nn::Init::Randn {
            mean: 0.,
            stdev: 1.,
        };
        let proprio = match c.proprio_encoder {
            ProprioEncoder::Mlp { hidden } => Proprio::Mlp(
                linear(p / "proprio_encoder" / "0", c.proprio_dim, hidden),
                linear(p / "proprio_encoder" / "2", hidden, d),
            ),
            ProprioEncoder::Linear => {
                Proprio::Linear(linear(p / "proprio_encoder" / "0", c.proprio_dim, d))
            }
        };
        let n_vae = 2 + c.chunk_size;
        let mut pos_enc = p.zeros_no_train("vae_encoder_pos_enc", &[1, n_vae, d]);
        tch::no_grad(|| pos_enc.copy_(&sinusoidal_1d(n_vae, d).unsqueeze(0)));
        Vca {
            config: c.clone(),
            image_encoders: (0..c.cameras.len())
                .map(|i| {
                    ImageEncoder::new(&(p / "image_encoders" / i.to_string()), c.image_encoder, d)
                })
                .collect(),
            mask_encoders: (0..c.masked_cameras().count())
                .map(|j| {
                    MaskEncoder::new(&(p / "mask_encoders" / j.to_string()), c.mask_encoder, d)
                })
                .collect(),
            proprio,
            latent_proj: linear(p / "latent_proj", c.latent_dim, d),
            pos_1d: p.var("pos_1d", &[2, d], randn),
            encoder: Encoder::new(&(p / "encoder"), &t, c.n_encoder_layers),
            decoder: Decoder::new(&(p / "decoder"), &t),
            decoder_pos_embed: p.var("decoder_pos_embed", &[c.chunk_size, d], randn),
            action_head: linear(p / "action_head", d, c.action_dim),
            handover_head: c.handover_head.then(|| linear(p / "handover_head", d, 1)),
            cvae: Cvae {
                encoder: Encoder::new(&(p / "vae_encoder"), &t, c.n_vae_encoder_layers),
                cls_embed: p.var("vae_encoder_cls_embed", &[1, d], randn),
                proprio_proj: linear(p / "vae_encoder_proprio_proj", c.proprio_dim, d),
                action_proj: linear(p / "vae_encoder_action_proj", c.action_dim, d),
                latent_out: linear(p / "vae_encoder_latent_out", d, 2 * c.latent_dim),
                pos_enc,
            },
        }
    }

    /// The configuration.
    pub fn config(&self) -> &VcaConfig {
        &self.config
    }

    /// Inference-only rewrites of every ResNet trunk (see [`InferenceOptions`]); call after
    /// loading weights.
    pub fn optimize_for_inference(&mut self, options: InferenceOptions) {
        for e in &mut self.image_encoders {
            e.trunk.optimize_for_inference(options);
        }
        for m in &mut self.mask_encoders {
            m.optimize_for_inference(options);
        }
    }

    /// The chunk for latent `latent` (B, latent_dim), or z = 0 when `None`: (B, K, A),
    /// normalised. Run under `tch::no_grad` for inference.
    pub fn forward(&self, inputs: &VcaInputs<'_>, latent: Option<&Tensor>) -> Tensor {
        self.action_head.forward(&self.decode(inputs, latent))
    }

    /// [`Vca::forward`] and, with a handover head, the handover logits (B, K).
    pub fn forward_with_handover(
        &self,
        inputs: &VcaInputs<'_>,
        latent: Option<&Tensor>,
    ) -> (Tensor, Option<Tensor>) {
        let out = self.decode(inputs, latent);
        let handover = self
            .handover_head
            .as_ref()
            .map(|h| h.forward(&out).squeeze_dim(-1));
        (self.action_head.forward(&out), handover)
    }

    /// The decoder's output for the action queries, (B, K, D).
    fn decode(&self, inputs: &VcaInputs<'_>, latent: Option<&Tensor>) -> Tensor {
        let c = &self.config;
        let (b, device) = (inputs.proprio.size()[0], inputs.proprio.device());
        let kind = inputs.proprio.kind();
        let zeros;
        let latent = match latent {
            Some(l) => l,
            None => {
                zeros = Tensor::zeros([b, c.latent_dim], (kind, device));
                &zeros
            }
        };
        let mut tokens = vec![
            self.latent_proj.forward(latent).unsqueeze(1),
            self.proprio.forward(inputs.proprio).unsqueeze(1),
        ];
        let mut pos = vec![self.pos_1d.unsqueeze(0)];
        let mut view_pos = Vec::with_capacity(self.image_encoders.len());
        for (enc, img) in self.image_encoders.iter().zip(&inputs.images) {
            let f = enc.forward(img);
            let (_, _, h, w) = f.size4().expect("(B, D, h, w)");
            let p = sinusoidal_2d(h, w, c.dim_model, device).to_kind(kind);
            tokens.push(f.flatten(2, 3).transpose(1, 2));
            pos.push(p.shallow_clone());
            view_pos.push(p);
        }
        let masked_views = c
            .cameras
            .iter()
            .enumerate()
            .filter(|(_, cam)| cam.masked)
            .map(|(i, _)| i);
        for ((enc, mask), view) in self
            .mask_encoders
            .iter()
            .zip(&inputs.masks)
            .zip(masked_views)
        {
            let f = enc.forward(mask);
            tokens.push(f.flatten(2, 3).transpose(1, 2));
            // The mask shares its view's positional embeddings.
            pos.push(view_pos[view].shallow_clone());
        }
        let tokens = Tensor::cat(&tokens, 1);
        let pos = Tensor::cat(&pos, 1);
        let memory = self.encoder.forward(&tokens, Some(&pos));
        let queries = Tensor::zeros([b, c.chunk_size, c.dim_model], (kind, device));
        self.decoder.forward(
            &queries,
            &memory,
            Some(&self.decoder_pos_embed.unsqueeze(0)),
            Some(&pos),
        )
    }

    /// The training pass: the CVAE posterior of (proprio, `actions` (B, K, A) normalised,
    /// `is_pad` (B, K)), a reparameterised latent (noise from libtorch's generator), and the
    /// predicted chunk.
    pub fn forward_train(
        &self,
        inputs: &VcaInputs<'_>,
        actions: &Tensor,
        is_pad: &Tensor,
    ) -> TrainingOutput {
        let (mu, log_sigma_x2) = self.cvae.posterior(inputs.proprio, actions, is_pad);
        let z = &mu + (&log_sigma_x2 * 0.5).exp() * mu.randn_like();
        let (actions, handover_logits) = self.forward_with_handover(inputs, Some(&z));
        TrainingOutput {
            actions,
            handover_logits,
            mu,
            log_sigma_x2,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    fn inputs(c: &VcaConfig, b: i64) -> (Vec<Tensor>, Vec<Tensor>, Tensor) {
        let opts = (Kind::Float, Device::Cpu);
        let images = c
            .cameras
            .iter()
            .map(|cam| Tensor::randn([b, 3, cam.height, cam.width], opts))
            .collect();
        let masks = c
            .masked_cameras()
            .map(|cam| {
                Tensor::rand([b, 1, cam.height, cam.width], opts)
                    .ge(0.7)
                    .to_kind(Kind::Float)
            })
            .collect();
        (images, masks, Tensor::randn([b, c.proprio_dim], opts))
    }

    #[test]
    fn the_mask_changes_the_chunk_and_batch_elements_are_independent() {
        tch::manual_seed(1);
        let c = VcaConfig::named("vca-small").unwrap();
        let vs = nn::VarStore::new(Device::Cpu);
        let net = Vca::new(&vs.root(), &c);
        let (images, masks, proprio) = inputs(&c, 3);
        let run = |m: &Tensor| {
            tch::no_grad(|| {
                net.forward(
                    &VcaInputs {
                        images: images.iter().collect(),
                        masks: vec![m],
                        proprio: &proprio,
                    },
                    None,
                )
            })
        };
        let a = run(&masks[0]);
        assert_eq!(a.size(), [3, c.chunk_size, c.action_dim]);
        assert!(!a.allclose(&run(&(1.0 - &masks[0])), 1e-4, 1e-4, false));
        let one = tch::no_grad(|| {
            net.forward(
                &VcaInputs {
                    images: vec![&images[0].narrow(0, 2, 1)],
                    masks: vec![&masks[0].narrow(0, 2, 1)],
                    proprio: &proprio.narrow(0, 2, 1),
                },
                None,
            )
        });
        assert!(one.allclose(&a.narrow(0, 2, 1), 1e-5, 1e-5, false));
        let vars = vs.variables();
        for key in [
            "image_encoders.0.trunk.conv1.weight",
            "mask_encoders.0.trunk.conv1.weight",
            "proprio_encoder.2.weight",
            "pos_1d",
            "vae_encoder.layers.0.self_attn.in_proj_weight",
        ] {
            assert!(vars.contains_key(key), "{key}");
        }
        assert_eq!(vars["mask_encoders.0.trunk.conv1.weight"].size()[1], 1);
    }

    #[test]
    fn padded_actions_do_not_reach_the_posterior() {
        tch::manual_seed(2);
        let c = VcaConfig::named("vca-nomask-small").unwrap();
        let vs = nn::VarStore::new(Device::Cpu);
        let net = Vca::new(&vs.root(), &c);
        let (_, _, proprio) = inputs(&c, 2);
        let actions = Tensor::randn([2, c.chunk_size, c.action_dim], (Kind::Float, Device::Cpu));
        let is_pad = Tensor::zeros([2, c.chunk_size], (Kind::Bool, Device::Cpu));
        let _ = is_pad.narrow(1, 2, 2).fill_(1);
        let changed = actions.copy();
        let _ = changed.narrow(1, 2, 2).fill_(100.0);
        let (mu1, lv1) = tch::no_grad(|| net.cvae.posterior(&proprio, &actions, &is_pad));
        let (mu2, lv2) = tch::no_grad(|| net.cvae.posterior(&proprio, &changed, &is_pad));
        assert!(mu1.allclose(&mu2, 1e-5, 1e-5, false) && lv1.allclose(&lv2, 1e-5, 1e-5, false));
        let (mu3, _) =
            tch::no_grad(|| net.cvae.posterior(&proprio, &changed, &is_pad.zeros_like()));
        assert!(!mu1.allclose(&mu3, 1e-4, 1e-4, false));
    }
}
