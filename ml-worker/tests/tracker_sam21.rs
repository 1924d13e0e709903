//! SAM 2.1 (Hiera) against the official sam2 1.1.0 models built by its own builder from the
//! official hydra configs, random weights saved in the official `.pt` layout and converted
//! (python/crosscheck/tracker_sam21.py), CPU float32, Hiera-T at 256x256 (the official model
//! accepts `++model.image_size`; 256 keeps CI time low and still pads the windows of stages 2
//! and 3): the Hiera trunk's four stage outputs, the FPN neck's three kept levels and their
//! position encodings, `forward_image`'s `conv_s0` / `conv_s1`, the SAM heads with
//! high-resolution features (points and no points, multimask and single with the stability
//! fallback), the memory encoder with `no_obj_embed_spatial`, the pointers' temporal
//! encodings; then a 16-frame stream (at 128x128) against the official video predictor; and the key names
//! and shapes of Hiera-T/S/B+/L at 1024 against the official state dicts.
//! Outputs agree within 1e-4 absolute + 1e-4 relative (see `assert_close`).

mod tracker_common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use tch::{Device, Tensor, nn};
use tracker_common::{assert_close, assert_stream_matches, oracle_script, read};
use vca_ml_worker::tracker::image_encoder::ImageEncoder;
use vca_ml_worker::tracker::{EfficientTam, TrackerConfig};

const NAME: &str = "sam2.1_hiera_t";

fn config() -> TrackerConfig {
    TrackerConfig::by_name(NAME)
        .expect("known config")
        .with_image_size(256)
}

fn dir() -> Option<&'static Path> {
    static DIR: OnceLock<Option<PathBuf>> = OnceLock::new();
    DIR.get_or_init(|| oracle_script("tracker_sam21.py", &["parity"]))
        .as_deref()
}

fn model() -> Option<(EfficientTam, std::collections::HashMap<String, Tensor>)> {
    let d = dir()?.join(NAME);
    let (_vs, m) = EfficientTam::load(&d.join("model.safetensors"), config(), Device::Cpu)
        .expect("strict load of the official state dict");
    Some((m, read(&d.join("io.safetensors"))))
}

#[test]
fn hiera_trunk_and_fpn_neck() {
    let Some((m, io)) = model() else { return };
    let _g = tch::no_grad_guard();
    let img = &io["img.in"];
    let ImageEncoder::Hiera(enc) = &m.image_encoder else {
        panic!("a Hiera encoder")
    };
    for (i, t) in enc.trunk.forward(img).iter().enumerate() {
        assert_close(&format!("trunk stage {i}"), t, &io[&format!("trunk.{i}")]);
    }
    for (i, (f, p)) in enc.forward(img).iter().enumerate() {
        assert_close(&format!("fpn level {i}"), f, &io[&format!("img.fpn.{i}")]);
        assert_close(
            &format!("fpn level {i} pos"),
            p,
            &io[&format!("img.fpn_pos.{i}")],
        );
    }
    let f = m.encode_image(img);
    assert_close("vision_features", &f.features, &io["img.features"]);
    assert_close("vision_pos_enc", &f.pos, &io["img.pos"]);
    assert_close("conv_s0(level 0)", &f.high_res[0], &io["img.hr.0"]);
    assert_close("conv_s1(level 1)", &f.high_res[1], &io["img.hr.1"]);
}

#[test]
fn sam_heads_with_high_res_features() {
    let Some((m, io)) = model() else { return };
    let _g = tch::no_grad_guard();
    let feats = &io["heads.feats"];
    let hr = [
        io["heads.hr0"].shallow_clone(),
        io["heads.hr1"].shallow_clone(),
    ];
    let pts = (&io["heads.coords"], &io["heads.labels"]);
    for (tag, points, mm) in [
        ("p1", Some(pts), true),
        ("p0", None, true),
        ("p0s", None, false),
    ] {
        let o = m.forward_sam_heads_hr(feats, &hr, points, None, mm);
        let r = |k: &str| &io[&format!("heads.{tag}.{k}")];
        assert_close(
            &format!("{tag} low_res_multimasks"),
            &o.low_res_multimasks,
            r("low_res_multimasks"),
        );
        assert_close(&format!("{tag} ious"), &o.ious, r("ious"));
        assert_close(
            &format!("{tag} low_res_masks"),
            &o.low_res_masks,
            r("low_res_masks"),
        );
        assert_close(
            &format!("{tag} high_res_masks"),
            &o.high_res_masks,
            r("high_res_masks"),
        );
        assert_close(&format!("{tag} obj_ptr"), &o.obj_ptr, r("obj_ptr"));
        assert_close(
            &format!("{tag} object score"),
            &o.object_score,
            r("object_score_logits"),
        );
    }
}

