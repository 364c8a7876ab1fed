//! Planning (sample, close, check, rank) and execution on another mesh. Both judge
//! a gripper frame the same way ([`judge`]): the planner on the mesh it plans on,
//! the execution on the true object.

use glam::{DQuat, DVec3};
use proximity3d_geometry::sampling::normal;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

use crate::close::{close, Closure};
use crate::collide::collides;
use crate::deform::deformed_copies;
use crate::gripper::{GraspFrame, Gripper};
use crate::object::GraspObject;
use crate::quality::{ferrari_canny, wrenches};
use crate::sample::antipodal_pairs;
use crate::GraspError;

/// Settings of the planner.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlanOptions {
    /// Candidate grasps judged (antipodal pairs × approaches).
    pub candidates: usize,
    /// Approaches tried per antipodal pair, evenly about its axis.
    pub approaches: usize,
    /// Surface points drawn to find the pairs.
    pub attempts: usize,
    /// Grasps returned, best first.
    pub top: usize,
    /// Two grasps count as one in the ranking when their centres are this close
    /// (m) and their axes within 15°; the better is kept.
    pub separation: f64,
    /// The sampler's seed.
    pub seed: u64,
    /// Perturbed copies of each successful frame judged to rank it by its
    /// robust ε (Dex-Net 1.0's robust Ferrari–Canny quality): the mean, over
    /// the frame and its copies, of ε where the copy succeeds and 0 where not.
    /// A grasp on a proxy is executed on a surface that is not quite the
    /// proxy's; one that holds only at its exact frame (a bump, an edge) ranks
    /// below one that holds around it. 0 (the default) ranks by ε alone: on the
    /// test split's proxies 6 copies did not raise the success on the truth
    /// (docs/grasp.md, "Robust ranking").
    pub robust: usize,
    /// How many of the successes, the best by ε, are ranked by robust ε (the
    /// rest follow them by ε): the copies cost a judgement each.
    pub robust_pool: usize,
    /// The copies' centre shift: σ per axis (m).
    pub robust_shift: f64,
    /// The copies' rotation: σ of the rotation vector per axis (degrees).
    pub robust_tilt: f64,
    /// Smoothly deformed copies of the mesh ([`crate::deform`]) on which each
    /// of the pool's grasps is judged again at its own frame, and the robust ε
    /// averaged over them too: a grasp planned on a reconstruction is executed
    /// on a shape that differs from it by about the reconstruction's error,
    /// so one that holds only on the proxy's exact surface ranks lower. 0 (the
    /// default): none.
    pub shape_copies: usize,
    /// The copies' displacement along the normals: σ (m).
    pub shape_sigma: f64,
}

impl Default for PlanOptions {
    fn default() -> Self {
        PlanOptions {
            candidates: 100,
            approaches: 4,
            attempts: 2000,
            top: 10,
            separation: 0.005,
            seed: 0,
            robust: 0,
            robust_pool: 16,
            robust_shift: 0.002,
            robust_tilt: 5.0,
            shape_copies: 0,
            shape_sigma: 0.001,
        }
    }
}

/// Why a gripper frame fails, or that it succeeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Collision-free, both fingers on their pads, inside the friction cones, and
    /// ε at least the gripper's threshold.
    Success,
    /// The open gripper hits the object on its approach.
    Collision,
    /// A finger closes on nothing: the object is not between the jaws.
    NoContact,
    /// A finger touches the object off its pad (nearer the palm).
    OffPad,
    /// A finger's push is outside the friction cone at its contact: it slips.
    Slips,
    /// No force closure (ε = 0).
    NoClosure,
    /// Force closure, but ε below the threshold.
    Weak,
}

impl Outcome {
    /// Its name in reports and CSV (`success`, `collision`, `no_contact`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Outcome::Success => "success",
            Outcome::Collision => "collision",
            Outcome::NoContact => "no_contact",
            Outcome::OffPad => "off_pad",
            Outcome::Slips => "slips",
            Outcome::NoClosure => "no_closure",
            Outcome::Weak => "weak",
        }
    }
}

/// The judgement of one gripper frame on one mesh.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Judgement {
    /// The verdict.
    pub outcome: Outcome,
    /// The closed jaws, when both fingers touched.
    pub closure: Option<Closure>,
    /// ε, when in force closure.
    pub epsilon: Option<f64>,
}

