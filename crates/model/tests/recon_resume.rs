//! Exact resume of a reconstructor training run (alone in its binary: the
//! backend's seed is process-wide).

mod common;

use proximity3d_geometry::procedural::Family;
use proximity3d_model::recon::trainer::{
    frozen_prior, train_recon, ReconHistory, TrainReconConfig,
};
use proximity3d_model::train::Monitor;

struct StopAt(usize);

impl Monitor<ReconHistory> for StopAt {
    fn step(&mut self, h: &ReconHistory) -> bool {
        h.step < self.0
    }
}

#[test]
fn training_resumes_exactly_from_a_checkpoint() {
    let dir = std::env::temp_dir().join(format!("p3d-recon-resume-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let prior = common::tiny_prior(&dir.join("prior"));
    let objs = common::objects(&prior, &[Family::Box, Family::Cone, Family::Torus], 16);
    let sensor = common::sensor();
    let frozen = frozen_prior(&dir.join("prior"), &prior).unwrap();
    let mut cfg = common::tiny_config(8);
    cfg.train.checkpoint_every = 4;
    cfg.train.val_every = 4;
    let (train, val) = objs.split_at(2);
    let train_as = |cfg: &TrainReconConfig, out: &str, stop: &mut dyn Monitor<ReconHistory>| {
        train_recon(
            cfg,
            train,
            val,
            &sensor,
            &frozen,
            &prior.file.grid,
            &dir.join(out),
            stop,
        )
        .unwrap()
    };
    let run = |out: &str, stop: &mut dyn Monitor<ReconHistory>| train_as(&cfg, out, stop).1;
    let whole = run("a", &mut ());
    // Stopped after step 6: the checkpoint holds step 4; the rerun goes on from it.
    let partial = run("b", &mut StopAt(6));
    assert_eq!(partial.step, 6);
    let resumed = run("b", &mut ());
    assert_eq!(whole.train.len(), 8);
    assert_eq!(
        resumed.train, whole.train,
        "the loss history differs after resuming"
    );
    assert_eq!(resumed.val, whole.val);
    assert_eq!(resumed.best, whole.best);
    // The best weights are the same tensors (the file's header order may differ).
    let wa = std::fs::read(dir.join("a/best/weights.safetensors")).unwrap();
    let wb = std::fs::read(dir.join("b/best/weights.safetensors")).unwrap();
    let (ta, tb) = (
        safetensors::SafeTensors::deserialize(&wa).unwrap(),
        safetensors::SafeTensors::deserialize(&wb).unwrap(),
    );
    let mut names = ta.names();
    names.sort();
    assert!(!names.is_empty());
    for n in names {
        assert!(
            ta.tensor(n).unwrap().data() == tb.tensor(n).unwrap().data(),
            "{n} differs"
        );
    }

    // With the weights' moving average: the same exact resume (the checkpoint
    // keeps it), and validation and best/ use the average, not the last weights.
    let mut cfg = cfg.clone();
    cfg.train.ema = 0.75;
    cfg.train.val_every = 8;
    let run = |out: &str, stop: &mut dyn Monitor<ReconHistory>| train_as(&cfg, out, stop);
    let (last, whole_ema) = run("c", &mut ());
    let partial = run("d", &mut StopAt(6)).1;
    assert_eq!(partial.step, 6);
    assert!(dir.join("d/checkpoint/ema.bpk").exists());
    let resumed = run("d", &mut ()).1;
    assert_eq!(resumed.train, whole_ema.train);
    assert_eq!(resumed.val, whole_ema.val);
    assert_eq!(resumed.best, whole_ema.best);
    assert_eq!(whole_ema.best.map(|b| b.0), Some(8));
    // Bit for bit: the tensors' values as their bit patterns.
    let host = |p: &std::path::Path| {
        common::tensors(p)
            .into_iter()
            .map(|(n, v)| (n, v.iter().map(|x| x.to_bits()).collect::<Vec<_>>()))
            .collect::<Vec<_>>()
    };
    let best = host(&dir.join("c/best/weights.safetensors"));
    assert_eq!(best, host(&dir.join("d/best/weights.safetensors")));
    // best/ (validated at the last step) is the average the run returns, and
    // not the last step's weights.
    let save = |net: &proximity3d_model::recon::ReconNet, name: &str| {
        let p = dir.join(name);
        proximity3d_model::store::save(net, &p).unwrap();
        host(&p)
    };
    assert_eq!(save(&last, "returned.safetensors"), best);
    let ckpt = dir.join("c/checkpoint");
    let online = proximity3d_model::train::checkpoint_model(
        cfg.net.init(&burn::prelude::Device::flex()),
        &ckpt,
    )
    .unwrap();
    assert_ne!(save(&online, "online.safetensors"), best);
    let _ = std::fs::remove_dir_all(&dir);
}
