//! The surrogate's training resumes exactly (its own binary: burn's seeded
//! initialisation is process-wide, and tests in one binary run in parallel).

mod common;

use common::surrogate::{scratch, synthetic, tiny_config};
use proximity3d_model::surrogate::train_surrogate;
use proximity3d_model::surrogate::trainer::SurrogateHistory;
use proximity3d_model::train::Monitor;

#[test]
fn a_resumed_run_is_the_run_never_stopped() {
    let sensor = common::sensor();
    let train: Vec<_> = (0..2).map(|i| synthetic(&sensor, 32, i)).collect();
    let val = vec![synthetic(&sensor, 16, 9)];
    let whole = scratch("whole");
    let cfg = tiny_config(20);
    let (_, h_whole, _) =
        train_surrogate(&cfg, &train, &val, &sensor, None, &whole, &mut ()).unwrap();
    // Stop after 10 steps (the checkpoint), then resume.
    struct StopAt(usize);
    impl Monitor<SurrogateHistory> for StopAt {
        fn step(&mut self, h: &SurrogateHistory) -> bool {
            h.step < self.0
        }
    }
    let split = scratch("split");
    train_surrogate(&cfg, &train, &val, &sensor, None, &split, &mut StopAt(10)).unwrap();
    let (_, h_split, _) =
        train_surrogate(&cfg, &train, &val, &sensor, None, &split, &mut ()).unwrap();
    assert_eq!(h_whole, h_split);
    let _ = std::fs::remove_dir_all(&whole);
    let _ = std::fs::remove_dir_all(&split);

    // With the weights' moving average: the same exact resume (the checkpoint
    // keeps the average), and the run returns and validates the average.
    let mut cfg = cfg;
    cfg.train.ema = 0.8;
    let whole = scratch("whole-ema");
    let (net, h_whole, _) =
        train_surrogate(&cfg, &train, &val, &sensor, None, &whole, &mut ()).unwrap();
    let split = scratch("split-ema");
    train_surrogate(&cfg, &train, &val, &sensor, None, &split, &mut StopAt(10)).unwrap();
    assert!(split.join("checkpoint/ema.bpk").exists());
    let (net2, h_split, _) =
        train_surrogate(&cfg, &train, &val, &sensor, None, &split, &mut ()).unwrap();
    assert_eq!(h_whole, h_split);
    let bytes = |n: &proximity3d_model::surrogate::SurrogateNet, p: std::path::PathBuf| {
        proximity3d_model::store::save(n, &p).unwrap();
        std::fs::read(p).unwrap()
    };
    let returned = bytes(&net, whole.join("returned.safetensors"));
    assert_eq!(returned, bytes(&net2, split.join("returned.safetensors")));
    let online = proximity3d_model::train::checkpoint_model(
        cfg.net.init(&burn::prelude::Device::flex()),
        &whole.join("checkpoint"),
    )
    .unwrap();
    assert_ne!(returned, bytes(&online, whole.join("online.safetensors")));
    let _ = std::fs::remove_dir_all(&whole);
    let _ = std::fs::remove_dir_all(&split);
}
