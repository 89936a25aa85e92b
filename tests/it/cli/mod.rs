//! The `ibvsd` binary's one-shot commands (check-config, render, detect)
//! and what a run says: its stderr when piped, the detector it names.

mod check_config;
mod clean_output;
mod detect_render;
mod run_detector;
mod run_lengths;
