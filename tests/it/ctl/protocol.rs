//! The command socket end to end on real sockets and threads: every verb
//! round-trips to a control-loop thread; every invalid request is refused
//! with a message saying what was wrong and never reaches the queue; slow,
//! silent and forgetful peers; stale sockets and a second daemon.

use std::io::Write;
use std::os::unix::fs::{FileTypeExt, PermissionsExt};
use std::os::unix::net::{UnixListener, UnixStream};
use std::time::Duration;

use crate::common::ctl::{FakeLoop, TempDir, ctl_config, opts, raw, serve};
use ibvsd::ctl::{self, CtlError, CtlServer, Reply, Request, ServerOptions};
use proptest::prelude::*;

const T: Duration = Duration::from_secs(20);

fn every_verb() -> Vec<Request> {
    vec![
        Request::Start,
        Request::Stop,
        Request::Hold,
        Request::Teach,
        Request::SetDesired {
            corners: [[100.0, 120.5], [540.0, 120.0], [540.0, 360.0], [-3.25, 1e6]],
        },
        Request::Status,
    ]
}

#[test]
fn every_verb_round_trips_through_the_queue() {
    let dir = TempDir::new("verbs");
    let (server, fake) = serve(&dir, None);
    for req in every_verb() {
        let reply = ctl::request(server.socket_path(), &req, T).expect("request");
        assert!(reply.ok, "{req:?}: {reply:?}");
        match req {
            Request::Status => {
                let st = reply.status.expect("status carries a report");
                assert_eq!(st.mode, "idle");
                assert_eq!(st.q, [0.1, -0.2, 0.3, -0.4]);
            }
            _ => assert_eq!(reply.message, format!("did {}", req.verb())),
        }
    }
    assert_eq!(
        fake.seen(),
        every_verb(),
        "each request arrives once, in order, intact"
    );
    // The wire form the brief documents.
    let r = raw(
        server.socket_path(),
        b"{\"cmd\":\"set-desired\",\"corners\":[[1,2],[3,4],[5,6],[7,8]]}\n",
    );
    assert!(r.ok, "{r:?}");
    assert_eq!(
        fake.seen().last(),
        Some(&Request::SetDesired {
            corners: [[1.0, 2.0], [3.0, 4.0], [5.0, 6.0], [7.0, 8.0]]
        })
    );
}

/// Each invalid request and words its refusal must contain.
const INVALID: &[(&[u8], &str)] = &[
    (
        b"{\"cmd\":\"set-desired\",\"corners\":[[1,2],[3,4],[5,6]]}\n",
        "exactly 4 corners, got 3",
    ),
    (
        b"{\"cmd\":\"set-desired\",\"corners\":[[1,2],[3,4],[5,6],[7,8],[9,10]]}\n",
        "exactly 4 corners, got 5",
    ),
    (
        b"{\"cmd\":\"set-desired\",\"corners\":[[1,2],[3,4],[5,6],[\"NaN\",8]]}\n",
        "corners[3][0]: must be a finite number, got \"NaN\"",
    ),
    (
        b"{\"cmd\":\"set-desired\",\"corners\":[[1,2],[3,4],[5,6],[7,\"inf\"]]}\n",
        "corners[3][1]: must be a finite number",
    ),
    (
        b"{\"cmd\":\"set-desired\",\"corners\":[[1,2],[3,1e999],[5,6],[7,8]]}\n",
        "number out of range",
    ),
    (
        b"{\"cmd\":\"set-desired\",\"corners\":[[1,2],[null,4],[5,6],[7,8]]}\n",
        "corners[1][0]: must be a finite number, got null",
    ),
    (
        b"{\"cmd\":\"set-desired\",\"corners\":null}\n",
        "expected an array of 4 [u, v] pairs, got null",
    ),
    (
        b"{\"cmd\":\"set-desired\",\"corners\":[[1,2],[3,4,5],[5,6],[7,8]]}\n",
        "corners[1]: expected 2 numbers",
    ),
    (
        b"{\"cmd\":\"set-desired\",\"corners\":[[1,2],3,[5,6],[7,8]]}\n",
        "corners[1]: expected a [u, v] pair, got a number",
    ),
    (b"{\"cmd\":\"set-desired\"}\n", "missing field `corners`"),
    (
        b"{\"cmd\":\"launch\"}\n",
        "unknown command `launch`: expected one of start, stop, hold, teach, set-desired, status",
    ),
    (b"{\"cmd\":\"START\"}\n", "unknown command `START`"),
    (
        b"{\"cmd\":\"start\",\"speed\":2}\n",
        "unknown field `speed`",
    ),
    (
        b"{\"cmd\":\"start\",\"corners\":[[1,2],[3,4],[5,6],[7,8]]}\n",
        "start: unexpected field `corners`",
    ),
    (
        b"{\"cmd\":\"status\",\"corners\":null}\n",
        "status: unexpected field `corners`",
    ),
    (
        b"{\"cmd\":\"status\",\"cmd\":\"start\"}\n",
        "duplicate field `cmd`",
    ),
    (b"{}\n", "missing field `cmd`"),
    (b"{\"cmd\":5}\n", "invalid type"),
    (b"[\"start\"]\n", "invalid request JSON"),
    (b"start\n", "invalid request JSON"),
    (b"{\"cmd\":\"start\"\n", "invalid request JSON"),
    (b"\xff\xfe{}\n", "not UTF-8"),
    (b"", "empty request"),
    (b"\n", "empty request"),
    (b"   \n", "empty request"),
    (
        b"{\"cmd\":\"status\"}\n{\"cmd\":\"start\"}\n",
        "one request per connection",
    ),
];

