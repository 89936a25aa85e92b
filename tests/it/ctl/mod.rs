//! Operator commands over the Unix socket: CLI, peer credentials, protocol, systemd files.

mod cli;
mod peercred;
mod protocol;
mod systemd;
