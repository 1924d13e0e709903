//! Each EfficientTAM component against the official module (efficient-track-anything 1.0)
//! built from the same random state dict, CPU float32: image encoder (tiny and Ti-512), prompt
//! encoder (points with all labels, boxes, masks), mask decoder (multimask and single with the
//! dynamic stability fallback), the SAM heads with the object pointer, the memory encoder
//! (binarised and sigmoid masks) and the memory attention (plain RoPE and both pooled
//! variants). Outputs agree within 1e-4 absolute + 1e-4 relative (see `assert_close`).
//!
//! The official `.pt` is converted by python/tools/convert-tracker-checkpoint and loaded
//! strictly; a checkpoint with a missing or an extra key must fail with both named.

mod tracker_common;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use tch::{Device, Kind, Tensor, nn};
use tracker_common::{assert_close, oracle, read};
use vca_ml_worker::tracker::checkpoint::{CheckpointError, load_tensors};
use vca_ml_worker::tracker::image_encoder::ImageFeatures;
use vca_ml_worker::tracker::{EfficientTam, TrackerConfig};

fn dir() -> Option<&'static Path> {
    static DIR: OnceLock<Option<PathBuf>> = OnceLock::new();
    DIR.get_or_init(|| oracle(&["parity"])).as_deref()
}

fn model(name: &str) -> Option<(EfficientTam, std::collections::HashMap<String, Tensor>)> {
    let d = dir()?.join(name);
    let config = TrackerConfig::by_name(name).expect("known config");
    let (_vs, m) =
        EfficientTam::load(&d.join("model.safetensors"), config, Device::Cpu).expect("strict load");
    let io = if d.join("io.safetensors").exists() {
        read(&d.join("io.safetensors"))
    } else {
        Default::default()
    };
    Some((m, io))
}

fn image_encoder(name: &str) {
    let Some((m, io)) = model(name) else { return };
    let _g = tch::no_grad_guard();
    let f = m.encode_image(&io["img.in"]);
    assert_close(
        &format!("{name} image features"),
        &f.features,
        &io["img.features"],
    );
    assert_close(&format!("{name} image pos"), &f.pos, &io["img.pos"]);
}

#[test]
fn image_encoder_tiny() {
    image_encoder("tiny");
}

#[test]
fn image_encoder_ti_512() {
    image_encoder("efficienttam_ti_512x512");
}

fn prompt_encoder(name: &str) {
    let Some((m, io)) = model(name) else { return };
    let _g = tch::no_grad_guard();
    let pe = &m.prompt_encoder;
    let pts = (&io["pe.coords"], &io["pe.labels"]);
    let (sp, de) = pe.forward(Some(pts), None, None);
    assert_close(
        &format!("{name} sparse (points)"),
        &sp,
        &io["pe.pts.sparse"],
    );
    assert_close(&format!("{name} dense (no mask)"), &de, &io["pe.pts.dense"]);
    let (sp, de) = pe.forward(Some(pts), Some(&io["pe.boxes"]), Some(&io["pe.masks"]));
    assert_close(
        &format!("{name} sparse (points, boxes)"),
        &sp,
        &io["pe.all.sparse"],
    );
    assert_close(&format!("{name} dense (mask)"), &de, &io["pe.all.dense"]);
    assert_close(
        &format!("{name} dense pe"),
        &pe.dense_pe(),
        &io["pe.dense_pe"],
    );
}

#[test]
fn prompt_encoder_tiny() {
    prompt_encoder("tiny");
}

#[test]
fn prompt_encoder_ti_512() {
    prompt_encoder("efficienttam_ti_512x512");
}

fn mask_decoder(name: &str) {
    let Some((m, io)) = model(name) else { return };
    let _g = tch::no_grad_guard();
    let pe = &m.prompt_encoder;
    let (sp, de) = pe.forward(
        Some((&io["pe.coords"], &io["pe.labels"])),
        Some(&io["pe.boxes"]),
        Some(&io["pe.masks"]),
    );
    for mm in [true, false] {
        let k = format!("md.{}", u8::from(mm));
        let o = m
            .mask_decoder
            .forward(&io["md.feats"], &pe.dense_pe(), &sp, &de, mm);
        assert_close(
            &format!("{name} {k} masks"),
            &o.masks,
            &io[&format!("{k}.masks")],
        );
        assert_close(&format!("{name} {k} iou"), &o.iou, &io[&format!("{k}.iou")]);
        assert_close(
            &format!("{name} {k} tokens"),
            &o.tokens,
            &io[&format!("{k}.tokens")],
        );
        assert_close(
            &format!("{name} {k} object score"),
            &o.object_score,
            &io[&format!("{k}.score")],
        );
    }
}

#[test]
fn mask_decoder_tiny() {
    mask_decoder("tiny");
}

#[test]
fn mask_decoder_ti_512() {
    mask_decoder("efficienttam_ti_512x512");
}

