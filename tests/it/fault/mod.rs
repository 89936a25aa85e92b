//! The fault campaign (`scripts/fault-campaign`): one test per row of docs/reliability.md.

mod camera;
mod commands;
mod input;
mod model;
mod process;
mod servo;