/// Judges `frame` on `object`: approach (collision), close, friction cones, ε.
pub fn judge(
    object: &GraspObject,
    frame: &GraspFrame,
    g: &Gripper,
) -> Result<Judgement, GraspError> {
    let verdict = |outcome, closure, epsilon| Judgement {
        outcome,
        closure,
        epsilon,
    };
    if collides(object, frame, g) {
        return Ok(verdict(Outcome::Collision, None, None));
    }
    let Some(closure) = close(object, frame, g) else {
        return Ok(verdict(Outcome::NoContact, None, None));
    };
    if closure.fingers.iter().any(|f| !f.on_pad) {
        return Ok(verdict(Outcome::OffPad, Some(closure), None));
    }
    if closure.fingers.iter().any(|f| f.alignment < g.cone_cos()) {
        return Ok(verdict(Outcome::Slips, Some(closure), None));
    }
    let contacts = closure.fingers.map(|f| f.contact);
    let w = wrenches(
        &contacts,
        object.center_of_mass,
        g.friction,
        g.cone_edges,
        g.patch_radius,
        object.radius,
    )?;
    let epsilon = ferrari_canny(&w)?;
    let outcome = match epsilon {
        None => Outcome::NoClosure,
        Some(e) if e < g.min_epsilon => Outcome::Weak,
        Some(_) => Outcome::Success,
    };
    Ok(verdict(outcome, Some(closure), epsilon))
}

/// A planned grasp, in the object's frame and units (the JSON of `grasp plan`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Grasp {
    /// Centre between the jaws.
    pub center: [f64; 3],
    /// The closing axis (unit).
    pub axis: [f64; 3],
    /// The approach (unit).
    pub approach: [f64; 3],
    /// Jaw opening at contact.
    pub width: f64,
    /// Finger 1's and finger 2's contact points.
    pub contacts: [[f64; 3]; 2],
    /// The Ferrari–Canny ε (0 without closure).
    pub epsilon: f64,
    /// Whether the contacts are in force closure.
    pub force_closure: bool,
    /// The robust ε the ranking used ([`PlanOptions::robust`],
    /// [`PlanOptions::shape_copies`]), for the grasps of the pool; none past
    /// it, or when both are 0. The grasps with
    /// one come first.
    pub robust_epsilon: Option<f64>,
}

impl Grasp {
    /// Its gripper frame.
    pub fn frame(&self) -> GraspFrame {
        GraspFrame {
            center: DVec3::from(self.center),
            axis: DVec3::from(self.axis),
            approach: DVec3::from(self.approach),
        }
    }

    /// The same grasp with lengths scaled by `s` (to report in a mesh's units).
    pub fn scaled(&self, s: f64, origin: DVec3) -> Grasp {
        let p = |x: [f64; 3]| (DVec3::from(x) * s + origin).to_array();
        Grasp {
            center: p(self.center),
            width: self.width * s,
            contacts: self.contacts.map(p),
            ..self.clone()
        }
    }
}

/// What the planner did, beside its grasps.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct PlanReport {
    /// Antipodal pairs found.
    pub pairs: usize,
    /// Candidate frames judged.
    pub candidates: usize,
    /// How many ended in each outcome, by name.
    pub outcomes: std::collections::BTreeMap<String, usize>,
}

