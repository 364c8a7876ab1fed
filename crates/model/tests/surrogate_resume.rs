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
}
