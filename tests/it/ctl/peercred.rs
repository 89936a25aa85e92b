//! Who may command the daemon, with real second users: a user outside
//! `ctl.group` is refused both by the socket mode and, if the mode is
//! loosened, by the SO_PEERCRED check; members (primary or supplementary
//! group) are served. The client is the real `ibvsd ctl` binary run under
//! `setpriv` as that user.
//!
//! Needs root to create the users and switch to them (CI runs as root);
//! otherwise each test says so and returns.

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::Path;
use std::process::Output;

use crate::common::ctl::{TempDir, serve};
use crate::common::users::{GROUP, ctl_as, text, users};
use ibvsd::ctl::Request;

/// `ibvsd ctl status` on `socket` as uid/gid with exactly `groups`.
fn ctl_status_as(socket: &Path, uid: u32, gid: u32, groups: &[u32]) -> Output {
    ctl_as(socket, (uid, gid), groups, &["status"])
        .output()
        .expect("run setpriv ibvsd ctl")
}

#[test]
fn socket_belongs_to_the_configured_group() {
    let Some(ids) = users() else { return };
    let dir = TempDir::new("peer-group");
    let (server, _fake) = serve(&dir, Some(GROUP));
    let m = std::fs::metadata(server.socket_path()).unwrap();
    assert_eq!(m.gid(), ids.ops_gid);
    assert_eq!(m.permissions().mode() & 0o777, 0o660);
}

#[test]
fn an_outsider_cannot_even_connect_through_mode_0660() {
    let Some(ids) = users() else { return };
    let dir = TempDir::new("peer-mode");
    let (server, fake) = serve(&dir, Some(GROUP));
    let o = ctl_status_as(server.socket_path(), ids.outsider.0, ids.outsider.1, &[]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "stdout {out} stderr {err}");
    assert!(err.contains("permission denied connecting"), "{err}");
    assert!(fake.seen().is_empty());
}

#[test]
fn an_outsider_is_refused_by_peer_credentials_even_on_a_world_writable_socket() {
    let Some(ids) = users() else { return };
    let dir = TempDir::new("peer-cred");
    let (server, fake) = serve(&dir, Some(GROUP));
    // A mistake (or a umask race) opened the socket to everyone.
    std::fs::set_permissions(server.socket_path(), std::fs::Permissions::from_mode(0o666)).unwrap();
    let o = ctl_status_as(server.socket_path(), ids.outsider.0, ids.outsider.1, &[]);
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
    let Some(ids) = users() else { return };
    let dir = TempDir::new("peer-member");
    let (server, fake) = serve(&dir, Some(GROUP));
    assert_ne!(
        ids.member.1, ids.ops_gid,
        "the member's primary group is its own"
    );
    let o = ctl_status_as(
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
    let Some(ids) = users() else { return };
    let dir = TempDir::new("peer-primary");
    let (server, fake) = serve(&dir, Some(GROUP));
    std::fs::set_permissions(server.socket_path(), std::fs::Permissions::from_mode(0o666)).unwrap();
    // The outsider's uid with the group as primary gid: admitted (the rule
    // is group membership, not a list of users) ...
    let o = ctl_status_as(server.socket_path(), ids.outsider.0, ids.ops_gid, &[]);
    assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));
    // ... and the member's uid without the group: refused.
    let o = ctl_status_as(server.socket_path(), ids.member.0, ids.member.1, &[]);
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
    let Some(ids) = users() else { return };
    let dir = TempDir::new("peer-nogroup");
    let (server, fake) = serve(&dir, None);
    std::fs::set_permissions(server.socket_path(), std::fs::Permissions::from_mode(0o666)).unwrap();
    let o = ctl_status_as(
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