fn sam_heads(name: &str) {
    let Some((m, io)) = model(name) else { return };
    let _g = tch::no_grad_guard();
    let feats = &io["heads.feats"];
    let pts = (&io["heads.coords"], &io["heads.labels"]);
    for (tag, points, mm) in [
        ("p1", Some(pts), true),
        ("p0", None, true),
        ("p0s", None, false),
    ] {
        let o = m.forward_sam_heads(feats, points, None, mm);
        let r = |k: &str| &io[&format!("heads.{tag}.{k}")];
        assert_close(
            &format!("{name} {tag} low_res_multimasks"),
            &o.low_res_multimasks,
            r("low_res_multimasks"),
        );
        assert_close(&format!("{name} {tag} ious"), &o.ious, r("ious"));
        assert_close(
            &format!("{name} {tag} low_res_masks"),
            &o.low_res_masks,
            r("low_res_masks"),
        );
        assert_close(
            &format!("{name} {tag} high_res_masks"),
            &o.high_res_masks,
            r("high_res_masks"),
        );
        assert_close(&format!("{name} {tag} obj_ptr"), &o.obj_ptr, r("obj_ptr"));
        assert_close(
            &format!("{name} {tag} object score"),
            &o.object_score,
            r("object_score_logits"),
        );
    }
}

#[test]
fn sam_heads_tiny() {
    sam_heads("tiny");
}

#[test]
fn sam_heads_ti_512() {
    sam_heads("efficienttam_ti_512x512");
}

fn memory_encoder(name: &str) {
    let Some((m, io)) = model(name) else { return };
    let _g = tch::no_grad_guard();
    for (tag, from_pts) in [("pts", true), ("sig", false)] {
        let e = m.encode_memory(&io["me.pix"], &io["me.masks"], from_pts);
        assert_close(
            &format!("{name} memory {tag} features"),
            &e.features,
            &io[&format!("me.{tag}.features")],
        );
        assert_close(
            &format!("{name} memory {tag} pos"),
            &e.pos,
            &io[&format!("me.{tag}.pos")],
        );
    }
}

#[test]
fn memory_encoder_tiny() {
    memory_encoder("tiny");
}

#[test]
fn memory_encoder_ti_512() {
    memory_encoder("efficienttam_ti_512x512");
}

fn memory_attention(name: &str) {
    let Some(d) = dir() else { return };
    let Some((m, _)) = model(name) else { return };
    let io = read(&d.join(name).join("io_ma.safetensors"));
    let _g = tch::no_grad_guard();
    let n_ptr = io["ma.n_ptr"].int64_value(&[0]);
    let side = m.config().feat_size();
    let hw = side * side;
    let to_image = |t: &Tensor| {
        let b = t.size()[0];
        t.permute([0, 2, 1]).reshape([b, -1, side, side])
    };
    let image = ImageFeatures {
        features: to_image(&io["ma.curr"]),
        pos: to_image(&io["ma.curr_pos"]),
        high_res: Vec::new(),
    };
    let y = m.condition_on_memory(
        &image,
        Some((&io["ma.memory"], &io["ma.memory_pos"], n_ptr)),
    );
    assert_close(
        &format!("{name} memory attention"),
        &y,
        &to_image(&io["ma.out"]),
    );
    let mem0 = io["ma.memory"].narrow(1, 0, 3 * hw);
    let pos0 = io["ma.memory_pos"].narrow(1, 0, 3 * hw);
    let y0 = m.condition_on_memory(&image, Some((&mem0, &pos0, 0)));
    assert_close(
        &format!("{name} memory attention, no pointers"),
        &y0,
        &to_image(&io["ma.out0"]),
    );
}

#[test]
fn memory_attention_tiny() {
    memory_attention("tiny");
}

#[test]
fn memory_attention_tiny_efficient1() {
    memory_attention("tiny_1");
}

#[test]
fn memory_attention_tiny_efficient2() {
    memory_attention("tiny_2");
}

#[test]
fn memory_attention_ti_512() {
    memory_attention("efficienttam_ti_512x512");
}

#[test]
fn memory_attention_ti_512_efficient1() {
    memory_attention("efficienttam_ti_512x512_1");
}

/// The loader is strict: one key dropped and one added are both named in the error; a wrong
/// shape is named too.
#[test]
fn checkpoint_keys_are_strict() {
    let Some(d) = dir() else { return };
    let tensors = Tensor::read_safetensors(d.join("tiny/model.safetensors")).unwrap();
    let vs = nn::VarStore::new(Device::Cpu);
    let _m = EfficientTam::new(&vs, TrackerConfig::tiny()).unwrap();
    assert_eq!(
        vs.variables().len(),
        tensors.len(),
        "one variable per official key"
    );
    let mut broken: Vec<(String, Tensor)> = tensors
        .iter()
        .filter(|(k, _)| k != "no_obj_ptr")
        .map(|(k, t)| (k.clone(), t.shallow_clone()))
        .collect();
    broken.push((
        "extra.weight".into(),
        Tensor::zeros([1], (Kind::Float, Device::Cpu)),
    ));
    match load_tensors(&vs, broken) {
        Err(CheckpointError::Keys {
            missing,
            unexpected,
        }) => {
            assert_eq!(missing, vec!["no_obj_ptr".to_string()]);
            assert_eq!(unexpected, vec!["extra.weight".to_string()]);
        }
        other => panic!("expected a key error, got {other:?}"),
    }
    let reshaped: Vec<(String, Tensor)> = tensors
        .iter()
        .map(|(k, t)| {
            (
                k.clone(),
                if k == "no_obj_ptr" {
                    t.reshape([-1, 1])
                } else {
                    t.shallow_clone()
                },
            )
        })
        .collect();
    assert!(
        matches!(load_tensors(&vs, reshaped), Err(CheckpointError::Shape { key, .. }) if key == "no_obj_ptr")
    );
    // A 512 checkpoint does not load into the tiny network.
    let other =
        Tensor::read_safetensors(d.join("efficienttam_ti_512x512/model.safetensors")).unwrap();
    assert!(load_tensors(&vs, other).is_err());
}
