//! `ibvs-sim servos --faults PLAN`: a fault plan loaded by the binary is
//! observable on the wire; a bad plan is refused with its file name.

use std::io::{BufRead, BufReader, Read, Write};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use ibvs_sim::servos::protocol::{ParseEvent, Parser, encode_instruction, inst};

fn pings(port: &mut serialport::TTYPort, id: u8) -> bool {
    port.write_all(&encode_instruction(id, inst::PING, &[]))
        .unwrap();
    let mut parser = Parser::new();
    let deadline = Instant::now() + Duration::from_millis(300);
    let mut buf = [0u8; 64];
    while Instant::now() < deadline {
        if let Ok(n) = port.read(&mut buf) {
            parser.push(&buf[..n]);
            if let Some(ParseEvent::Packet(p)) = parser.next_event() {
                return p.id == id;
            }
        }
    }
    false
}

#[test]
fn fault_plan_from_the_command_line() {
    let dir = std::env::temp_dir().join(format!("ibvs-sim-plan-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let plan = dir.join("plan.toml");
    std::fs::write(
        &plan,
        "[[faults]]\nkind = \"unplug\"\nid = 13\n\n[[faults]]\nkind = \"drop_replies\"\nid = 11\nmode = \"once\"\n",
    )
    .unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_ibvs-sim"))
        .args(["servos", "--faults"])
        .arg(&plan)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let mut port = serialport::new(line.trim(), 1_000_000)
        .timeout(Duration::from_millis(5))
        .open_native()
        .unwrap();
    let results = [
        pings(&mut port, 11),
        pings(&mut port, 11),
        pings(&mut port, 12),
        pings(&mut port, 13),
    ];
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) };
    let status = child.wait().unwrap();
    assert_eq!(results, [false, true, true, false]);
    assert!(status.success(), "exit on SIGINT: {status:?}");

    // A bad plan: refused, naming the file.
    let bad = dir.join("bad.json");
    std::fs::write(&bad, r#"{"faults":[{"kind":"corrupt_crc","every":0}]}"#).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_ibvs-sim"))
        .args(["servos", "--faults"])
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.json") && err.contains("every"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn version_is_printed() {
    // A papercut of issue 16: `ibvs-sim --version` failed.
    let out = Command::new(env!("CARGO_BIN_EXE_ibvs-sim"))
        .arg("--version")
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        text.trim(),
        format!("ibvs-sim {}", env!("CARGO_PKG_VERSION"))
    );
}
