//! Closed-loop simulation: a robot from a profile, a grasped object with
//! mass, a human operator, and the two synthetic GelSlims rendering what
//! the fingers feel, driven through the real perception, policy and
//! controller.
//!
//! The force that reaches the fingers is the operator's push less what
//! the object's inertia takes (the object moves with the gripper). It is
//! split between the fingers by the grasp and rendered through each
//! sensor's mounting, so the policy sees what a real GelSlim would.

mod demo;
mod object;
mod on_robot;
mod operator;
mod reference_policy;
mod world;

pub use demo::{DemoReport, record_demonstration};
pub use object::GraspedObject;
pub use on_robot::run_closed_loop_on;
pub use operator::{GoalSeeking, Operator, Tour};
pub use reference_policy::reference_policy_model;
pub use world::{
    Fault, FaultKind, FaultReport, RunReport, Sample, World, WorldConfig, run_closed_loop,
    run_closed_loop_recorded,
};
