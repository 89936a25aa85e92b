//! Operator commands as the control thread sees them.
//!
//! Local stand-in, with the agreed names and shapes, for the `ctl` branch's
//! `ibvsd::ctl::{CommandQueue, PendingCommand, Request, Reply,
//! StatusReport}`: the control thread calls [`CommandQueue::try_next`] once
//! per cycle (non-blocking; no allocation when the queue is empty) and
//! answers through the command's [`ReplySlot`]. Until the Unix-socket server
//! lands, a queue is fed in-process ([`CommandQueue::channel`]), which is
//! also how tests drive the supervisor.

use std::sync::mpsc;

/// What the operator asked for (syntax already validated by the server).
#[derive(Debug, Clone, PartialEq)]
pub enum Request {
    /// Start (or resume) servoing; the only way out of fault mode.
    Start,
    /// Stop servoing: zero velocity, idle (torque per config).
    Stop,
    /// Hold the current pose: zero velocity, idle, torque on.
    Hold,
    /// Take the current corners as the goal.
    Teach,
    /// New goal corners, TL, TR, BR, BL, pixels at the intrinsics' (config)
    /// resolution.
    SetDesired {
        /// The four corners.
        corners: [[f64; 2]; 4],
    },
    /// Report the loop's status.
    Status,
}

/// Snapshot of the loop for `ctl status`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StatusReport {
    /// Mode name (idle, servoing, converged, holding, fault).
    pub mode: String,
    /// ‖e‖ in detector pixels.
    pub error_norm_px: f64,
    /// Cycle sequence number.
    pub sequence: u64,
    /// Fault flags ([`crate::telemetry::fault`]).
    pub faults: u32,
    /// Joint angles, rad.
    pub q: [f64; 4],
    /// Age of the features in use, s.
    pub feature_age_s: f64,
}

/// The answer to one request.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Reply {
    /// Whether the request was carried out.
    pub ok: bool,
    /// Human-readable outcome.
    pub message: String,
    /// Present for `Status` (and free to add elsewhere).
    pub status: Option<StatusReport>,
}

/// Where the reply to one request goes.
#[derive(Debug)]
pub struct ReplySlot {
    tx: Option<mpsc::Sender<Reply>>,
}

impl ReplySlot {
    /// Deliver the reply (a requester that went away is ignored).
    pub fn send(mut self, reply: Reply) {
        if let Some(tx) = self.tx.take() {
            let _ = tx.send(reply);
        }
    }
}

/// One request waiting for the control thread.
#[derive(Debug)]
pub struct PendingCommand {
    /// The request.
    pub request: Request,
    /// Its reply.
    pub reply: ReplySlot,
}

/// The control thread's end of the command queue.
#[derive(Debug, Default)]
pub struct CommandQueue {
    rx: Option<mpsc::Receiver<PendingCommand>>,
}

/// The sending end of an in-process [`CommandQueue`].
#[derive(Debug, Clone)]
pub struct CommandSender {
    tx: mpsc::Sender<PendingCommand>,
}

impl CommandSender {
    /// Queue `request`; the returned receiver gets the reply once the
    /// control thread has handled it.
    pub fn send(&self, request: Request) -> mpsc::Receiver<Reply> {
        let (tx, rx) = mpsc::channel();
        let _ = self.tx.send(PendingCommand {
            request,
            reply: ReplySlot { tx: Some(tx) },
        });
        rx
    }
}

impl CommandQueue {
    /// A queue nobody can send to (no operator socket).
    pub fn none() -> Self {
        Self { rx: None }
    }

    /// An in-process queue and its sender.
    pub fn channel() -> (CommandSender, CommandQueue) {
        let (tx, rx) = mpsc::channel();
        (CommandSender { tx }, CommandQueue { rx: Some(rx) })
    }

    /// The next pending command, if any (never blocks).
    pub fn try_next(&mut self) -> Option<PendingCommand> {
        self.rx.as_ref()?.try_recv().ok()
    }
}
