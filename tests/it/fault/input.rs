//! Fault campaign, input rows: 50 malformed configs and 50 malformed
//! operator commands, generated with proptest from the shipped sim config
//! and from the protocol's valid shapes. Every config is refused with a
//! message naming the file and the key; every command is refused by the
//! running daemon (lockstep, real socket) with a reason, and changes
//! nothing: mode, goal and the mock's goal log stay as they were.

use std::io::{Read, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::common::fault::{Lockstep, Row, campaign_config, record};
use ibvsd::config::Config;
use ibvsd::ctl::{MAX_REQUEST_BYTES, Reply, Request};
use ibvsd::telemetry::Mode;
use proptest::prelude::*;
use proptest::test_runner::{Config as PtConfig, TestRunner};

const CASES: u32 = 50;

fn sim_toml() -> String {
    std::fs::read_to_string(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config/sim.toml"))
        .unwrap()
}

/// `key = value` lines of the config (single-line values), with the key.
fn key_lines(text: &str) -> Vec<(usize, String)> {
    text.lines()
        .enumerate()
        .filter_map(|(i, l)| {
            let l = l.split('#').next().unwrap().trim();
            let (k, v) = l.split_once('=')?;
            let (k, v) = (k.trim(), v.trim());
            let single = !v.is_empty() && (!v.starts_with('[') || v.ends_with(']'));
            (k.chars()
                .all(|c| c.is_ascii_lowercase() || c == '_' || c.is_ascii_digit())
                && !k.is_empty()
                && single)
                .then(|| (i, k.to_owned()))
        })
        .collect()
}

/// Values out of range for keys whose range is checked: (key, bad line).
const OUT_OF_RANGE: &[(&str, &str)] = &[
    ("rate_hz", "rate_hz = 0.0"),
    ("rate_hz", "rate_hz = 5000.0"),
    ("rt_priority", "rt_priority = 120"),
    ("frame_rate", "frame_rate = 0"),
    ("timeout_ms", "timeout_ms = 0"),
    ("fx", "fx = -686.0"),
    ("gain", "gain = -1.0"),
    ("feature_timeout_s", "feature_timeout_s = 0.0001"),
    ("convergence_px", "convergence_px = -1.0"),
    ("max_joint_speed", "max_joint_speed = [9.0, 9.0, 9.0, 9.0]"),
    ("max_bus_errors", "max_bus_errors = 0"),
    ("bus_watchdog_ms", "bus_watchdog_ms = 30"),
    ("cycle_deadline_us", "cycle_deadline_us = 9000"),
    ("return_delay_us", "return_delay_us = 3"),
    ("baud", "baud = 12345"),
    ("ids", "ids = [11, 11, 13, 14]"),
    ("render_every", "render_every = 0"),
    ("subscriber_buffer", "subscriber_buffer = 0"),
    ("q0", "q0 = [0.1, 0.05, -0.45, 9.0]"),
    ("tea_bag_size", "tea_bag_size = [0.0, 0.05]"),
];

/// A malformed config: (kind, what the message must name — the key, or
/// for a TOML syntax error its line — and the text).
fn malformed_config() -> impl Strategy<Value = (&'static str, String, String)> {
    let text = sim_toml();
    let lines: Vec<String> = text.lines().map(str::to_owned).collect();
    let keys = key_lines(&text);
    let n = keys.len();
    (0..4u8, 0..n, 0..OUT_OF_RANGE.len()).prop_map(move |(kind, k, r)| {
        let (line, key) = &keys[k];
        let mut out = lines.clone();
        let kind = match kind {
            0 => {
                // Wrong type: a string where a number/array/table is
                // expected, a number where a string is.
                let v = out[*line].split_once('=').unwrap().1.trim().to_owned();
                let bad = if v.starts_with('"') {
                    "12345"
                } else {
                    "\"oops\""
                };
                out[*line] = format!("{key} = {bad}");
                "wrong type"
            }
            1 => {
                out[*line] = out[*line].replacen(key.as_str(), &format!("{key}_typo"), 1);
                "unknown key"
            }
            2 => {
                let (k, bad) = OUT_OF_RANGE[r];
                let i = lines
                    .iter()
                    .position(|l| l.trim_start().starts_with(&format!("{k} =")))
                    .unwrap_or_else(|| panic!("{k} not in config/sim.toml"));
                out[i] = bad.to_owned();
                return ("out of range", k.to_owned(), out.join("\n"));
            }
            _ => {
                out.insert(*line + 1, out[*line].clone());
                // A TOML syntax error: named by file:line (1-based).
                return (
                    "duplicate key",
                    format!("fuzz.toml:{}:", line + 2),
                    out.join("\n"),
                );
            }
        };
        (kind, key.clone(), out.join("\n"))
    })
}

#[test]
fn fifty_malformed_configs_are_refused_naming_the_key() {
    let mut runner = TestRunner::new(PtConfig {
        cases: CASES,
        failure_persistence: None,
        ..PtConfig::default()
    });
    let seen = std::sync::Mutex::new(Vec::new());
    runner
        .run(&malformed_config(), |(kind, key, text)| {
            let err = match Config::from_str(&text, "fuzz.toml") {
                Ok(_) => return Err(TestCaseError::fail(format!("{kind} {key}: accepted"))),
                Err(e) => e.to_string(),
            };
            prop_assert!(
                err.contains("fuzz.toml"),
                "{kind} {key}: no file name: {err}"
            );
            prop_assert!(err.contains(key.as_str()), "{kind} {key}: not named: {err}");
            seen.lock().unwrap().push((kind, key, err));
            Ok(())
        })
        .unwrap();
    let seen = seen.into_inner().unwrap();
    assert_eq!(seen.len(), CASES as usize);
    let count = |k: &str| seen.iter().filter(|(kind, ..)| *kind == k).count();
    let example = |k: &str| {
        seen.iter()
            .find(|(kind, ..)| *kind == k)
            .map_or(String::new(), |(_, _, e)| {
                e.lines().next().unwrap_or("").to_owned()
            })
    };
    let mut row = Row::new(
        "input",
        "50 malformed configs (proptest mutations of config/sim.toml)",
        "reject",
    );
    row.nonzero_allowed = "n/a: the daemon never starts";
    row.observed = format!(
        "all {} refused naming file and key: {} wrong type, {} unknown key, {} out of range, {} duplicate key; e.g. \"{}\"",
        seen.len(),
        count("wrong type"),
        count("unknown key"),
        count("out of range"),
        count("duplicate key"),
        example("out of range")
    );
    record(&row);
}

/// A malformed operator request (bytes on the wire) and what kind it is.
fn malformed_command() -> impl Strategy<Value = (&'static str, Vec<u8>)> {
    let verb =
        "[a-z-]{1,12}".prop_filter("not a verb", |v| !ibvsd::ctl::VERBS.contains(&v.as_str()));
    let pair = prop::collection::vec(-1e4f64..1e4, 2);
    prop_oneof![
        verb.prop_map(|v| ("unknown verb", format!(r#"{{"cmd":"{v}"}}"#).into_bytes())),
        prop::collection::vec(pair.clone(), 0..8)
            .prop_filter("not 4", |c| c.len() != 4)
            .prop_map(|c| (
                "wrong corner count",
                serde_json::to_vec(&serde_json::json!({"cmd":"set-desired","corners":c})).unwrap()
            )),
        (
            prop::collection::vec(-1e4f64..1e4, 0..5).prop_filter("not a pair", |p| p.len() != 2),
            0..4usize
        )
            .prop_map(|(bad, i)| {
                let mut c = vec![serde_json::json!([10.0, 10.0]); 4];
                c[i] = serde_json::json!(bad);
                (
                    "bad corner",
                    serde_json::to_vec(&serde_json::json!({"cmd":"set-desired","corners":c}))
                        .unwrap(),
                )
            }),
        (2000.0f64..1e9, 0..4usize).prop_map(|(far, i)| {
            let mut c = vec![[100.0, 100.0]; 4];
            c[i] = [far, 100.0];
            (
                "corner outside the image",
                serde_json::to_vec(&serde_json::json!({"cmd":"set-desired","corners":c})).unwrap(),
            )
        }),
        prop::sample::select(vec!["start", "stop", "hold", "teach", "status"]).prop_map(|v| (
            "extra field",
            format!(r#"{{"cmd":"{v}","speed":9}}"#).into_bytes()
        )),
        (1usize..30).prop_map(|n| {
            let full = br#"{"cmd":"set-desired","corners":[[1,2],[3,4],[5,6],[7,8]]}"#;
            ("truncated JSON", full[..n.min(full.len() - 2)].to_vec())
        }),
        prop::sample::select(vec!["[\"start\"]", "42", "\"start\"", "null", "true", ""])
            .prop_map(|v| ("not an object", v.as_bytes().to_vec())),
        prop::collection::vec(any::<u8>(), 1..40).prop_map(|mut b| {
            b.insert(0, 0xff);
            ("not UTF-8", b)
        }),
        Just(("oversized", vec![b' '; MAX_REQUEST_BYTES + 10])),
    ]
}

/// Raw bytes to the socket, the reply back (while `l` keeps cycling).
fn send_raw(l: &mut Lockstep, socket: &Path, bytes: Vec<u8>) -> Reply {
    let socket = socket.to_path_buf();
    let client = std::thread::spawn(move || {
        let mut s = UnixStream::connect(&socket).expect("connect");
        s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
        let _ = s.write_all(&bytes);
        let _ = s.shutdown(std::net::Shutdown::Write);
        let mut buf = Vec::new();
        let _ = s.read_to_end(&mut buf);
        buf
    });
    while !client.is_finished() {
        l.d.control.cycle();
    }
    let buf = client.join().unwrap();
    serde_json::from_slice(&buf)
        .unwrap_or_else(|e| panic!("reply not JSON ({e}): {}", String::from_utf8_lossy(&buf)))
}

#[test]
fn fifty_malformed_commands_are_refused_and_change_nothing() {
    let cfg = campaign_config();
    let socket = cfg.ctl.socket.clone();
    let mut l = Lockstep::new(&cfg, false);
    l.run(50);
    assert!(l.ask(Request::Hold).ok);
    l.run(2);
    let goal = l.d.control.goal().s_star;
    let from = l.next_cycle();
    let mut runner = TestRunner::new(PtConfig {
        cases: CASES,
        failure_persistence: None,
        ..PtConfig::default()
    });
    let cell = std::cell::RefCell::new((&mut l, Vec::new()));
    runner
        .run(&malformed_command(), |(kind, bytes)| {
            let mut guard = cell.borrow_mut();
            let (l, seen) = &mut *guard;
            if kind != "corner outside the image" {
                let parsed = Request::parse(&bytes);
                prop_assert!(parsed.is_err(), "{kind}: parsed as {parsed:?}");
            }
            let r = send_raw(l, &socket, bytes);
            prop_assert!(!r.ok, "{kind}: accepted: {r:?}");
            prop_assert!(r.message.len() > 10, "{kind}: no reason: {r:?}");
            prop_assert_eq!(l.mode(), Mode::Idle, "{}: mode changed", kind);
            prop_assert_eq!(l.d.control.goal().s_star, goal, "{}: goal changed", kind);
            seen.push((kind, r.message));
            Ok(())
        })
        .unwrap();
    let (l, seen) = cell.into_inner();
    l.run(10);
    l.assert_still_since(from, "malformed commands");
    let o = l.outcome(from);
    assert_eq!(seen.len(), CASES as usize);
    let mut kinds: Vec<&str> = seen.iter().map(|(k, _)| *k).collect();
    kinds.sort();
    kinds.dedup();
    let mut row = Row::new(
        "input",
        "50 malformed commands (proptest) to the running daemon",
        "reject",
    )
    .with_outcome(&o);
    row.cycles_to_safe = None;
    row.observed = format!(
        "all {} refused with a reason, mode/goal unchanged; kinds: {}; e.g. \"{}\"",
        seen.len(),
        kinds.join(", "),
        seen[0].1
    );
    row.wall_ms = Some(l.wall_ms());
    record(&row);
}
