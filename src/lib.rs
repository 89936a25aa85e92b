//! `ibvsd`: image-based visual servoing of an OpenMANIPULATOR-X from an
//! eye-in-hand camera, after Amiri, Wang and Janabi-Sharifi (arXiv 2409.13668).
//!
//! The module tree follows DESIGN.md: every hardware seam is a trait with a
//! real and a simulated implementation ([`camera::Camera`],
//! [`detect::KeypointDetector`], [`servo::JointBus`], [`clock::Clock`]), and
//! the control loop only ever talks to the traits.

pub mod bringup;
pub mod calib;
pub mod camera;
pub mod clock;
pub mod config;
pub mod control;
pub mod ctl;
pub mod daemon;
pub mod dataset;
pub mod detect;
pub mod experiment;
pub mod ibvs;
pub mod keypoints;
pub mod kinematics;
pub mod mailbox;
pub mod parallel;
pub mod sdnotify;
pub mod servo;
pub mod telemetry;
