//! The shipped systemd files: `systemd-analyze verify` accepts the unit
//! (pointed at the built binary, since /usr/bin/ibvsd is not installed
//! here), `systemd-sysusers` creates the service user from our snippet in a
//! scratch root, and the unit keeps the settings the design depends on.

use std::path::PathBuf;
use std::process::Command;

use crate::common::ctl::TempDir;

fn systemd_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("systemd")
}

fn unit_text() -> String {
    std::fs::read_to_string(systemd_dir().join("ibvsd.service")).expect("read ibvsd.service")
}

fn have(tool: &str) -> bool {
    Command::new(tool)
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
}

#[test]
fn systemd_analyze_verify_accepts_the_unit() {
    if !have("systemd-analyze") {
        eprintln!("SKIPPED: systemd-analyze is not installed");
        return;
    }
    let text = unit_text();
    let exec = "ExecStart=/usr/bin/ibvsd ";
    assert_eq!(
        text.matches(exec).count(),
        1,
        "one ExecStart on /usr/bin/ibvsd"
    );
    let dir = TempDir::new("unit");
    let unit = dir.join("ibvsd.service");
    std::fs::write(
        &unit,
        text.replace(exec, &format!("ExecStart={} ", env!("CARGO_BIN_EXE_ibvsd"))),
    )
    .unwrap();
    let o = Command::new("systemd-analyze")
        .arg("verify")
        .arg(&unit)
        .output()
        .expect("run systemd-analyze");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "systemd-analyze verify failed:\n{err}");
    // verify exits 0 on some warnings; none are expected for our unit.
    let unit_lines: Vec<&str> = err
        .lines()
        .filter(|l| l.contains("ibvsd.service"))
        .collect();
    assert!(unit_lines.is_empty(), "warnings about the unit:\n{err}");
}

#[test]
fn the_unit_keeps_what_the_design_needs() {
    let text = unit_text();
    let settings: Vec<&str> = text
        .lines()
        .map(str::trim)
        .filter(|l| !l.starts_with('#') && l.contains('='))
        .collect();
    for want in [
        "Type=notify",
        "NotifyAccess=main",
        "WatchdogSec=20s",
        "User=ibvsd",
        "Group=ibvsd",
        "SupplementaryGroups=dialout video",
        "ExecStart=/usr/bin/ibvsd run --config /etc/ibvsd/ibvsd.toml",
        "RuntimeDirectory=ibvsd",
        "RuntimeDirectoryMode=0750",
        "KillSignal=SIGTERM",
        "TimeoutStopSec=5",
        "Restart=on-failure",
        "RemoveIPC=no",
        "LimitRTPRIO=90",
        "LimitMEMLOCK=infinity",
        "RestrictAddressFamilies=AF_UNIX",
        "NoNewPrivileges=yes",
    ] {
        assert!(settings.contains(&want), "ibvsd.service lacks `{want}`");
    }
    assert!(
        !settings
            .iter()
            .any(|l| l.starts_with("PrivateTmp=") && !l.ends_with("=no")),
        "PrivateTmp would hide /tmp/iceoryx2 from monitors"
    );
    let rw = settings
        .iter()
        .find(|l| l.starts_with("ReadWritePaths="))
        .expect("ProtectSystem=strict needs ReadWritePaths for iceoryx2");
    assert!(rw.contains("/dev/shm") && rw.contains("/tmp"), "{rw}");
}

#[test]
fn sysusers_snippet_creates_the_service_user_in_a_scratch_root() {
    if !have("systemd-sysusers") {
        eprintln!("SKIPPED: systemd-sysusers is not installed");
        return;
    }
    let root = TempDir::new("sysusers");
    std::fs::create_dir_all(root.join("etc")).unwrap();
    std::fs::write(root.join("etc/passwd"), "root:x:0:0:root:/root:/bin/sh\n").unwrap();
    std::fs::write(
        root.join("etc/group"),
        "root:x:0:\ndialout:x:20:\nvideo:x:44:\n",
    )
    .unwrap();
    let o = Command::new("systemd-sysusers")
        .arg(format!("--root={}", root.0.display()))
        .arg(systemd_dir().join("ibvsd.sysusers.conf"))
        .output()
        .expect("run systemd-sysusers");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let passwd = std::fs::read_to_string(root.join("etc/passwd")).unwrap();
    let group = std::fs::read_to_string(root.join("etc/group")).unwrap();
    assert!(passwd.lines().any(|l| l.starts_with("ibvsd:")), "{passwd}");
    assert!(group.lines().any(|l| l.starts_with("ibvsd:")), "{group}");
    assert!(
        group.contains("dialout:x:20:ibvsd") && group.contains("video:x:44:ibvsd"),
        "{group}"
    );
}

#[test]
fn udev_rule_sets_the_u2d2_latency_timer() {
    let rule = std::fs::read_to_string(systemd_dir().join("99-ibvsd-u2d2.rules")).unwrap();
    let line = rule
        .lines()
        .find(|l| !l.starts_with('#') && l.contains("latency_timer"))
        .expect("a rule setting latency_timer");
    for want in [
        "ATTRS{idVendor}==\"0403\"",
        "ATTRS{idProduct}==\"6014\"",
        "ATTR{latency_timer}=\"1\"",
    ] {
        assert!(line.contains(want), "{line} lacks {want}");
    }
}
