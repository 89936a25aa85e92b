//! `ibvsd ctl` through the real binary: each verb against a live server,
//! the socket taken from --config, and the exit codes (0 accepted, 1
//! refused or no daemon, 2 usage or config error) with their messages.

use std::path::Path;
use std::process::{Command, Output};

use crate::common::ctl::{TempDir, serve};
use ibvsd::ctl::Request;

fn ctl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ibvsd"))
        .arg("ctl")
        .args(args)
        .env_remove("RUST_LOG")
        .output()
        .expect("run ibvsd ctl")
}

fn ctl_at(socket: &Path, args: &[&str]) -> Output {
    let mut all = vec!["--timeout", "20", "--socket", socket.to_str().unwrap()];
    all.extend_from_slice(args);
    ctl(&all)
}

fn out(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn err(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn every_verb_from_the_command_line() {
    let dir = TempDir::new("cli-verbs");
    let (server, fake) = serve(&dir, None);
    let s = server.socket_path();
    for verb in ["start", "stop", "hold", "teach"] {
        let o = ctl_at(s, &[verb]);
        assert_eq!(o.status.code(), Some(0), "{verb}: {}{}", out(&o), err(&o));
        assert_eq!(
            out(&o).trim(),
            format!(r#"{{"ok":true,"message":"did {verb}"}}"#)
        );
    }
    let o = ctl_at(s, &["set-desired", "-10.5,20,30,40,50,60,70,8e2"]);
    assert_eq!(o.status.code(), Some(0), "{}{}", out(&o), err(&o));
    let o = ctl_at(s, &["status"]);
    assert_eq!(o.status.code(), Some(0));
    let v: serde_json::Value = serde_json::from_str(&out(&o)).unwrap();
    assert_eq!(v["status"]["sequence"], 6);
    assert_eq!(
        fake.seen(),
        vec![
            Request::Start,
            Request::Stop,
            Request::Hold,
            Request::Teach,
            Request::SetDesired {
                corners: [[-10.5, 20.0], [30.0, 40.0], [50.0, 60.0], [70.0, 800.0]]
            },
            Request::Status,
        ]
    );
}

#[test]
fn the_socket_comes_from_the_config_file() {
    let dir = TempDir::new("cli-config");
    let (server, fake) = serve(&dir, None);
    let sim =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("config/sim.toml"))
            .unwrap();
    let text = sim.replace(
        "socket = \"/tmp/ibvsd-sim/ctl.sock\"",
        &format!("socket = \"{}\"", server.socket_path().display()),
    );
    assert_ne!(text, sim, "config/sim.toml changed its [ctl] socket line");
    let cfg = dir.join("ibvsd.toml");
    std::fs::write(&cfg, text).unwrap();
    let o = ctl(&["--config", cfg.to_str().unwrap(), "hold"]);
    assert_eq!(o.status.code(), Some(0), "{}{}", out(&o), err(&o));
    assert_eq!(fake.seen(), vec![Request::Hold]);
}

#[test]
fn refusals_and_usage_errors_have_their_exit_codes() {
    let dir = TempDir::new("cli-codes");
    // No daemon.
    let o = ctl_at(&dir.join("absent.sock"), &["status"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        err(&o).contains("ibvsd is not running (no socket at this path)"),
        "{}",
        err(&o)
    );
    // Bad corners never leave the client.
    for (arg, want) in [
        ("1,2,3", "expected 8 comma-separated numbers"),
        ("1,2,3,4,5,6,7,NaN", "value 8 (`NaN`) is not finite"),
        ("1,2,3,4,5,6,7,x", "value 8 (`x`) is not a number"),
    ] {
        let o = ctl_at(&dir.join("absent.sock"), &["set-desired", arg]);
        assert_eq!(o.status.code(), Some(2), "{arg}");
        assert!(err(&o).contains(want), "{arg}: {}", err(&o));
    }
    let o = ctl_at(&dir.join("absent.sock"), &["launch"]);
    assert_eq!(o.status.code(), Some(2));
    let o = ctl(&[
        "--config",
        dir.join("missing.toml").to_str().unwrap(),
        "status",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(err(&o).contains("missing.toml"), "{}", err(&o));
    // A refusal by the daemon: exit 1, the reply on stdout.
    let (server, _queue) = ibvsd::ctl::CtlServer::spawn_with(
        &crate::common::ctl::ctl_config(&dir.join("ctl.sock"), None),
        ibvsd::ctl::ServerOptions {
            answer_timeout: std::time::Duration::from_millis(200),
            ..crate::common::ctl::opts()
        },
    )
    .unwrap();
    let o = ctl_at(server.socket_path(), &["start"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        out(&o).contains(r#""ok":false"#) && out(&o).contains("did not answer"),
        "{}",
        out(&o)
    );
}

#[test]
fn sim_reaches_the_sim_daemons_socket_and_absence_names_every_socket_tried() {
    use ibvsd::config::{Config, CtlConfig};
    let sim = Config::embedded_sim().unwrap().ctl.socket;
    let robot = CtlConfig::default().socket;
    for s in [&sim, &robot] {
        assert!(
            std::os::unix::net::UnixStream::connect(s).is_err(),
            "a daemon listens on {}: stop it to run this test",
            s.display()
        );
    }
    // Nobody there: --sim names the sim socket; no option names both.
    let o = ctl(&["--timeout", "20", "--sim", "status"]);
    assert_eq!(o.status.code(), Some(1), "{}", err(&o));
    assert!(
        err(&o).contains(&format!("{}: ibvsd is not running", sim.display())),
        "{}",
        err(&o)
    );
    let o = ctl(&["--timeout", "20", "status"]);
    assert_eq!(o.status.code(), Some(1), "{}", err(&o));
    let e = err(&o);
    assert!(e.contains("no ibvsd answers on any socket tried"), "{e}");
    assert!(
        e.contains(&robot.display().to_string()) && e.contains(&sim.display().to_string()),
        "{e}"
    );
    // A daemon on the sim socket: --sim reaches it, and so does the
    // fallback after the robot's socket.
    std::fs::create_dir_all(sim.parent().unwrap()).unwrap();
    let (server, queue) = ibvsd::ctl::CtlServer::spawn_with(
        &crate::common::ctl::ctl_config(&sim, None),
        crate::common::ctl::opts(),
    )
    .unwrap();
    let fake = crate::common::ctl::FakeLoop::spawn(queue);
    let a = ctl(&["--timeout", "20", "--sim", "status"]);
    let b = ctl(&["--timeout", "20", "hold"]);
    let seen = fake.seen();
    drop(fake);
    drop(server);
    assert_eq!(a.status.code(), Some(0), "{}{}", out(&a), err(&a));
    assert_eq!(b.status.code(), Some(0), "{}{}", out(&b), err(&b));
    assert_eq!(seen, vec![Request::Status, Request::Hold]);
    // --sim picks the socket: with --socket it is a usage error.
    let o = ctl(&["--sim", "--socket", "/tmp/x.sock", "status"]);
    assert_eq!(o.status.code(), Some(2), "{}", err(&o));
}