/// Plans grasps on `object`: antipodal pairs, each with `approaches` approaches
/// (the first from outside, away from the centre of mass across the axis, the
/// others turned evenly about the axis from it), judged until `candidates`
/// frames; the successes ranked by ε, near-duplicates dropped, the best `top`
/// returned. Empty when nothing succeeds ("no grasp":
/// for instance an object wider than the opening everywhere).
pub fn plan(
    object: &GraspObject,
    g: &Gripper,
    opts: &PlanOptions,
) -> Result<(Vec<Grasp>, PlanReport), GraspError> {
    g.validate()?;
    if !(opts.shape_sigma.is_finite() && opts.shape_sigma >= 0.0) {
        return Err(GraspError::Invalid {
            what: "shape_sigma".into(),
            reason: "must be finite and ≥ 0".into(),
        });
    }
    let approaches = opts.approaches.max(1);
    let pairs = antipodal_pairs(
        object,
        g,
        opts.candidates.div_ceil(approaches),
        opts.attempts,
        opts.seed,
    );
    let com = object.center_of_mass;
    let frames: Vec<GraspFrame> = pairs
        .iter()
        .flat_map(|p| {
            let f = p.frame;
            // The approach comes toward the object: along −(c − com) off the axis.
            let out = f.center - com;
            let first = match (-(out - out.dot(f.axis) * f.axis)).try_normalize() {
                Some(approach) => GraspFrame { approach, ..f },
                None => f,
            };
            (0..approaches)
                .map(move |k| first.turned(std::f64::consts::TAU * k as f64 / approaches as f64))
        })
        .take(opts.candidates)
        .collect();
    let judged: Vec<Judgement> = frames
        .par_iter()
        .map(|f| judge(object, f, g))
        .collect::<Result<_, _>>()?;
    let mut report = PlanReport {
        pairs: pairs.len(),
        candidates: frames.len(),
        ..Default::default()
    };
    // The successes with their index in the sampling order.
    let mut good: Vec<(usize, Grasp)> = Vec::new();
    for (k, (f, j)) in frames.iter().zip(&judged).enumerate() {
        *report
            .outcomes
            .entry(j.outcome.name().to_string())
            .or_default() += 1;
        if let (Outcome::Success, Some(c)) = (j.outcome, j.closure) {
            let grasp = Grasp {
                center: f.center.to_array(),
                axis: f.axis.to_array(),
                approach: f.approach.to_array(),
                width: c.width,
                contacts: c.fingers.map(|x| x.contact.point.to_array()),
                epsilon: j.epsilon.unwrap_or(0.0),
                force_closure: j.epsilon.is_some(),
                robust_epsilon: None,
            };
            good.push((k, grasp));
        }
    }
    // Best first; ties by position in the sampling order (stable sorts).
    good.sort_by(|a, b| b.1.epsilon.total_cmp(&a.1.epsilon));
    if opts.robust > 0 || opts.shape_copies > 0 {
        let n = opts.robust_pool.min(good.len());
        let copies = if n > 0 && opts.shape_copies > 0 {
            deformed_copies(object, opts.shape_copies, opts.shape_sigma, opts.seed)?
        } else {
            Vec::new()
        };
        let pool = &mut good[..n];
        let robust: Vec<f64> = pool
            .par_iter()
            .map(|(k, c)| robust_epsilon(object, &copies, g, c, *k, opts))
            .collect::<Result<_, _>>()?;
        for ((_, c), r) in pool.iter_mut().zip(robust) {
            c.robust_epsilon = Some(r);
        }
        let r = |x: &(usize, Grasp)| x.1.robust_epsilon.unwrap_or(0.0);
        pool.sort_by(|a, b| r(b).total_cmp(&r(a)));
    }
    let cos15 = 15f64.to_radians().cos();
    let mut top: Vec<Grasp> = Vec::new();
    for (_, c) in good {
        if top.len() == opts.top {
            break;
        }
        let near = top.iter().any(|t| {
            DVec3::from(t.center).distance(DVec3::from(c.center)) < opts.separation
                && DVec3::from(t.axis).dot(DVec3::from(c.axis)).abs() > cos15
        });
        if !near {
            top.push(c);
        }
    }
    Ok((top, report))
}

/// The mean ε of `c`, of `opts.robust` perturbed copies of its frame on the
/// mesh it was planned on, and of its own frame on each deformed copy of that
/// mesh in `shapes` (0 for one that fails). The frame copies are drawn from the
/// plan's seed and the grasp's index `k` in the sampling order alone, so the same
/// at any thread count and in any units.
fn robust_epsilon(
    object: &GraspObject,
    shapes: &[GraspObject],
    g: &Gripper,
    c: &Grasp,
    k: usize,
    opts: &PlanOptions,
) -> Result<f64, GraspError> {
    let f = c.frame();
    let seed =
        (opts.seed ^ 0x0b5e_55ed).wrapping_add((k as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let tilt = opts.robust_tilt.to_radians();
    // ε of a frame on a mesh where it succeeds, 0 where not.
    let held = |on: &GraspObject, frame: &GraspFrame| -> Result<f64, GraspError> {
        let j = judge(on, frame, g)?;
        Ok(match j.outcome {
            Outcome::Success => j.epsilon.unwrap_or(0.0),
            _ => 0.0,
        })
    };
    let mut sum = c.epsilon;
    for _ in 0..opts.robust {
        let mut draw = || DVec3::new(normal(&mut rng), normal(&mut rng), normal(&mut rng));
        let shift = opts.robust_shift * draw();
        let turn = DQuat::from_scaled_axis(tilt * draw());
        let copy = GraspFrame {
            center: f.center + shift,
            axis: (turn * f.axis).normalize(),
            approach: (turn * f.approach).normalize(),
        };
        sum += held(object, &copy)?;
    }
    for shape in shapes {
        sum += held(shape, &f)?;
    }
    Ok(sum / (opts.robust + shapes.len() + 1) as f64)
}
