//! Who may command the daemon: the peer's credentials as the kernel reports
//! them (SO_PEERCRED), never anything the client says about itself.
//!
//! The socket's mode (0660, group `cfg.group`) is the first gate; this is
//! the second, so a socket left world-writable by a mistake (or a umask race
//! between `bind` and `chmod`) still admits only root, the service user and
//! members of the configured group.

use std::ffi::CString;
use std::io;
use std::os::fd::AsRawFd;
use std::os::unix::net::UnixStream;

/// A connected peer, as the kernel saw it at `connect`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PeerCred {
    /// Process id (in our PID namespace).
    pub pid: i32,
    /// Effective user id.
    pub uid: u32,
    /// Effective group id.
    pub gid: u32,
}

/// The peer credentials of a connected Unix stream.
pub fn peer_cred(stream: &UnixStream) -> io::Result<PeerCred> {
    let mut cred = libc::ucred {
        pid: 0,
        uid: 0,
        gid: 0,
    };
    let mut len = std::mem::size_of::<libc::ucred>() as libc::socklen_t;
    // SAFETY: `cred` and `len` are valid for writes of the sizes given, and
    // the fd is owned by `stream` for the duration of the call.
    let rc = unsafe {
        libc::getsockopt(
            stream.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_PEERCRED,
            (&raw mut cred).cast(),
            &mut len,
        )
    };
    if rc != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(PeerCred {
        pid: cred.pid,
        uid: cred.uid,
        gid: cred.gid,
    })
}

/// The gid of group `name` (`getgrnam_r`), `None` if there is no such group.
pub fn group_gid(name: &str) -> io::Result<Option<u32>> {
    let cname = CString::new(name)
        .map_err(|_| io::Error::new(io::ErrorKind::InvalidInput, "group name contains NUL"))?;
    let mut buf = vec![0u8; 1024];
    loop {
        // SAFETY: an all-zero `group` is a valid value to be overwritten.
        let mut grp: libc::group = unsafe { std::mem::zeroed() };
        let mut result: *mut libc::group = std::ptr::null_mut();
        // SAFETY: all pointers are valid; `buf` outlives the call and we
        // only read `gr_gid` (a plain integer) from the result.
        let rc = unsafe {
            libc::getgrnam_r(
                cname.as_ptr(),
                &mut grp,
                buf.as_mut_ptr().cast(),
                buf.len(),
                &mut result,
            )
        };
        if rc == libc::ERANGE && buf.len() < (1 << 20) {
            buf.resize(buf.len() * 4, 0);
            continue;
        }
        if rc != 0 {
            return Err(io::Error::from_raw_os_error(rc));
        }
        return Ok((!result.is_null()).then_some(grp.gr_gid));
    }
}

/// The supplementary groups of process `pid` (`Groups:` in
/// `/proc/<pid>/status`). Empty if the process is gone.
pub fn supplementary_groups(pid: i32) -> Vec<u32> {
    let Ok(text) = std::fs::read_to_string(format!("/proc/{pid}/status")) else {
        return Vec::new();
    };
    parse_groups_line(&text)
}

fn parse_groups_line(status: &str) -> Vec<u32> {
    status
        .lines()
        .find_map(|l| l.strip_prefix("Groups:"))
        .map(|rest| {
            rest.split_whitespace()
                .filter_map(|g| g.parse().ok())
                .collect()
        })
        .unwrap_or_default()
}

/// The access rule: root, the daemon's own user, or a member (primary or
/// supplementary) of the configured group.
#[derive(Debug, Clone)]
pub struct AccessPolicy {
    /// The daemon's effective uid (the service user).
    pub own_uid: u32,
    /// The configured group, if any: (name, gid).
    pub group: Option<(String, u32)>,
}

impl AccessPolicy {
    /// Allowed: `Ok(())`; refused: the reason sent to the peer.
    pub fn check(&self, peer: &PeerCred) -> Result<(), String> {
        if peer.uid == 0 || peer.uid == self.own_uid {
            return Ok(());
        }
        match &self.group {
            Some((name, gid)) => {
                if peer.gid == *gid || supplementary_groups(peer.pid).contains(gid) {
                    Ok(())
                } else {
                    Err(format!(
                        "permission denied: uid {} not in group {name}",
                        peer.uid
                    ))
                }
            }
            None => Err(format!(
                "permission denied: uid {} is not the service user (uid {}) and no ctl.group is configured",
                peer.uid, self.own_uid
            )),
        }
    }
}

/// The daemon's effective uid.
pub fn own_euid() -> u32 {
    // SAFETY: geteuid has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn groups_line() {
        let s = "Name:\tx\nUid:\t1\t1\t1\t1\nGroups:\t4 20 1001 \nVmPeak: 1\n";
        assert_eq!(parse_groups_line(s), vec![4, 20, 1001]);
        assert!(parse_groups_line("Groups:\n").is_empty());
        assert!(parse_groups_line("Name: x\n").is_empty());
    }

    #[test]
    fn root_group_resolves_and_nonsense_does_not() {
        assert_eq!(group_gid("root").unwrap(), Some(0));
        assert_eq!(group_gid("no-such-group-ibvsd-xyz").unwrap(), None);
    }

    #[test]
    fn policy() {
        let p = AccessPolicy {
            own_uid: 500,
            group: Some(("ops".into(), 77)),
        };
        let me = std::process::id() as i32;
        assert!(
            p.check(&PeerCred {
                pid: me,
                uid: 0,
                gid: 9
            })
            .is_ok()
        );
        assert!(
            p.check(&PeerCred {
                pid: me,
                uid: 500,
                gid: 9
            })
            .is_ok()
        );
        assert!(
            p.check(&PeerCred {
                pid: -1,
                uid: 42,
                gid: 77
            })
            .is_ok()
        );
        let e = p
            .check(&PeerCred {
                pid: -1,
                uid: 42,
                gid: 9,
            })
            .unwrap_err();
        assert_eq!(e, "permission denied: uid 42 not in group ops");
        let none = AccessPolicy {
            own_uid: 500,
            group: None,
        };
        assert!(
            none.check(&PeerCred {
                pid: -1,
                uid: 42,
                gid: 77
            })
            .is_err()
        );
    }
}
