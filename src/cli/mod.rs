//! Subcommands of the `ibvsd` binary that are tools rather than the daemon:
//! each file is one subcommand's arguments and `run`.

pub mod calibrate;
pub mod dataset;
pub mod detect;
pub mod doctor;
pub mod eval;
pub mod home;
pub mod journal;
pub mod render;
