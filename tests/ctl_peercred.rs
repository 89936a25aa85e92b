//! Who may command the daemon, with real second users: a user outside
//! `ctl.group` is refused both by the socket mode and, if the mode is
//! loosened, by the SO_PEERCRED check; members (primary or supplementary
//! group) are served. The client is the real `ibvsd ctl` binary run under
//! `setpriv` as that user.
//!
//! Needs root to create the users and switch to them (CI runs as root);
//! otherwise each test says so and returns.

mod ctl_common;

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::Path;
use std::process::{Command, Output};
use std::sync::OnceLock;

use ctl_common::{TempDir, serve};
use ibvsd::ctl::Request;

const GROUP: &str = "ibvsd-test-ops";
const OUTSIDER: &str = "ibvsd-test-outsider";
const MEMBER: &str = "ibvsd-test-member";

#[derive(Debug)]
struct Ids {
    ops_gid: u32,
    outsider: (u32, u32),
    member: (u32, u32),
}

fn is_root() -> bool {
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
/// /etc/passwd and tests run in parallel).
fn ids() -> Option<&'static Ids> {
    static IDS: OnceLock<Option<Ids>> = OnceLock::new();
    IDS.get_or_init(|| {
        if !is_root() {
            eprintln!("SKIPPED: peer-credential tests need root to create users (CI runs as root)");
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
        Some(Ids {
            ops_gid,
            outsider: (id("-u", OUTSIDER), id("-g", OUTSIDER)),
            member: (id("-u", MEMBER), id("-g", MEMBER)),
        })
    })
    .as_ref()
}

/// `ibvsd ctl --socket SOCKET status` as uid/gid with exactly `groups`.
fn ctl_as(socket: &Path, uid: u32, gid: u32, groups: &[u32]) -> Output {
    let mut cmd = Command::new("setpriv");
    cmd.arg(format!("--reuid={uid}"))
        .arg(format!("--regid={gid}"));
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
        .arg("status")
        .env_remove("RUST_LOG")
        .output()
        .expect("run setpriv ibvsd ctl")
}

fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn socket_belongs_to_the_configured_group() {
    let Some(ids) = ids() else { return };
    let dir = TempDir::new("peer-group");
    let (server, _fake) = serve(&dir, Some(GROUP));
    let m = std::fs::metadata(server.socket_path()).unwrap();
    assert_eq!(m.gid(), ids.ops_gid);
    assert_eq!(m.permissions().mode() & 0o777, 0o660);
}

#[test]
fn an_outsider_cannot_even_connect_through_mode_0660() {
    let Some(ids) = ids() else { return };
    let dir = TempDir::new("peer-mode");
    let (server, fake) = serve(&dir, Some(GROUP));
    let o = ctl_as(server.socket_path(), ids.outsider.0, ids.outsider.1, &[]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "stdout {out} stderr {err}");
    assert!(err.contains("permission denied connecting"), "{err}");
    assert!(fake.seen().is_empty());
}

#[test]
fn an_outsider_is_refused_by_peer_credentials_even_on_a_world_writable_socket() {
    let Some(ids) = ids() else { return };
    let dir = TempDir::new("peer-cred");
    let (server, fake) = serve(&dir, Some(GROUP));
    // A mistake (or a umask race) opened the socket to everyone.
    std::fs::set_permissions(server.socket_path(), std::fs::Permissions::from_mode(0o666)).unwrap();
    let o = ctl_as(server.socket_path(), ids.outsider.0, ids.outsider.1, &[]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "stdout {out} stderr {err}");
    let reply: serde_json::Value = serde_json::from_str(&out).expect("reply JSON on stdout");
    assert_eq!(reply["ok"], false);
    assert_eq!(
        reply["message"],
        format!(
            "permission denied: uid {} not in group {GROUP}",
            ids.outsider.0
        )
    );
    assert!(
        fake.seen().is_empty(),
        "a refused peer's command reached the loop"
    );
}

#[test]
fn a_member_by_supplementary_group_is_served() {
    let Some(ids) = ids() else { return };
    let dir = TempDir::new("peer-member");
    let (server, fake) = serve(&dir, Some(GROUP));
    assert_ne!(
        ids.member.1, ids.ops_gid,
        "the member's primary group is its own"
    );
    let o = ctl_as(
        server.socket_path(),
        ids.member.0,
        ids.member.1,
        &[ids.ops_gid],
    );
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(0), "stdout {out} stderr {err}");
    let reply: serde_json::Value = serde_json::from_str(&out).expect("reply JSON");
    assert_eq!(reply["ok"], true);
    assert_eq!(reply["status"]["mode"], "idle");
    assert!(
        out.contains("\n  \"status\""),
        "status is pretty-printed: {out}"
    );
    assert_eq!(fake.seen(), vec![Request::Status]);
}

#[test]
fn a_member_by_primary_group_is_served_and_the_group_alone_decides() {
    let Some(ids) = ids() else { return };
    let dir = TempDir::new("peer-primary");
    let (server, fake) = serve(&dir, Some(GROUP));
    std::fs::set_permissions(server.socket_path(), std::fs::Permissions::from_mode(0o666)).unwrap();
    // The outsider's uid with the group as primary gid: admitted (the rule
    // is group membership, not a list of users) ...
    let o = ctl_as(server.socket_path(), ids.outsider.0, ids.ops_gid, &[]);
    assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));
    // ... and the member's uid without the group: refused.
    let o = ctl_as(server.socket_path(), ids.member.0, ids.member.1, &[]);
    let (out, _) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{out}");
    assert!(
        out.contains(&format!("uid {} not in group {GROUP}", ids.member.0)),
        "{out}"
    );
    assert_eq!(fake.seen(), vec![Request::Status]);
}

#[test]
fn without_a_group_only_root_and_the_service_user_are_served() {
    let Some(ids) = ids() else { return };
    let dir = TempDir::new("peer-nogroup");
    let (server, fake) = serve(&dir, None);
    std::fs::set_permissions(server.socket_path(), std::fs::Permissions::from_mode(0o666)).unwrap();
    let o = ctl_as(
        server.socket_path(),
        ids.member.0,
        ids.ops_gid,
        &[ids.ops_gid],
    );
    let (out, _) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{out}");
    assert!(out.contains("no ctl.group is configured"), "{out}");
    // Root (the test itself, also the server's own euid here) is served.
    let r = ibvsd::ctl::request(
        server.socket_path(),
        &Request::Status,
        std::time::Duration::from_secs(20),
    )
    .unwrap();
    assert!(r.ok);
    assert_eq!(fake.seen(), vec![Request::Status]);
}
