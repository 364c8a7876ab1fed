//! What the prior's, the reconstructor's and the surrogate's training share: the
//! run folder, config files over presets, progress reports, global gradient-norm
//! clipping, the warm-up + cosine schedule, exact-resume checkpoints, and the
//! exponential moving average of the weights.

use std::path::{Path, PathBuf};

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::prelude::*;

/// A training run's folder: `config.toml` (the run's settings), `checkpoint/`
/// (the last state, for an exact resume), and what the trainer writes at the end.
#[derive(Debug, Clone)]
pub struct RunFolder {
    /// The folder.
    pub dir: PathBuf,
}

/// A run folder that can't be used.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {reason}")]
pub struct RunError {
    /// The file or folder concerned.
    pub path: PathBuf,
    /// Why.
    pub reason: String,
}

impl RunFolder {
    /// Opens `dir` (creating it) for a run of `cfg` and writes `config.toml`. A
    /// folder whose checkpoint belongs to a run with other settings is refused,
    /// so that a resume always continues the same run.
    pub fn open<C>(dir: &Path, cfg: &C) -> Result<RunFolder, RunError>
    where
        C: serde::Serialize + serde::de::DeserializeOwned + PartialEq,
    {
        let err = |path: &Path, reason: String| RunError {
            path: path.into(),
            reason,
        };
        std::fs::create_dir_all(dir).map_err(|e| err(dir, e.to_string()))?;
        let run = RunFolder { dir: dir.into() };
        let cfg_path = run.config_path();
        if run.checkpoint().exists() && cfg_path.exists() {
            let text =
                std::fs::read_to_string(&cfg_path).map_err(|e| err(&cfg_path, e.to_string()))?;
            let old: C = toml::from_str(&text).map_err(|e| err(&cfg_path, e.to_string()))?;
            if old != *cfg {
                return Err(err(
                    dir,
                    "holds a run with other settings; use a new --out folder to start over".into(),
                ));
            }
        }
        let text = toml::to_string(cfg).map_err(|e| err(&cfg_path, e.to_string()))?;
        proximity3d_geometry::io::atomic_write(&cfg_path, text.as_bytes())
            .map_err(|e| err(&cfg_path, e.to_string()))?;
        Ok(run)
    }

    /// `config.toml`.
    pub fn config_path(&self) -> PathBuf {
        self.dir.join("config.toml")
    }

    /// `checkpoint/`.
    pub fn checkpoint(&self) -> PathBuf {
        self.dir.join("checkpoint")
    }

    /// The history the checkpoint holds (`checkpoint/state.json`).
    pub fn history<H: serde::de::DeserializeOwned>(&self) -> Result<H, RunError> {
        let p = self.checkpoint().join("state.json");
        let err = |reason: String| RunError {
            path: p.clone(),
            reason,
        };
        let text = std::fs::read_to_string(&p).map_err(|e| err(e.to_string()))?;
        serde_json::from_str(&text).map_err(|e| err(e.to_string()))
    }

    /// The step the checkpoint resumes from (0 for a new run).
    pub fn resume_step(&self) -> usize {
        std::fs::read_to_string(self.checkpoint().join("state.json"))
            .ok()
            .and_then(|s| serde_json::from_str::<serde_json::Value>(&s).ok())
            .and_then(|v| v["step"].as_u64())
            .map_or(0, |s| s as usize)
    }
}

/// Progress reports during training, for a history of type `H`.
pub trait Monitor<H> {
    /// After each step; return false to stop (as a kill would, but cleanly).
    fn step(&mut self, _h: &H) -> bool {
        true
    }
    /// A line worth showing (validation, checkpoints).
    fn message(&mut self, _m: &str) {}
}

impl<H> Monitor<H> for () {}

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

