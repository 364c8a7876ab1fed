//! One-step distillation: a student learns the fields a tiny teacher's DDIM
//! sampler draws, its loss drops, its one-step draws follow the teacher's, the
//! teacher's draws are kept for a resume, and an ε-prediction student is refused.

mod common;

use common::surrogate::{scratch, synthetic, tiny_config};

use burn::prelude::*;
use proximity3d_model::recon::net::SensorInputs;
use proximity3d_model::surrogate::distill::{distill_surrogate, Teacher};
use proximity3d_model::surrogate::sample::sample_standardised;
use proximity3d_model::surrogate::trainer::field_agreement;
use proximity3d_model::surrogate::{train_surrogate, Sampler};

#[test]
fn a_student_learns_the_teachers_draws_in_one_step() {
    let sensor = common::sensor();
    let train: Vec<_> = (0..4).map(|i| synthetic(&sensor, 64, i)).collect();
    let val = vec![synthetic(&sensor, 48, 99)];
    let tdir = scratch("distill-teacher");
    let (teacher, _, scales) = train_surrogate(
        &tiny_config(200),
        &train,
        &val,
        &sensor,
        None,
        &tdir,
        &mut (),
    )
    .unwrap();
    let weights = tdir.join("teacher.safetensors");
    proximity3d_model::store::save(&teacher, &weights).unwrap();
    let teacher =
        proximity3d_model::store::load_into(tiny_config(1).net.init(&Device::flex()), &weights)
            .unwrap();
    let t = Teacher {
        net: &teacher,
        weights: &weights,
        sha256: "tiny",
        scales: scales.clone(),
        sampler: Sampler::Ddim { steps: 8 },
    };
    let mut cfg = tiny_config(150);
    cfg.net.v_prediction = true;
    cfg.train.lr = 1e-3;
    cfg.train.val_every = 150;
    let dir = scratch("distill-student");
    let mut ticks = Vec::new();
    let (student, hist, kept) = distill_surrogate(
        &cfg,
        &train,
        &val,
        &sensor,
        &t,
        &dir,
        &mut (),
        &mut |done, total| ticks.push((done, total)),
    )
    .unwrap();
    assert_eq!(kept, scales);
    assert_eq!(ticks.last(), Some(&(256, 256)));
    let early: f32 = hist.train[..10].iter().map(|s| s.loss).sum::<f32>() / 10.0;
    let late: f32 = hist.train[140..].iter().map(|s| s.loss).sum::<f32>() / 10.0;
    assert!(late < 0.5 * early, "loss {early} → {late}");

    // On the val conditions, the student's one-step draws are close to the
    // teacher's eight-step ones from the same noise.
    let n = sensor.len();
    let mut g: Vec<f32> = val[0].prior.iter().flatten().copied().collect();
    scales.prior.apply(&mut g);
    let inputs = SensorInputs::new(&sensor, cfg.net.position_scale, &Device::flex());
    let (lo, hi) = scales.field_bounds();
    let draw =
        |net, sampler| sample_standardised(net, &g, n, &sampler, 3, 0, Some((&lo, &hi)), &inputs);
    let plain = proximity3d_model::store::load_into(cfg.net.init(&Device::flex()), &{
        let p = dir.join("student.safetensors");
        proximity3d_model::store::save(&student, &p).unwrap();
        p
    })
    .unwrap();
    let (s1, t8) = (
        draw(&plain, Sampler::Ddim { steps: 1 }),
        draw(&teacher, Sampler::Ddim { steps: 8 }),
    );
    let (_, r) = field_agreement(&s1, &t8, n);
    assert!(r > 0.9, "one-step student against the teacher: r = {r}");
    let v = hist.val.last().unwrap();
    assert!(v.pearson > 0.8, "{v:?}");

    // A rerun finds the teacher's draws kept and the run finished.
    ticks.clear();
    let (_, again, _) = distill_surrogate(
        &cfg,
        &train,
        &val,
        &sensor,
        &t,
        &dir,
        &mut (),
        &mut |done, total| ticks.push((done, total)),
    )
    .unwrap();
    assert!(ticks.is_empty(), "the targets were computed again");
    assert_eq!(again.train, hist.train);

    // The student must predict v.
    cfg.net.v_prediction = false;
    let e = distill_surrogate(
        &cfg,
        &train,
        &val,
        &sensor,
        &t,
        &scratch("distill-eps"),
        &mut (),
        &mut |_, _| {},
    )
    .err()
    .unwrap();
    assert!(e.to_string().contains("v_prediction"), "{e}");
    let _ = std::fs::remove_dir_all(&tdir);
    let _ = std::fs::remove_dir_all(&dir);
}
