//! The client side: send one request, read one reply.

use std::io::{self, Read, Write};
use std::os::unix::net::UnixStream;
use std::path::Path;
use std::time::Duration;

use super::{CtlError, Reply, Request};

/// Largest reply the client reads.
const MAX_REPLY_BYTES: usize = 64 * 1024;

/// Sends `req` to the daemon at `socket` and waits up to `timeout` (for
/// each of connect-write and read) for its reply.
pub fn request(socket: &Path, req: &Request, timeout: Duration) -> Result<Reply, CtlError> {
    req.validate()?;
    let mut stream = UnixStream::connect(socket).map_err(|e| connect_error(socket, e))?;
    let timeout = timeout.max(Duration::from_millis(1));
    let set = |r: io::Result<()>| r.map_err(|e| CtlError::io(socket, "set timeout", e));
    set(stream.set_read_timeout(Some(timeout)))?;
    set(stream.set_write_timeout(Some(timeout)))?;
    let timed_out = |e: io::Error| {
        if matches!(
            e.kind(),
            io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
        ) {
            CtlError::Timeout {
                path: socket.to_path_buf(),
                timeout_ms: timeout.as_millis(),
            }
        } else {
            CtlError::io(socket, "talking to the daemon", e)
        }
    };
    stream
        .write_all(req.to_line().as_bytes())
        .map_err(timed_out)?;
    // Tell the server the request is complete (it also stops at '\n').
    let _ = stream.shutdown(std::net::Shutdown::Write);
    let buf = read_reply(&mut stream).map_err(timed_out)?;
    if buf.is_empty() {
        return Err(CtlError::BadReply {
            path: socket.to_path_buf(),
            reason: "the daemon closed the connection without replying".into(),
        });
    }
    serde_json::from_slice(&buf).map_err(|e| CtlError::BadReply {
        path: socket.to_path_buf(),
        reason: e.to_string(),
    })
}

fn connect_error(socket: &Path, e: io::Error) -> CtlError {
    let path = socket.to_path_buf();
    match e.kind() {
        io::ErrorKind::NotFound => CtlError::NotRunning {
            path,
            reason: "no socket at this path".into(),
        },
        io::ErrorKind::ConnectionRefused => CtlError::NotRunning {
            path,
            reason: "connection refused: stale socket, nothing listening".into(),
        },
        io::ErrorKind::PermissionDenied => CtlError::PermissionDenied { path },
        _ => CtlError::io(socket, "connect", e),
    }
}

/// Reads the reply to EOF (at most [`MAX_REPLY_BYTES`]). A reset after
/// some data counts as EOF: the server closes without reading the rest of
/// an oversized request, and Linux then resets the connection, but the
/// reply it wrote first is already here.
pub(crate) fn read_reply(stream: &mut UnixStream) -> io::Result<Vec<u8>> {
    let mut buf = Vec::new();
    let mut chunk = [0u8; 4096];
    while buf.len() < MAX_REPLY_BYTES {
        match stream.read(&mut chunk) {
            Ok(0) => break,
            Ok(n) => buf.extend_from_slice(&chunk[..n]),
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) if e.kind() == io::ErrorKind::ConnectionReset && !buf.is_empty() => break,
            Err(e) => return Err(e),
        }
    }
    Ok(buf)
}
