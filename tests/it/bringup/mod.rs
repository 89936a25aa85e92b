//! Bring-up: `ibvsd doctor`, dry run, first-run guards, home/park/gripper.

mod doctor;
mod dry_run;
mod guards;
mod home;
