//! What the prior's and the reconstructor's training share: global
//! gradient-norm clipping, the warm-up + cosine schedule, and exact-resume
//! checkpoints.

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::prelude::*;

struct SquaredNorm<'a> {
    grads: &'a GradientsParams,
    sum: f64,
}

impl ModuleVisitor for SquaredNorm<'_> {
    fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.get::<D>(p.id) {
            self.sum += (g.clone() * g).sum().into_scalar::<f32>() as f64;
        }
    }
}

struct Scale<'a> {
    grads: &'a mut GradientsParams,
    factor: f64,
}

impl ModuleVisitor for Scale<'_> {
    fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.remove::<D>(p.id) {
            self.grads.register::<D>(p.id, g.mul_scalar(self.factor));
        }
    }
}

/// Clips the gradients of all parameters together to a global L2 norm of at most
/// `max_norm` (burn's own clipping works per tensor). Returns the norm before.
pub fn clip_global_norm<M: Module>(module: &M, grads: &mut GradientsParams, max_norm: f64) -> f64 {
    let mut v = SquaredNorm { grads, sum: 0.0 };
    module.visit(&mut v);
    let norm = v.sum.sqrt();
    if norm > max_norm && norm > 0.0 {
        let mut s = Scale {
            grads,
            factor: max_norm / norm,
        };
        module.visit(&mut s);
    }
    norm
}

/// Linear warm-up over `warmup` steps, then cosine decay to `floor` · peak at `total`.
pub fn learning_rate(step: usize, peak: f64, warmup: usize, total: usize, floor: f64) -> f64 {
    if step < warmup {
        return peak * (step + 1) as f64 / warmup as f64;
    }
    let t = ((step - warmup) as f64 / (total.saturating_sub(warmup)).max(1) as f64).min(1.0);
    peak * (floor + (1.0 - floor) * 0.5 * (1.0 + (std::f64::consts::PI * t).cos()))
}

/// Writes model, optimizer state and history into `dir` atomically (a new
/// folder, then a rename): a kill at any moment leaves the old or the new one.
pub fn save_checkpoint<M: Module, H: serde::Serialize>(
    model: &M,
    opt: &burn::optim::ModuleOptimizer,
    hist: &H,
    dir: &std::path::Path,
) -> Result<(), String> {
    use burn::store::{BurnpackStore, ModuleSnapshot};
    let tmp = dir.with_extension("tmp");
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(|e| e.to_string())?;
    let mut store = BurnpackStore::from_file(tmp.join("model.bpk"));
    model.save_into(&mut store).map_err(|e| e.to_string())?;
    opt.to_record()
        .save(tmp.join("optimizer.bpk"))
        .map_err(|e| format!("{e:?}"))?;
    let s = serde_json::to_string(hist).map_err(|e| e.to_string())?;
    std::fs::write(tmp.join("state.json"), s).map_err(|e| e.to_string())?;
    let old = dir.with_extension("old");
    let _ = std::fs::remove_dir_all(&old);
    if dir.exists() {
        std::fs::rename(dir, &old).map_err(|e| e.to_string())?;
    }
    std::fs::rename(&tmp, dir).map_err(|e| e.to_string())?;
    let _ = std::fs::remove_dir_all(&old);
    Ok(())
}

/// Restores what [`save_checkpoint`] wrote into a fresh model and optimizer.
pub fn load_checkpoint<M: Module, H: serde::de::DeserializeOwned>(
    mut model: M,
    opt: burn::optim::ModuleOptimizer,
    dir: &std::path::Path,
) -> Result<(M, burn::optim::ModuleOptimizer, H), String> {
    use burn::store::{BurnpackStore, ModuleSnapshot};
    let state = dir.join("state.json");
    let text = std::fs::read_to_string(&state).map_err(|e| format!("{}: {e}", state.display()))?;
    let hist = serde_json::from_str(&text).map_err(|e| format!("{}: {e}", state.display()))?;
    let mut store = BurnpackStore::from_file(dir.join("model.bpk"));
    model
        .load_from(&mut store)
        .map_err(|e| format!("model.bpk: {e}"))?;
    let rec = burn::optim::OptimizerRecord::load(dir.join("optimizer.bpk"))
        .map_err(|e| format!("optimizer.bpk: {e:?}"))?;
    Ok((model, opt.load_record(rec), hist))
}
