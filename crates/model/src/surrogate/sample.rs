//! Drawing fields from the surrogate: the reverse process from pure noise to C,
//! conditioned on g, with either sampler of `schedule`.
//!
//! The noise of view i (its start x_T and every step's fresh z) comes from its own
//! generator, seeded by (seed, i), so a view's field does not depend on the batch
//! it was drawn in nor on the thread count.

use burn::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::net::SurrogateNet;
use super::schedule::{Sampler, Schedule, Update};
use crate::recon::net::SensorInputs;

/// Views denoised together (one forward pass each step), the batches side by
/// side on the thread pool. Against one batch of 512 on two threads, batches of
/// 64 made the one-step student's 512 views about 1.4× faster, and running them
/// side by side 1.6× more (interleaved runs; BENCHMARKS.md).
const BATCH: usize = 64;

/// A standard normal draw in f32 ([`proximity3d_sim::perturb::normal`]).
pub fn normal(rng: &mut ChaCha8Rng) -> f32 {
    proximity3d_sim::perturb::normal(rng) as f32
}

/// The generator of view `index` under `seed`.
pub fn view_rng(seed: u64, index: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed ^ index.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

/// x_0 (standardised) for the standardised conditions `g` [V · N] of views
/// `first .. first + V` under `seed`: `sampler`'s reverse process, in batches of
/// [`BATCH`] views, with x̂_0 clipped per channel to `bounds` (lowest, highest)
/// when given. Call it with a network on a plain (non-autodiff) device, or one
/// that records no graph.
#[allow(clippy::too_many_arguments)]
pub fn sample_standardised(
    net: &SurrogateNet,
    g: &[f32],
    channels: usize,
    sampler: &Sampler,
    seed: u64,
    first: u64,
    bounds: Option<(&[f32], &[f32])>,
    sensor: &SensorInputs,
) -> Vec<f32> {
    let plan = sampler.plan(&Schedule::cosine(net.diffusion_steps()));
    let n = channels.max(1);
    let views = g.len() / n;
    // The batches are independent (each view has its own generator), so they
    // run side by side; their order in the output is kept.
    let starts: Vec<usize> = (0..views).step_by(BATCH).collect();
    let batches: Vec<Vec<f32>> = starts
        .par_iter()
        .map(|&start| {
            let v = BATCH.min(views - start);
            let g = &g[start * n..(start + v) * n];
            draw_batch(net, g, n, &plan, seed, first + start as u64, bounds, sensor)
        })
        .collect();
    batches.concat()
}

/// One batch of [`sample_standardised`]: the views `first ..` whose
/// conditions are `g` [v · n], denoised together along `plan`.
#[allow(clippy::too_many_arguments)]
fn draw_batch(
    net: &SurrogateNet,
    g: &[f32],
    n: usize,
    plan: &[(usize, Update)],
    seed: u64,
    first: u64,
    bounds: Option<(&[f32], &[f32])>,
    sensor: &SensorInputs,
) -> Vec<f32> {
    let v = g.len() / n;
    let v_pred = net.predicts_v();
    let device = sensor.chi.device();
    let mut rngs: Vec<ChaCha8Rng> = (0..v).map(|i| view_rng(seed, first + i as u64)).collect();
    let mut x: Vec<f32> = rngs
        .iter_mut()
        .flat_map(|r| (0..n).map(|_| normal(r)).collect::<Vec<_>>())
        .collect();
    let cond = Tensor::<2>::from_data(TensorData::new(g.to_vec(), [v, n]), &device);
    for &(t, up) in plan {
        let xt = Tensor::<2>::from_data(TensorData::new(x.clone(), [v, n]), &device);
        let eps = crate::host::host_f32(
            net.forward(xt, cond.clone(), &vec![t; v], sensor)
                .into_data(),
        );
        for (i, r) in rngs.iter_mut().enumerate() {
            for j in 0..n {
                let k = i * n + j;
                let (xk, ek) = (x[k] as f64, eps[k] as f64);
                let mut x0 = if v_pred {
                    up.x0_from_v(xk, ek)
                } else {
                    up.x0(xk, ek)
                };
                if let Some((lo, hi)) = bounds {
                    x0 = x0.clamp(lo[j] as f64, hi[j] as f64);
                }
                let z = if up.sigma > 0.0 {
                    normal(r) as f64
                } else {
                    0.0
                };
                x[k] = up.prev(xk, x0, z) as f32;
            }
        }
    }
    x
}
