//! The diffusion schedule and the samplers' update rule (docs/surrogate.md).
//!
//! The forward process is q(x_t | x_0) = N(√ᾱ_t x_0, (1 − ᾱ_t) I) with the cosine
//! schedule of Nichol & Dhariwal (2021): ᾱ(τ) = f(τ) / f(0), f(τ) =
//! cos²((τ/T + s) / (1 + s) · π/2), s = 0.008, each β_t = 1 − ᾱ_t / ᾱ_{t−1}
//! clipped to 0.999. Index t = 0 … T − 1 here is DDPM's step t + 1.
//!
//! Both samplers are the DDIM update of Song et al. (2021, eq. 12) on a subsequence
//! of the T steps: η = 0 is deterministic DDIM, and η = 1 is ancestral sampling
//! (on the full sequence exactly DDPM's posterior q(x_{t−1} | x_t, x̂_0)).

use serde::{Deserialize, Serialize};

/// The cosine schedule's offset s.
const COSINE_OFFSET: f64 = 0.008;
/// The largest β_t (the cosine schedule's clip).
const MAX_BETA: f64 = 0.999;

/// ᾱ_t for t = 0 … T − 1.
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    alpha_bar: Vec<f64>,
}

impl Schedule {
    /// The cosine schedule with `steps` (T) steps.
    pub fn cosine(steps: usize) -> Schedule {
        let steps = steps.max(1);
        let f = |tau: f64| {
            ((tau / steps as f64 + COSINE_OFFSET) / (1.0 + COSINE_OFFSET)
                * std::f64::consts::FRAC_PI_2)
                .cos()
                .powi(2)
        };
        let mut alpha_bar = Vec::with_capacity(steps);
        let mut prod = 1.0;
        for t in 0..steps {
            let beta = (1.0 - f(t as f64 + 1.0) / f(t as f64)).min(MAX_BETA);
            prod *= 1.0 - beta;
            alpha_bar.push(prod);
        }
        Schedule { alpha_bar }
    }

    /// T.
    pub fn len(&self) -> usize {
        self.alpha_bar.len()
    }

    /// Whether T = 0 (never: [`Schedule::cosine`] has at least one step).
    pub fn is_empty(&self) -> bool {
        self.alpha_bar.is_empty()
    }

    /// ᾱ_t.
    pub fn alpha_bar(&self, t: usize) -> f64 {
        self.alpha_bar[t.min(self.alpha_bar.len() - 1)]
    }

    /// (√ᾱ_t, √(1 − ᾱ_t)): x_t = √ᾱ_t x_0 + √(1 − ᾱ_t) ε.
    pub fn noising(&self, t: usize) -> (f64, f64) {
        let a = self.alpha_bar(t);
        (a.sqrt(), (1.0 - a).sqrt())
    }

    /// The `n` steps a sampler visits, noisiest first: evenly spaced over 0 … T − 1
    /// and always starting at T − 1 (the "trailing" spacing, so the first step
    /// starts from pure noise).
    pub fn respaced(&self, n: usize) -> Vec<usize> {
        let t = self.len();
        let n = n.clamp(1, t);
        let mut out: Vec<usize> = (0..n)
            .map(|i| t - 1 - ((i * t) as f64 / n as f64).round() as usize)
            .collect();
        out.dedup();
        out
    }

    /// The update from step t to `prev` (`None`: to x_0) with stochasticity η.
    pub fn update(&self, t: usize, prev: Option<usize>, eta: f64) -> Update {
        let at = self.alpha_bar(t);
        let ap = prev.map_or(1.0, |p| self.alpha_bar(p));
        let sigma = if prev.is_some() {
            eta * ((1.0 - ap) / (1.0 - at) * (1.0 - at / ap)).max(0.0).sqrt()
        } else {
            0.0
        };
        Update {
            sqrt_ab: at.sqrt(),
            sqrt_1m_ab: (1.0 - at).sqrt(),
            sqrt_ab_prev: ap.sqrt(),
            dir: (1.0 - ap - sigma * sigma).max(0.0).sqrt(),
            sigma,
        }
    }
}

/// One sampler step from t to its predecessor:
/// x̂_0 = (x_t − √(1 − ᾱ_t) ε̂) / √ᾱ_t, then
/// x_prev = √ᾱ_prev x̂_0 + √(1 − ᾱ_prev − σ²) ε̂ + σ z.
///
/// x̂_0 may be clipped to the data's range between the two (as DDPM samplers
/// do): near t = T, √ᾱ_t is about 10⁻⁴ and an error in ε̂ would reach x̂_0
/// magnified 10⁴ times. ε̂ is then recomputed from the clipped x̂_0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Update {
    /// √ᾱ_t.
    pub sqrt_ab: f64,
    /// √(1 − ᾱ_t).
    pub sqrt_1m_ab: f64,
    /// √ᾱ_prev (1 for the last step).
    pub sqrt_ab_prev: f64,
    /// √(1 − ᾱ_prev − σ²), the factor on ε̂.
    pub dir: f64,
    /// The standard deviation of the fresh noise.
    pub sigma: f64,
}

impl Update {
    /// x̂_0 from x_t and ε̂.
    pub fn x0(&self, x: f64, eps: f64) -> f64 {
        (x - self.sqrt_1m_ab * eps) / self.sqrt_ab
    }

    /// x̂_0 from x_t and v̂ = √ᾱ ε̂ − √(1 − ᾱ) x̂_0: √ᾱ x_t − √(1 − ᾱ) v̂.
    pub fn x0_from_v(&self, x: f64, v: f64) -> f64 {
        self.sqrt_ab * x - self.sqrt_1m_ab * v
    }

    /// x_prev from x_t, the (clipped) x̂_0 and fresh noise z.
    pub fn prev(&self, x: f64, x0: f64, z: f64) -> f64 {
        let eps = (x - self.sqrt_ab * x0) / self.sqrt_1m_ab;
        self.sqrt_ab_prev * x0 + self.dir * eps + self.sigma * z
    }
}

/// How fields are drawn from the model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum Sampler {
    /// DDIM with η = 0: deterministic given the starting noise.
    Ddim {
        /// Steps (10–50 is usual).
        steps: usize,
    },
    /// Ancestral sampling (η = 1) on `steps` evenly spaced steps.
    Ancestral {
        /// Steps (T for DDPM itself).
        steps: usize,
    },
}

impl Sampler {
    /// η.
    pub fn eta(&self) -> f64 {
        match self {
            Sampler::Ddim { .. } => 0.0,
            Sampler::Ancestral { .. } => 1.0,
        }
    }

    /// Steps.
    pub fn steps(&self) -> usize {
        match *self {
            Sampler::Ddim { steps } | Sampler::Ancestral { steps } => steps,
        }
    }

    /// `ddim` or `ancestral`.
    pub fn name(&self) -> &'static str {
        match self {
            Sampler::Ddim { .. } => "ddim",
            Sampler::Ancestral { .. } => "ancestral",
        }
    }

    /// A sampler from its name and steps.
    pub fn parse(name: &str, steps: usize) -> Option<Sampler> {
        match name {
            "ddim" => Some(Sampler::Ddim { steps }),
            "ancestral" => Some(Sampler::Ancestral { steps }),
            _ => None,
        }
    }

    /// The plan: (t, update) per step, noisiest first, ending at x_0.
    pub fn plan(&self, schedule: &Schedule) -> Vec<(usize, Update)> {
        let ts = schedule.respaced(self.steps());
        ts.iter()
            .enumerate()
            .map(|(i, &t)| (t, schedule.update(t, ts.get(i + 1).copied(), self.eta())))
            .collect()
    }
}
