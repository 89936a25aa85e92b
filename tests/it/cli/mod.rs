//! The `ibvsd` binary's one-shot commands: check-config, render, detect.

mod check_config;
mod detect_render;
