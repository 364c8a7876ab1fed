//! Exact resume of a prior training run. Alone in its test binary: the
//! backend's seed is process-wide, and another test initialising a model at the
//! same time would draw from the same stream.

mod common;

#[test]
fn training_resumes_exactly_from_a_checkpoint() {
    use proximity3d_model::prior::trainer::{
        procedural_sources, sample_sets, train_prior, History,
    };
    use proximity3d_model::train::Monitor;
    let mut cfg = common::tiny_train_config(6);
    cfg.train.checkpoint_every = 3;
    cfg.train.val_every = 3;
    let src = procedural_sources(0, 3, 1, 32);
    let sets = sample_sets(&src, &cfg, 1).unwrap();
    let dir = std::env::temp_dir().join(format!("p3d-resume-{}", std::process::id()));
    let (a, b) = (dir.join("a"), dir.join("b"));
    let (_, full) = train_prior(&cfg, &sets, &sets[..1], &a, &mut ()).unwrap();
    struct StopAt(usize);
    impl Monitor<History> for StopAt {
        fn step(&mut self, h: &History) -> bool {
            h.step < self.0
        }
    }
    // Stops after step 4; the checkpoint holds step 3, so a resume redoes step 4.
    let (_, part) = train_prior(&cfg, &sets, &sets[..1], &b, &mut StopAt(4)).unwrap();
    assert_eq!(part.step, 4);
    let (_, resumed) = train_prior(&cfg, &sets, &sets[..1], &b, &mut ()).unwrap();
    assert_eq!(resumed.step, 6);
    assert_eq!(resumed.train.len(), 6);
    assert!(
        resumed == full,
        "resumed history differs:\n{:?}\n{:?}",
        resumed.train,
        full.train
    );
    let _ = std::fs::remove_dir_all(&dir);
}
