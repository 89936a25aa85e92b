//! [`CtlError`]: why the command socket could not be served or reached.

use std::io;
use std::path::PathBuf;

/// Errors of the server ([`super::CtlServer::spawn`]) and the client
/// ([`super::request`]); each names the socket path.
#[derive(Debug, thiserror::Error)]
pub enum CtlError {
    /// `ctl.group` names no group on this system.
    #[error("ctl.group: no group named `{group}` on this system")]
    UnknownGroup { group: String },
    /// Another daemon holds the socket (its lock, or it answers on it).
    #[error("{}: another ibvsd is already listening on this socket", path.display())]
    AlreadyRunning { path: PathBuf },
    /// Something that is not a socket sits at the socket path; we do not
    /// delete files we did not make.
    #[error("{}: exists and is not a socket; refusing to remove it", path.display())]
    NotASocket { path: PathBuf },
    /// No daemon: the socket is missing, or nothing listens on it.
    #[error("{}: ibvsd is not running ({reason})", path.display())]
    NotRunning { path: PathBuf, reason: String },
    /// The socket exists but we may not connect (mode 0660, not in group).
    #[error(
        "{}: permission denied connecting (must be root, the service user, or in ctl.group)",
        path.display()
    )]
    PermissionDenied { path: PathBuf },
    /// The daemon did not reply in time.
    #[error("{}: no reply within {timeout_ms} ms", path.display())]
    Timeout { path: PathBuf, timeout_ms: u128 },
    /// The reply was not valid reply JSON.
    #[error("{}: malformed reply: {reason}", path.display())]
    BadReply { path: PathBuf, reason: String },
    /// The request itself is invalid (checked before sending).
    #[error("invalid request: {0}")]
    Invalid(#[from] super::InvalidRequest),
    /// Any other I/O failure, with what we were doing.
    #[error("{}: {what}: {source}", path.display())]
    Io {
        path: PathBuf,
        what: &'static str,
        #[source]
        source: io::Error,
    },
}

impl CtlError {
    pub(crate) fn io(path: &std::path::Path, what: &'static str, source: io::Error) -> Self {
        CtlError::Io {
            path: path.to_path_buf(),
            what,
            source,
        }
    }
}