#[test]
fn invalid_requests_are_refused_and_never_forwarded() {
    let dir = TempDir::new("invalid");
    let (server, fake) = serve(&dir, None);
    for (bytes, want) in INVALID {
        let r = raw(server.socket_path(), bytes);
        let shown = String::from_utf8_lossy(bytes);
        assert!(!r.ok, "{shown:?} was accepted: {r:?}");
        assert!(r.status.is_none());
        assert!(
            r.message.contains(want),
            "{shown:?}: message {:?} lacks {want:?}",
            r.message
        );
    }
    // Oversized: a valid command padded past the limit, and plain garbage.
    let mut padded = b"{\"cmd\":\"start\"".to_vec();
    padded.extend(std::iter::repeat_n(b' ', ctl::MAX_REQUEST_BYTES));
    padded.extend_from_slice(b"}\n");
    for big in [padded, vec![b'x'; 64 * 1024]] {
        let r = raw(server.socket_path(), &big);
        assert!(!r.ok && r.message.contains("request too large"), "{r:?}");
    }
    assert!(
        fake.seen().is_empty(),
        "refused requests reached the loop: {:?}",
        fake.seen()
    );
    // The server is still fine afterwards.
    assert!(
        ctl::request(server.socket_path(), &Request::Status, T)
            .unwrap()
            .ok
    );
    assert_eq!(fake.seen(), vec![Request::Status]);
}

#[test]
fn the_client_refuses_non_finite_corners_before_sending() {
    let dir = TempDir::new("client-nan");
    let (server, fake) = serve(&dir, None);
    let bad = Request::SetDesired {
        corners: [[1.0, 2.0], [f64::NAN, 4.0], [5.0, 6.0], [7.0, 8.0]],
    };
    let e = ctl::request(server.socket_path(), &bad, T).unwrap_err();
    assert!(matches!(e, CtlError::Invalid(_)), "{e}");
    assert!(e.to_string().contains("corners[1][0]"), "{e}");
    assert!(fake.seen().is_empty());
}

#[test]
fn a_silent_client_is_cut_off_and_does_not_block_the_next() {
    let dir = TempDir::new("slow");
    let cfg = ctl_config(&dir.join("ctl.sock"), None);
    let o = ServerOptions {
        read_timeout: Duration::from_millis(300),
        ..opts()
    };
    let (server, queue) = CtlServer::spawn_with(&cfg, o).unwrap();
    let fake = FakeLoop::spawn(queue);
    let path = server.socket_path().to_path_buf();
    // Trickles half a request and then says nothing, without closing.
    let mut silent = UnixStream::connect(&path).unwrap();
    silent.write_all(b"{\"cmd\":\"st").unwrap();
    let p2 = path.clone();
    let next = std::thread::spawn(move || ctl::request(&p2, &Request::Stop, T));
    let mut buf = String::new();
    silent.set_read_timeout(Some(T)).unwrap();
    std::io::Read::read_to_string(&mut silent, &mut buf).unwrap();
    let r: Reply = serde_json::from_str(&buf).unwrap();
    assert!(
        !r.ok
            && r.message
                .contains("timed out waiting for a complete request"),
        "{r:?}"
    );
    let r2 = next.join().unwrap().expect("the next client is served");
    assert!(r2.ok, "{r2:?}");
    assert_eq!(fake.seen(), vec![Request::Stop]);
}

#[test]
fn a_daemon_that_does_not_answer_yields_ok_false_and_the_command_expires() {
    let dir = TempDir::new("noanswer");
    let cfg = ctl_config(&dir.join("ctl.sock"), None);
    let o = ServerOptions {
        answer_timeout: Duration::from_millis(300),
        ..opts()
    };
    let (server, mut queue) = CtlServer::spawn_with(&cfg, o).unwrap();
    // Nobody drains the queue.
    let r = ctl::request(server.socket_path(), &Request::Start, T).unwrap();
    assert!(
        !r.ok && r.message.contains("did not answer within 300 ms"),
        "{r:?}"
    );
    // The loop wakes up later: it must not execute what the operator was
    // told had failed.
    assert!(
        queue.try_next().is_none(),
        "a timed-out command was still delivered"
    );
}

