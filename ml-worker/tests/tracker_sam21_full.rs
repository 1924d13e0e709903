//! The slow tier (`VCA_SLOW=1`, run by `scripts/test --slow`): SAM 2.1 Hiera-S, B+ and L at
//! their released 1024x1024 input against the official sam2 1.1.0 models built by its own
//! builder from the official hydra configs, random weights in the official `.pt` layout
//! converted by the same tool (python/crosscheck/tracker_sam21.py `parity DIR NAME 1024`):
//! the Hiera trunk's four stage outputs, the FPN neck's levels and position encodings,
//! `conv_s0` / `conv_s1`, the SAM heads with high-resolution features (points / no points,
//! multimask / single with the stability fallback), the memory encoder with
//! `no_obj_embed_spatial`, and the pointers' temporal encodings; within 1e-4 absolute + 1e-4
//! relative. The CI tier checks Hiera-T at 256 the same way (tracker_sam21.rs); these sizes
//! add B+/L's 14x14 background embedding, L's 16/8 windows and the full-size windows.

mod tracker_common;

use tch::Device;
use tracker_common::{assert_close, oracle_script, read};
use vca_ml_worker::tracker::image_encoder::ImageEncoder;
use vca_ml_worker::tracker::{EfficientTam, TrackerConfig};

fn check(name: &str) {
    if std::env::var_os("VCA_SLOW").is_none_or(|v| v != "1") {
        eprintln!("VCA_SLOW is not 1: skipping the full-size {name} parity (slow tier)");
        return;
    }
    let Some(dir) = oracle_script("tracker_sam21.py", &["parity", name, "1024"]) else {
        return;
    };
    let d = dir.join(name);
    let config = TrackerConfig::by_name(name).expect("known config");
    assert_eq!(config.image_size, 1024);
    let (_vs, m) = EfficientTam::load(&d.join("model.safetensors"), config, Device::Cpu)
        .expect("strict load of the official state dict");
    let io = read(&d.join("io.safetensors"));
    let _g = tch::no_grad_guard();

    let img = &io["img.in"];
    let ImageEncoder::Hiera(enc) = &m.image_encoder else {
        panic!("a Hiera encoder")
    };
    for (i, t) in enc.trunk.forward(img).iter().enumerate() {
        assert_close(
            &format!("{name} trunk stage {i}"),
            t,
            &io[&format!("trunk.{i}")],
        );
    }
    for (i, (f, p)) in enc.forward(img).iter().enumerate() {
        assert_close(
            &format!("{name} fpn level {i}"),
            f,
            &io[&format!("img.fpn.{i}")],
        );
        let pos = &io[&format!("img.fpn_pos.{i}")];
        assert_close(&format!("{name} fpn level {i} pos"), p, pos);
    }
    let f = m.encode_image(img);
    assert_close(
        &format!("{name} vision_features"),
        &f.features,
        &io["img.features"],
    );
    assert_close(&format!("{name} vision_pos_enc"), &f.pos, &io["img.pos"]);
    assert_close(&format!("{name} conv_s0"), &f.high_res[0], &io["img.hr.0"]);
    assert_close(&format!("{name} conv_s1"), &f.high_res[1], &io["img.hr.1"]);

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
        let o = m.forward_sam_heads_hr(&io["heads.feats"], &hr, points, None, mm);
        for (k, ours) in [
            ("low_res_multimasks", &o.low_res_multimasks),
            ("ious", &o.ious),
            ("low_res_masks", &o.low_res_masks),
            ("high_res_masks", &o.high_res_masks),
            ("obj_ptr", &o.obj_ptr),
            ("object_score_logits", &o.object_score),
        ] {
            assert_close(
                &format!("{name} heads {tag} {k}"),
                ours,
                &io[&format!("heads.{tag}.{k}")],
            );
        }
    }

    for (tag, from_pts) in [("pts", true), ("sig", false)] {
        let e = m.encode_memory_scored(&io["me.pix"], &io["me.masks"], from_pts, &io["me.score"]);
        let features = &io[&format!("me.{tag}.features")];
        assert_close(
            &format!("{name} memory {tag} features"),
            &e.features,
            features,
        );
        assert_close(
            &format!("{name} memory {tag} pos"),
            &e.pos,
            &io[&format!("me.{tag}.pos")],
        );
    }

    let rel: Vec<i64> = Vec::<i64>::try_from(&io["ptr.rel"]).unwrap();
    let (c, mem) = (m.config().hidden_dim, m.config().mem_dim);
    let theirs = io["ptr.pos"].repeat_interleave_self_int(c / mem, Some(0), None);
    assert_close(
        &format!("{name} pointer tpos"),
        &m.pointer_pos(&rel, 1).get(0),
        &theirs,
    );
}

#[test]
fn hiera_s_at_1024() {
    check("sam2.1_hiera_s");
}

#[test]
fn hiera_b_plus_at_1024() {
    check("sam2.1_hiera_b+");
}

#[test]
fn hiera_l_at_1024() {
    check("sam2.1_hiera_l");
}