#[test]
fn memory_encoder_with_no_obj_embed_spatial() {
    let Some((m, io)) = model() else { return };
    let _g = tch::no_grad_guard();
    for (tag, from_pts) in [("pts", true), ("sig", false)] {
        let e = m.encode_memory_scored(&io["me.pix"], &io["me.masks"], from_pts, &io["me.score"]);
        assert_close(
            &format!("memory {tag} features"),
            &e.features,
            &io[&format!("me.{tag}.features")],
        );
        assert_close(
            &format!("memory {tag} pos"),
            &e.pos,
            &io[&format!("me.{tag}.pos")],
        );
    }
    // The absent object's memory differs from the plain encoding by the embedding.
    let plain = m.encode_memory(&io["me.pix"], &io["me.masks"], false);
    let scored = m.encode_memory_scored(&io["me.pix"], &io["me.masks"], false, &io["me.score"]);
    assert!(plain.features.get(0).equal(&scored.features.get(0)));
    assert!(!plain.features.get(1).equal(&scored.features.get(1)));
}

#[test]
fn object_pointer_temporal_encoding() {
    let Some((m, io)) = model() else { return };
    let _g = tch::no_grad_guard();
    let rel: Vec<i64> = Vec::<i64>::try_from(&io["ptr.rel"]).unwrap();
    let c = m.config().hidden_dim;
    let mem = m.config().mem_dim;
    let ours = m.pointer_pos(&rel, 2);
    assert_eq!(ours.size(), [2, rel.len() as i64 * (c / mem), mem]);
    // Token k of pointer p carries the pointer's encoding (repeat_interleave).
    let theirs = io["ptr.pos"].repeat_interleave_self_int(c / mem, Some(0), None);
    assert_close("pointer tpos", &ours.get(1), &theirs);
}

/// A 16-frame stream at 128x128 (the shortest video whose official pointer window is the full
/// 16; 128 keeps the test within a minute), one click at frame 0, one class: the official
/// `SAM2VideoPredictor`
/// (`add_new_points_or_box`, `propagate_in_video`) and ours give the same per-frame logits
/// (1e-4 abs + rel) and masks (IoU > 0.99 over pixels with |logit| > 1e-3), as the EfficientTAM
/// stream parity (`tracker_stream.rs`).
#[test]
fn stream_matches_official_video_predictor() {
    let Some(dir) = oracle_script("tracker_sam21.py", &["stream", "16"]) else {
        return;
    };
    let d = dir.join(NAME);
    let (_vs, model) = EfficientTam::load(
        &d.join("model.safetensors"),
        config().with_image_size(128),
        Device::Cpu,
    )
    .expect("strict load");
    let io = read(&d.join("stream.safetensors"));
    let worst_iou = assert_stream_matches(model, &io);
    eprintln!("worst IoU over the stream: {worst_iou:.5}");
}

/// Every official key of Hiera-T/S/B+/L (at 1024, the released size) is a variable of ours
/// with the official shape, and nothing else (the official `sam2.1_hiera_*.pt` state dicts
/// have exactly these keys). No weights: the oracle writes key -> shape only.
#[test]
fn key_names_and_shapes_of_all_sizes() {
    let Some(d) = oracle_script("tracker_sam21.py", &["keys"]) else {
        return;
    };
    let text = std::fs::read_to_string(d.join("keys.json")).unwrap();
    let official: BTreeMap<String, BTreeMap<String, Vec<i64>>> =
        serde_json::from_str(&text).unwrap();
    for name in [
        "sam2.1_hiera_t",
        "sam2.1_hiera_s",
        "sam2.1_hiera_b+",
        "sam2.1_hiera_l",
    ] {
        let vs = nn::VarStore::new(Device::Cpu);
        let _m = EfficientTam::new(&vs, TrackerConfig::by_name(name).unwrap()).unwrap();
        let ours: BTreeMap<String, Vec<i64>> = vs
            .variables()
            .into_iter()
            .map(|(k, t)| (k, t.size()))
            .collect();
        let theirs = &official[name];
        let missing: Vec<&String> = theirs.keys().filter(|k| !ours.contains_key(*k)).collect();
        let extra: Vec<&String> = ours.keys().filter(|k| !theirs.contains_key(*k)).collect();
        assert!(
            missing.is_empty() && extra.is_empty(),
            "{name}: official keys we lack {missing:?}, keys of ours not official {extra:?}"
        );
        for (k, shape) in theirs {
            assert_eq!(&ours[k], shape, "{name}: {k}");
        }
        eprintln!("{name}: {} keys match", ours.len());
    }
}