#[test]
fn a_dropped_reply_slot_answers_did_not_answer() {
    let dir = TempDir::new("dropslot");
    let (server, mut queue) =
        CtlServer::spawn_with(&ctl_config(&dir.join("ctl.sock"), None), opts()).unwrap();
    let t = std::thread::spawn(move || {
        loop {
            if let Some(cmd) = queue.try_next() {
                assert_eq!(cmd.request, Request::Teach);
                drop(cmd); // forgets to answer
                return;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    });
    let r = ctl::request(server.socket_path(), &Request::Teach, T).unwrap();
    t.join().unwrap();
    assert_eq!(r, Reply::refused("daemon did not answer"));
}

#[test]
fn socket_mode_is_0660_and_drop_removes_it() {
    let dir = TempDir::new("mode");
    let (server, fake) = serve(&dir, None);
    let path = server.socket_path().to_path_buf();
    let meta = std::fs::symlink_metadata(&path).unwrap();
    assert!(meta.file_type().is_socket());
    assert_eq!(meta.permissions().mode() & 0o7777, 0o660);
    server.shutdown();
    drop(fake);
    assert!(!path.exists(), "socket file left behind");
    let e = ctl::request(&path, &Request::Status, T).unwrap_err();
    assert!(matches!(e, CtlError::NotRunning { .. }), "{e}");
    assert!(e.to_string().contains("ibvsd is not running"), "{e}");
}

#[test]
fn missing_socket_directory_is_created_0750() {
    let dir = TempDir::new("mkdir");
    let sock = dir.join("run/ibvsd/ctl.sock");
    let (server, _q) = CtlServer::spawn_with(&ctl_config(&sock, None), opts()).unwrap();
    let m = std::fs::metadata(dir.join("run/ibvsd")).unwrap();
    assert_eq!(m.permissions().mode() & 0o777, 0o750);
    drop(server);
}

#[test]
fn stale_socket_is_replaced_and_a_live_one_is_not() {
    let dir = TempDir::new("stale");
    let path = dir.join("ctl.sock");
    // A killed daemon leaves its socket file behind.
    drop(UnixListener::bind(&path).unwrap());
    assert!(path.exists());
    let e = ctl::request(&path, &Request::Status, T).unwrap_err();
    assert!(e.to_string().contains("connection refused"), "{e}");
    let (server, fake) = serve(&dir, None);
    assert!(ctl::request(&path, &Request::Hold, T).unwrap().ok);
    assert_eq!(fake.seen(), vec![Request::Hold]);
    drop(server);

    // Something else is listening there: leave it alone.
    let other = UnixListener::bind(&path).unwrap();
    let e = CtlServer::spawn_with(&ctl_config(&path, None), opts()).unwrap_err();
    assert!(matches!(e, CtlError::AlreadyRunning { .. }), "{e}");
    assert!(path.exists());
    drop(other);
    std::fs::remove_file(&path).unwrap();

    // Not a socket at all: never deleted.
    std::fs::write(&path, b"precious").unwrap();
    let e = CtlServer::spawn_with(&ctl_config(&path, None), opts()).unwrap_err();
    assert!(matches!(e, CtlError::NotASocket { .. }), "{e}");
    assert_eq!(std::fs::read(&path).unwrap(), b"precious");
}

#[test]
fn a_second_server_on_the_same_path_refuses_and_the_first_keeps_working() {
    let dir = TempDir::new("twice");
    let (first, fake) = serve(&dir, None);
    let e = CtlServer::spawn_with(&ctl_config(first.socket_path(), None), opts()).unwrap_err();
    assert!(matches!(e, CtlError::AlreadyRunning { .. }), "{e}");
    assert!(e.to_string().contains("already listening"), "{e}");
    assert!(
        ctl::request(first.socket_path(), &Request::Start, T)
            .unwrap()
            .ok
    );
    assert_eq!(fake.seen(), vec![Request::Start]);
}

#[test]
fn an_unknown_group_is_a_startup_error() {
    let dir = TempDir::new("nogroup");
    let cfg = ctl_config(&dir.join("ctl.sock"), Some("no-such-group-ibvsd"));
    let e = CtlServer::spawn_with(&cfg, opts()).unwrap_err();
    assert!(
        e.to_string()
            .contains("ctl.group: no group named `no-such-group-ibvsd`"),
        "{e}"
    );
    assert!(!dir.join("ctl.sock").exists());
}

/// An independent statement of what a valid request is, for the proptests.
fn reference_valid(v: &serde_json::Value) -> bool {
    let Some(obj) = v.as_object() else {
        return false;
    };
    let Some(cmd) = obj.get("cmd").and_then(|c| c.as_str()) else {
        return false;
    };
    match cmd {
        "start" | "stop" | "hold" | "teach" | "status" => obj.len() == 1,
        "set-desired" => {
            obj.len() == 2
                && obj
                    .get("corners")
                    .and_then(|c| c.as_array())
                    .is_some_and(|cs| {
                        cs.len() == 4
                            && cs.iter().all(|p| {
                                p.as_array().is_some_and(|p| {
                                    p.len() == 2
                                        && p.iter().all(|x| x.as_f64().is_some_and(f64::is_finite))
                                })
                            })
                    })
        }
        _ => false,
    }
}

/// Equal commands, corners within a relative 1e-15: serde_json (without
/// its `float_roundtrip` feature) may parse a decimal 1 ulp off.
fn same_command(a: &Request, b: &Request) -> bool {
    match (a, b) {
        (Request::SetDesired { corners: x }, Request::SetDesired { corners: y }) => x
            .iter()
            .flatten()
            .zip(y.iter().flatten())
            .all(|(p, q)| (p - q).abs() <= 1e-15 * p.abs().max(q.abs())),
        _ => a == b,
    }
}

fn json_value() -> impl Strategy<Value = serde_json::Value> {
    use serde_json::{Value, json};
    let leaf = prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::Bool),
        any::<f64>().prop_map(|f| json!(f)),
        any::<i64>().prop_map(|i| json!(i)),
        prop_oneof![
            Just("start"),
            Just("stop"),
            Just("hold"),
            Just("teach"),
            Just("status"),
            Just("set-desired"),
            Just("NaN"),
            Just("")
        ]
        .prop_map(|s| json!(s)),
        "[a-z-]{0,12}".prop_map(Value::String),
    ];
    let tree = leaf.prop_recursive(4, 32, 5, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..6).prop_map(Value::Array),
            prop::collection::btree_map(
                prop_oneof![
                    Just("cmd".to_string()),
                    Just("corners".to_string()),
                    "[a-z]{1,6}"
                ],
                inner,
                0..4
            )
            .prop_map(|m| Value::Object(m.into_iter().collect())),
        ]
    });
    // Bias towards near-valid shapes: a verb plus random corners.
    let near = (
        prop_oneof![
            Just("set-desired"),
            Just("start"),
            Just("status"),
            Just("teach")
        ],
        prop::collection::vec(
            prop::collection::vec(any::<f64>().prop_map(|f| json!(f)), 1..4),
            2..6,
        ),
    )
        .prop_map(|(cmd, cs)| json!({"cmd": cmd, "corners": cs}));
    prop_oneof![tree, near]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn parse_never_panics_on_bytes(bytes in prop::collection::vec(any::<u8>(), 0..600)) {
        if let Ok(req) = Request::parse(&bytes) {
            // Anything accepted is a valid request by the reference rule.
            let v: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
            prop_assert!(reference_valid(&v), "accepted {:?}", String::from_utf8_lossy(&bytes));
            prop_assert!(req.validate().is_ok());
        }
    }

    #[test]
    fn parse_accepts_exactly_the_valid_json(v in json_value()) {
        let text = serde_json::to_string(&v).unwrap();
        let parsed = Request::parse(text.as_bytes());
        prop_assert_eq!(parsed.is_ok(), reference_valid(&v), "{} -> {:?}", text, parsed);
        if let Ok(req) = parsed {
            // And the request re-encodes to the same command.
            let again = Request::parse(req.to_line().as_bytes()).unwrap();
            prop_assert!(same_command(&again, &req), "{:?} re-encoded as {:?}", req, again);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// The same over the real socket: the loop sees a request iff it was
    /// valid, and the reply says so.
    #[test]
    fn the_socket_forwards_only_valid_requests(v in json_value(), junk in prop::collection::vec(any::<u8>(), 0..64)) {
        let dir = TempDir::new("prop");
        let (server, fake) = serve(&dir, None);
        let mut line = serde_json::to_vec(&v).unwrap();
        line.push(b'\n');
        let r = raw(server.socket_path(), &line);
        prop_assert_eq!(r.ok, reference_valid(&v), "{:?}", r);
        prop_assert_eq!(fake.seen().len(), usize::from(reference_valid(&v)));
        let before = fake.seen().len();
        let r = raw(server.socket_path(), &junk);
        let valid_junk = serde_json::from_slice::<serde_json::Value>(&junk).is_ok_and(|j| reference_valid(&j));
        prop_assert_eq!(r.ok, valid_junk);
        prop_assert_eq!(fake.seen().len() - before, usize::from(valid_junk));
    }
}