/// A config file's text over `preset`: the fields the file leaves out keep the
/// preset's values, and a field the config does not have is an error that names
/// it, except the `optional` ones (dotted paths a preset may leave out).
pub fn config_over<C>(preset: &C, text: &str, optional: &[&str]) -> Result<C, String>
where
    C: serde::Serialize + serde::de::DeserializeOwned,
{
    let mut base = toml::Value::try_from(preset).map_err(|e| e.to_string())?;
    let user: toml::Value = toml::from_str(text).map_err(|e| e.to_string())?;
    merge_known(&mut base, user, "", optional)?;
    base.try_into().map_err(|e: toml::de::Error| e.to_string())
}

/// Writes `over` into `base`; keys `base` lacks are refused (a misspelt field
/// would otherwise be ignored without a word), except the `optional` ones.
fn merge_known(
    base: &mut toml::Value,
    over: toml::Value,
    path: &str,
    optional: &[&str],
) -> Result<(), String> {
    match (base, over) {
        (toml::Value::Table(b), toml::Value::Table(o)) => {
            for (k, v) in o {
                let here = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                match b.get_mut(&k) {
                    Some(slot) => merge_known(slot, v, &here, optional)?,
                    None if optional.contains(&here.as_str()) => {
                        b.insert(k, v);
                    }
                    None => return Err(format!("unknown field `{here}`")),
                }
            }
            Ok(())
        }
        (b, o) => {
            *b = o;
            Ok(())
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

/// The start of a moving average of `online` ([`ema_update`]): a copy of its
/// weights that tracks no gradients. (`clone().no_grad()` would not do: a
/// clone shares its parameters' state with `online`, and switching off the
/// copy's gradients switches off the original's.) A freshly initialised
/// network's parameters are drawn lazily, at first use; this draws every one
/// of them now, in the module's order, so a run with the average starts from
/// other (equally seeded and deterministic) weights than one without.
pub fn ema_start<M: Module>(online: &M) -> M {
    struct Detach;
    impl ModuleMapper for Detach {
        fn map_float<const D: usize>(&mut self, p: Param<Tensor<D>>) -> Param<Tensor<D>> {
            p.map(|t| t.detach()).set_require_grad(false)
        }
    }
    online.clone().map(&mut Detach)
}

/// One step of the exponential moving average of `online`'s float parameters
/// (Polyak averaging, as diffusion and vision models ship): θ̄ ← β θ̄ + (1 − β) θ,
/// returned as the new `avg`. Both modules must have the same structure (a
/// clone of one network); parameters are paired in visiting order. `avg` keeps
/// its parameter ids and tracks no gradients.
pub fn ema_update<M: Module>(avg: M, online: &M, decay: f64) -> Result<M, String> {
    struct Collect(Vec<Tensor<1>>);
    impl ModuleVisitor for Collect {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            let t = p.val().detach();
            let n = t.shape().num_elements();
            self.0.push(t.reshape([n]));
        }
    }
    struct Sizes(Vec<usize>);
    impl ModuleVisitor for Sizes {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            self.0.push(p.shape().num_elements());
        }
    }
    struct Blend {
        online: std::vec::IntoIter<Tensor<1>>,
        decay: f64,
    }
    impl ModuleMapper for Blend {
        fn map_float<const D: usize>(&mut self, p: Param<Tensor<D>>) -> Param<Tensor<D>> {
            // Paired in visiting order; the sizes were checked to match.
            let x = self
                .online
                .next()
                .expect("as many parameters as the online module");
            let b = self.decay;
            p.map(|t| {
                let dims = t.dims();
                (t.mul_scalar(b) + x.reshape(dims).mul_scalar(1.0 - b)).detach()
            })
        }
    }
    let mut c = Collect(Vec::new());
    online.visit(&mut c);
    let sizes: Vec<usize> = c.0.iter().map(|t| t.shape().num_elements()).collect();
    let mut own = Sizes(Vec::new());
    avg.visit(&mut own);
    if sizes != own.0 {
        return Err(format!(
            "the averaged module's {} parameters do not match the online module's {}",
            own.0.len(),
            sizes.len()
        ));
    }
    Ok(avg.map(&mut Blend {
        online: c.0.into_iter(),
        decay,
    }))
}

/// The moving average a trainer keeps of `net` with β = `decay`
/// ([`ema_update`]; `None` when `decay` is 0): the checkpoint's when the run
/// resumes (`resumed`) and the checkpoint in `ckpt` holds one, else a fresh
/// start from `net` ([`ema_start`]). A `decay` outside [0, 1) is refused.
pub fn ema_resume<M: Module>(
    net: &M,
    decay: f64,
    ckpt: &Path,
    resumed: bool,
) -> Result<Option<M>, String> {
    if !(0.0..1.0).contains(&decay) {
        return Err(format!("train.ema is {decay}; it must lie in [0, 1)"));
    }
    if decay == 0.0 {
        return Ok(None);
    }
    let saved = if resumed {
        checkpoint_ema(ema_start(net), ckpt)?.map(|m| ema_start(&m))
    } else {
        None
    };
    Ok(Some(saved.unwrap_or_else(|| ema_start(net))))
}

/// One step of the moving average in `ema`, if the run keeps one.
pub fn ema_step<M: Module>(ema: &mut Option<M>, net: &M, decay: f64) -> Result<(), String> {
    if let Some(avg) = ema.take() {
        *ema = Some(ema_update(avg, net, decay)?);
    }
    Ok(())
}

/// Writes model, optimizer state and history into `dir` atomically (a new
/// folder, then a rename): a kill at any moment leaves the old or the new one.
pub fn save_checkpoint<M: Module, H: serde::Serialize>(
    model: &M,
    opt: &burn::optim::ModuleOptimizer,
    hist: &H,
    dir: &std::path::Path,
) -> Result<(), String> {
    save_checkpoint_with(model, None, opt, hist, dir)
}

/// [`save_checkpoint`] with the weights' moving average ([`ema_update`]) as
/// `ema.bpk` beside the model, in the same atomic folder.
pub fn save_checkpoint_with<M: Module, H: serde::Serialize>(
    model: &M,
    ema: Option<&M>,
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
    if let Some(e) = ema {
        let mut store = BurnpackStore::from_file(tmp.join(EMA_FILE));
        e.save_into(&mut store).map_err(|e| e.to_string())?;
    }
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

/// `best/weights.safetensors` under a run folder `out`: the weights with the
/// lowest validation loss so far.
pub fn best_weights(out: &Path) -> PathBuf {
    out.join("best/weights.safetensors")
}

/// `best/best.json` under a run folder `out`: the step and validation loss of
/// [`best_weights`], written with them. The checkpoint's history reaches that
/// step only at the next checkpoint, so a snapshot taken in between reads the
/// step from here.
pub fn best_record(out: &Path) -> PathBuf {
    out.join("best/best.json")
}

/// The step and validation loss of the weights in [`best_weights`], if a run
/// recorded them ([`keep_best`]); `None` for a run folder from before it did.
pub fn read_best_record(out: &Path) -> Option<(usize, f32)> {
    let text = std::fs::read_to_string(best_record(out)).ok()?;
    let r: BestRecord = serde_json::from_str(&text).ok()?;
    Some((r.step, r.loss))
}

/// The contents of [`best_record`].
#[derive(serde::Serialize, serde::Deserialize)]
struct BestRecord {
    step: usize,
    loss: f32,
}

/// Records validation loss `loss` at `step` in `best`, and saves `net` to
/// [`best_weights`] when it is the lowest so far, with its step and loss in
/// [`best_record`] (written after the weights, atomically). The error names the
/// file.
pub fn keep_best<M: Module>(
    net: &M,
    best: &mut Option<(usize, f32)>,
    step: usize,
    loss: f32,
    out: &Path,
) -> Result<(), RunError> {
    let lowest = best.is_none_or(|(_, b)| loss < b);
    if !lowest {
        return Ok(());
    }
    *best = Some((step, loss));
    let path = best_weights(out);
    let err = |reason: String| RunError {
        path: path.clone(),
        reason,
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| err(e.to_string()))?;
    }
    crate::store::save(net, &path).map_err(|e| err(e.to_string()))?;
    let record = best_record(out);
    let record_err = |reason: String| RunError {
        path: record.clone(),
        reason,
    };
    let json =
        serde_json::to_string(&BestRecord { step, loss }).map_err(|e| record_err(e.to_string()))?;
    proximity3d_geometry::io::atomic_write(&record, json.as_bytes())
        .map_err(|e| record_err(e.to_string()))
}

/// The weights to ship from a finished run, loaded into `fresh` (and so on its
/// device): [`best_weights`] when validation ran, else `last`, the last step's
/// (written to a temporary file beside them and read back).
pub fn final_weights<M: Module>(fresh: M, out: &Path, last: &M) -> Result<M, RunError> {
    let best = best_weights(out);
    let (path, temporary) = if best.exists() {
        (best, false)
    } else {
        (out.join("last.safetensors"), true)
    };
    let err = |reason: String| RunError {
        path: path.clone(),
        reason,
    };
    if temporary {
        crate::store::save(last, &path).map_err(|e| err(e.to_string()))?;
    }
    let net = crate::store::load_into(fresh, &path).map_err(|e| err(e.to_string()));
    if temporary {
        let _ = std::fs::remove_file(&path);
    }
    net
}

/// The moving average's file in a checkpoint folder ([`save_checkpoint_with`]).
pub const EMA_FILE: &str = "ema.bpk";

/// The moving average a checkpoint holds ([`save_checkpoint_with`]), into a
/// fresh `model`; `None` when it holds none (a run without the average, or
/// from before it).
pub fn checkpoint_ema<M: Module>(mut model: M, dir: &std::path::Path) -> Result<Option<M>, String> {
    use burn::store::{BurnpackStore, ModuleSnapshot};
    let path = dir.join(EMA_FILE);
    if !path.exists() {
        return Ok(None);
    }
    let mut store = BurnpackStore::from_file(&path);
    model
        .load_from(&mut store)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(Some(model))
}

/// The model of a checkpoint [`save_checkpoint`] wrote, into a fresh `model`
/// (on any device), without the optimizer.
pub fn checkpoint_model<M: Module>(mut model: M, dir: &std::path::Path) -> Result<M, String> {
    use burn::store::{BurnpackStore, ModuleSnapshot};
    let mut store = BurnpackStore::from_file(dir.join("model.bpk"));
    model
        .load_from(&mut store)
        .map_err(|e| format!("{}: {e}", dir.join("model.bpk").display()))?;
    Ok(model)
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

/// Adam on one tensor (burn's optimisers step modules, not tensors): the latent
/// refinements of the prior and of the reconstructor.
pub struct TensorAdam {
    m: burn::prelude::Tensor<3>,
    v: burn::prelude::Tensor<3>,
    k: i32,
}

impl TensorAdam {
    const B1: f64 = 0.9;
    const B2: f64 = 0.999;
    const EPS: f64 = 1e-8;

    /// Moments of zero, shaped like `like`.
    pub fn new(like: &burn::prelude::Tensor<3>) -> Self {
        TensorAdam {
            m: like.zeros_like(),
            v: like.zeros_like(),
            k: 0,
        }
    }

    /// The bias-corrected step direction m̂ / (√v̂ + ε) for gradient `g` (the
    /// caller scales it by the learning rate).
    pub fn direction(&mut self, g: burn::prelude::Tensor<3>) -> burn::prelude::Tensor<3> {
        let (b1, b2) = (Self::B1, Self::B2);
        self.m = self.m.clone().mul_scalar(b1) + g.clone().mul_scalar(1.0 - b1);
        self.v = self.v.clone().mul_scalar(b2) + g.powf_scalar(2.0).mul_scalar(1.0 - b2);
        self.k += 1;
        let mh = self.m.clone().div_scalar(1.0 - b1.powi(self.k));
        let vh = self.v.clone().div_scalar(1.0 - b2.powi(self.k));
        mh / vh.sqrt().add_scalar(Self::EPS)
    }
}
