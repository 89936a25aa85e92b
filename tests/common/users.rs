//! Real second users for the operator-access tests: a group and two
//! system users, one outside it and one a supplementary member, created
//! once per test process (idempotent across runs), and the real `ibvsd ctl`
//! binary run as one of them under `setpriv`.
//!
//! Needs root to create users and switch to them (CI runs as root); without
//! it [`users`] says so once and returns `None`, and each test returns.
#![allow(dead_code)]

use std::path::Path;
use std::process::{Command, Output};
use std::sync::OnceLock;

/// The operators' group (`ctl.group` in the tests).
pub const GROUP: &str = "ibvsd-test-ops";
/// A user outside [`GROUP`].
pub const OUTSIDER: &str = "ibvsd-test-outsider";
/// A user with [`GROUP`] as a supplementary group.
pub const MEMBER: &str = "ibvsd-test-member";

/// The ids of [`GROUP`], [`OUTSIDER`] and [`MEMBER`]: (uid, primary gid).
#[derive(Debug)]
pub struct Users {
    pub ops_gid: u32,
    pub outsider: (u32, u32),
    pub member: (u32, u32),
}

pub fn is_root() -> bool {
    // SAFETY: geteuid has no preconditions.
    unsafe { libc::geteuid() == 0 }
}

fn run(cmd: &str, args: &[&str]) -> Output {
    Command::new(cmd)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("{cmd}: {e}"))
}

fn id(flag: &str, user: &str) -> u32 {
    let o = run("id", &[flag, user]);
    assert!(
        o.status.success(),
        "id {flag} {user}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).trim().parse().unwrap()
}

/// Creates the group and the two users once (serialised: useradd locks
/// /etc/passwd and tests run in parallel); `None` when not root.
pub fn users() -> Option<&'static Users> {
    static USERS: OnceLock<Option<Users>> = OnceLock::new();
    USERS
        .get_or_init(|| {
            if !is_root() {
                eprintln!(
                    "SKIPPED: operator-access tests need root to create users (CI runs as root)"
                );
                return None;
            }
            if !run("getent", &["group", GROUP]).status.success() {
                let o = run("groupadd", &["--system", GROUP]);
                assert!(
                    o.status.success(),
                    "groupadd: {}",
                    String::from_utf8_lossy(&o.stderr)
                );
            }
            for (user, extra) in [(OUTSIDER, None), (MEMBER, Some(GROUP))] {
                if !run("getent", &["passwd", user]).status.success() {
                    let mut args = vec![
                        "--system",
                        "--no-create-home",
                        "--user-group",
                        "--shell",
                        "/usr/sbin/nologin",
                    ];
                    if let Some(g) = extra {
                        args.extend(["--groups", g]);
                    }
                    args.push(user);
                    let o = run("useradd", &args);
                    assert!(
                        o.status.success(),
                        "useradd {user}: {}",
                        String::from_utf8_lossy(&o.stderr)
                    );
                }
            }
            let ops_gid = ibvsd::ctl::access::group_gid(GROUP)
                .unwrap()
                .expect("group exists now");
            Some(Users {
                ops_gid,
                outsider: (id("-u", OUTSIDER), id("-g", OUTSIDER)),
                member: (id("-u", MEMBER), id("-g", MEMBER)),
            })
        })
        .as_ref()
}

/// `ibvsd ctl --timeout 20 --socket SOCKET ARGS` as `who` = (uid, gid)
/// with exactly `groups` as supplementary groups.
pub fn ctl_as(socket: &Path, who: (u32, u32), groups: &[u32], args: &[&str]) -> Command {
    let mut cmd = Command::new("setpriv");
    cmd.arg(format!("--reuid={}", who.0))
        .arg(format!("--regid={}", who.1));
    if groups.is_empty() {
        cmd.arg("--clear-groups");
    } else {
        let list: Vec<String> = groups.iter().map(u32::to_string).collect();
        cmd.arg(format!("--groups={}", list.join(",")));
    }
    cmd.arg("--")
        .arg(env!("CARGO_BIN_EXE_ibvsd"))
        .args(["ctl", "--timeout", "20", "--socket"])
        .arg(socket)
        .args(args)
        .env_remove("RUST_LOG");
    cmd
}

/// stdout and stderr of a finished command, as text.
pub fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}
