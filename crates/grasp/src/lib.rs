//! Parallel-jaw grasps for proximity3d (the paper's application study): grasps
//! planned on one mesh (a reconstruction or a cruder proxy) and judged on another
//! (the true object) by the same rules.
//!
//! In data-flow order: the gripper and its frame ([`gripper`]), the object with its
//! queries ([`object`]), antipodal sampling ([`sample`]), the approach's collision
//! ([`collide`]), closing the jaws ([`close`]), the contact wrenches and the
//! Ferrari–Canny ε ([`quality`]), deformed copies of a proxy ([`deform`]),
//! planning and judging ([`plan`]), and the
//! optional shake test in a rigid-body simulation ([`shake`]).

pub mod close;
pub mod collide;
pub mod deform;
pub mod gripper;
pub mod object;
pub mod plan;
pub mod proxy;
pub mod quality;
pub mod sample;
pub mod shake;

pub use gripper::{GraspFrame, Gripper};
pub use object::GraspObject;
pub use plan::{judge, plan, Grasp, Judgement, Outcome, PlanOptions, PlanReport};
pub use quality::{ferrari_canny, wrenches, Contact, GraspError, Wrench};
pub use shake::{shake, ShakeBody, ShakeConfig, ShakeResult};
