//! Operator commands over a Unix socket (`ibvsd ctl ...`).
//!
//! One JSON request and one JSON reply per connection, newline-terminated:
//! `{"cmd":"start"}`, `{"cmd":"set-desired","corners":[[u,v],[u,v],[u,v],[u,v]]}`
//! → `{"ok":true,"message":"...","status":{...}}`. The socket is mode 0660
//! (group `ctl.group`) and every peer is checked again by its kernel
//! credentials ([`access`]). Every request is validated ([`protocol`]) on
//! the server thread before it is forwarded; an invalid or unauthorised
//! request is answered `ok:false` and changes nothing. The daemon opens no
//! network port: commands do not travel over the telemetry (iceoryx2) path
//! either.
//!
//! The control loop owns a [`CommandQueue`] and, once per cycle, drains it
//! with [`CommandQueue::try_next`] and answers each [`PendingCommand`]
//! through its [`ReplySlot`].

pub mod access;
mod client;
mod error;
pub mod protocol;
mod server;

pub use client::request;
pub use error::CtlError;
pub use protocol::{InvalidRequest, MAX_REQUEST_BYTES, Reply, Request, StatusReport, VERBS};
pub use server::{CommandQueue, CtlServer, PendingCommand, ReplySlot, ServerOptions};
