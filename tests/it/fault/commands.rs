//! Fault campaign, command rows: operator commands to the running daemon
//! (lockstep, real socket) from a user outside `ctl.group` and from a
//! member, as real second users: the real `ibvsd ctl` binary under
//! `setpriv`. The outsider is refused twice over (socket mode 0660, then
//! SO_PEERCRED on a socket loosened to 0666) and the mock's goal log shows
//! the arm never moved on its command; the member's `start` moves it.
//!
//! Needs root to create the users (CI runs as root); otherwise each test
//! prints why it skips and returns.

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::Output;

use crate::common::fault::{Lockstep, Row, campaign_config, record, unique};
use crate::common::users::{GROUP, ctl_as, text, users};
use ibvsd::ctl::Request;
use ibvsd::telemetry::Mode;

/// A folder other users can traverse, for the socket.
struct Dir(PathBuf);

impl Dir {
    fn new() -> Dir {
        let d = std::env::temp_dir().join(unique("ibvsd-fault-cmd"));
        std::fs::create_dir_all(&d).unwrap();
        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o755)).unwrap();
        Dir(d)
    }
}

impl Drop for Dir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// `ibvsd ctl ARGS` as `who` with exactly `groups`, while `l` cycles.
fn ctl_while_cycling(
    l: &mut Lockstep,
    socket: &Path,
    who: (u32, u32),
    groups: &[u32],
    args: &[&str],
) -> Output {
    let mut cmd = ctl_as(socket, who, groups, args);
    let child = std::thread::spawn(move || cmd.output().expect("run setpriv ibvsd ctl"));
    while !child.is_finished() {
        l.d.control.cycle();
    }
    child.join().unwrap()
}

/// stdout then stderr.
fn both(o: &Output) -> String {
    let (out, err) = text(o);
    out + &err
}

/// The daemon servoing, then held by root: idle, arm still.
fn held_daemon(dir: &Dir) -> (Lockstep, PathBuf) {
    let mut cfg = campaign_config();
    cfg.ctl.socket = dir.0.join("ctl.sock");
    cfg.ctl.group = Some(GROUP.into());
    let mut l = Lockstep::new(&cfg, false);
    l.run(50);
    assert!(l.ask(Request::Hold).ok);
    l.run(5);
    assert_eq!(l.mode(), Mode::Idle);
    (l, cfg.ctl.socket)
}

#[test]
fn a_disallowed_user_cannot_start_the_arm() {
    let Some(ids) = users() else { return };
    let dir = Dir::new();
    let (mut l, sock) = held_daemon(&dir);
    let from = l.next_cycle();
    // Gate 1: socket mode 0660, group ctl.group.
    let o = ctl_while_cycling(&mut l, &sock, ids.outsider, &[], &["start"]);
    assert_eq!(o.status.code(), Some(1), "{}", both(&o));
    assert!(
        both(&o).contains("permission denied connecting"),
        "{}",
        both(&o)
    );
    // Gate 2: the socket opened to everyone by mistake: SO_PEERCRED.
    std::fs::set_permissions(&sock, std::fs::Permissions::from_mode(0o666)).unwrap();
    let mut refusals = Vec::new();
    for args in [vec!["start"], vec!["teach"], vec!["stop"]] {
        let o = ctl_while_cycling(&mut l, &sock, ids.outsider, &[], &args);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {}", both(&o));
        let reply: serde_json::Value = serde_json::from_slice(&o.stdout).expect("reply JSON");
        assert_eq!(reply["ok"], false);
        let msg = reply["message"].as_str().unwrap().to_owned();
        assert!(
            msg.contains(&format!("uid {} not in group {GROUP}", ids.outsider.0)),
            "{msg}"
        );
        refusals.push(msg);
    }
    l.run(100);
    assert_eq!(l.mode(), Mode::Idle, "nothing changed");
    l.assert_still_since(from, "outsider's start");
    let o = l.outcome(from);
    let mut row = Row::new(
        "commands",
        "start/teach/stop from a user outside ctl.group",
        "reject",
    )
    .with_outcome(&o);
    row.cycles_to_safe = None;
    row.observed = format!(
        "socket 0660: \"permission denied connecting\"; socket loosened to 0666: refused by SO_PEERCRED (\"{}\"); mode stays idle",
        refusals[0]
    );
    row.wall_ms = Some(l.wall_ms());
    record(&row);
}

#[test]
fn an_allowed_user_can_start_the_arm() {
    let Some(ids) = users() else { return };
    let dir = Dir::new();
    let (mut l, sock) = held_daemon(&dir);
    let from = l.next_cycle();
    let o = ctl_while_cycling(&mut l, &sock, ids.member, &[ids.ops_gid], &["start"]);
    assert_eq!(o.status.code(), Some(0), "{}", both(&o));
    let reply: serde_json::Value = serde_json::from_slice(&o.stdout).expect("reply JSON");
    assert_eq!(reply["ok"], true);
    l.run(50);
    assert_eq!(l.mode(), Mode::Servoing);
    let o = l.outcome(from);
    assert!(o.nonzero_applied, "the member's start moved the arm");
    let mut row = Row::new(
        "commands",
        "start from a member of ctl.group (supplementary group)",
        "accept",
    )
    .with_outcome(&o);
    row.cycles_to_safe = None;
    row.nonzero_allowed = "yes: an accepted start servoes";
    row.observed = format!(
        "accepted: \"{}\"; servoing",
        reply["message"].as_str().unwrap()
    );
    row.wall_ms = Some(l.wall_ms());
    record(&row);
}
