//! The `ibvsd` binary's one-shot commands (check-config, render, detect)
//! and what a piped run writes to stderr.

mod check_config;
mod clean_output;
mod detect_render;
