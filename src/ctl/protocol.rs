//! The wire protocol: one JSON request line and one JSON reply line per
//! connection.
//!
//! Requests are parsed by hand from a small `deny_unknown_fields` wire
//! struct rather than by deriving `Deserialize` on [`Request`]: serde's
//! internally tagged enums do not reliably reject unknown fields on unit
//! variants, and an operator typing `{"cmd":"start","speed":2}` must be told
//! that `speed` means nothing instead of having the arm start. Every check
//! happens here, before anything reaches the control loop, so an invalid
//! request changes nothing.

use serde::{Deserialize, Serialize};
use serde_json::Value;

/// Largest request the server reads, newline included. A command is under
/// 200 bytes; anything near this is garbage or an attack.
pub const MAX_REQUEST_BYTES: usize = 4096;

/// The verbs, as spelled on the wire (`cmd`).
pub const VERBS: [&str; 6] = ["start", "stop", "hold", "teach", "set-desired", "status"];

/// One operator command.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "cmd", rename_all = "kebab-case")]
pub enum Request {
    /// Begin (or resume) servoing towards the desired corners.
    Start,
    /// Stop servoing: zero velocity, back to idle.
    Stop,
    /// Zero velocity but stay ready to resume (holding).
    Hold,
    /// Take the currently seen corners as the new desired corners.
    Teach,
    /// Set the desired corners (pixels, DESIGN.md corner order).
    SetDesired {
        /// `[u, v]` of the four corners.
        corners: [[f64; 2]; 4],
    },
    /// Report the daemon's state; changes nothing.
    Status,
}

impl Request {
    /// The wire verb (`cmd`) of this request.
    pub fn verb(&self) -> &'static str {
        match self {
            Request::Start => "start",
            Request::Stop => "stop",
            Request::Hold => "hold",
            Request::Teach => "teach",
            Request::SetDesired { .. } => "set-desired",
            Request::Status => "status",
        }
    }

    /// The request as one JSON line (newline included), as sent by the
    /// client.
    pub fn to_line(&self) -> String {
        // Serializing a plain enum of numbers cannot fail.
        let mut s = serde_json::to_string(self).unwrap_or_default();
        s.push('\n');
        s
    }

    /// Checks the values a typed request can still get wrong (non-finite
    /// corners, which JSON could not even carry).
    pub fn validate(&self) -> Result<(), InvalidRequest> {
        if let Request::SetDesired { corners } = self {
            for (i, c) in corners.iter().enumerate() {
                for (j, x) in c.iter().enumerate() {
                    if !x.is_finite() {
                        return Err(InvalidRequest(format!(
                            "corners[{i}][{j}]: must be a finite number, got {x}"
                        )));
                    }
                }
            }
        }
        Ok(())
    }

    /// Parses and validates one request (the bytes of a line, with or
    /// without the trailing newline).
    pub fn parse(bytes: &[u8]) -> Result<Request, InvalidRequest> {
        let bad = |m: String| Err(InvalidRequest(m));
        if bytes.len() > MAX_REQUEST_BYTES {
            return bad(format!(
                "request too large: {} bytes, at most {MAX_REQUEST_BYTES}",
                bytes.len()
            ));
        }
        let text = match std::str::from_utf8(bytes) {
            Ok(t) => t.trim(),
            Err(e) => return bad(format!("request is not UTF-8: {e}")),
        };
        if text.is_empty() {
            return bad(
                "empty request: expected one JSON object such as {\"cmd\":\"status\"}".into(),
            );
        }
        // serde would also read a struct from a JSON array (`["start"]`);
        // only an object is a request.
        if !text.starts_with('{') {
            return bad(format!(
                "invalid request JSON: expected an object such as {{\"cmd\":\"status\"}}, got `{}`",
                truncate(text, 40)
            ));
        }
        let wire: Wire = match serde_json::from_str(text) {
            Ok(w) => w,
            Err(e) => return bad(format!("invalid request JSON: {e}")),
        };
        let req = match wire.cmd.as_str() {
            "start" => Request::Start,
            "stop" => Request::Stop,
            "hold" => Request::Hold,
            "teach" => Request::Teach,
            "status" => Request::Status,
            "set-desired" => {
                let Some(corners) = wire.corners else {
                    return bad("set-desired: missing field `corners` (4 pairs [u, v])".into());
                };
                return Ok(Request::SetDesired {
                    corners: parse_corners(&corners)?,
                });
            }
            other => {
                return bad(format!(
                    "unknown command `{}`: expected one of {}",
                    truncate(other, 40),
                    VERBS.join(", ")
                ));
            }
        };
        if wire.corners.is_some() {
            return bad(format!(
                "{}: unexpected field `corners` (only set-desired takes corners)",
                req.verb()
            ));
        }
        Ok(req)
    }
}

/// The one shape a request may have on the wire.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Wire {
    cmd: String,
    /// `Some` whenever the key is present, even as `null` (a plain
    /// `Option` would read `"corners":null` as absent and let
    /// `{"cmd":"start","corners":null}` through).
    #[serde(default, deserialize_with = "present")]
    corners: Option<Value>,
}

fn present<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<Value>, D::Error> {
    Value::deserialize(d).map(Some)
}

fn parse_corners(v: &Value) -> Result<[[f64; 2]; 4], InvalidRequest> {
    let bad = |m: String| Err(InvalidRequest(m));
    let Value::Array(list) = v else {
        return bad(format!(
            "corners: expected an array of 4 [u, v] pairs, got {}",
            kind(v)
        ));
    };
    if list.len() != 4 {
        return bad(format!(
            "corners: expected exactly 4 corners, got {}",
            list.len()
        ));
    }
    let mut out = [[0.0; 2]; 4];
    for (i, c) in list.iter().enumerate() {
        let Value::Array(pair) = c else {
            return bad(format!(
                "corners[{i}]: expected a [u, v] pair, got {}",
                kind(c)
            ));
        };
        if pair.len() != 2 {
            return bad(format!(
                "corners[{i}]: expected 2 numbers [u, v], got {}",
                pair.len()
            ));
        }
        for (j, x) in pair.iter().enumerate() {
            match x.as_f64() {
                Some(f) if f.is_finite() => out[i][j] = f,
                _ => {
                    return bad(format!(
                        "corners[{i}][{j}]: must be a finite number, got {}",
                        truncate(&x.to_string(), 40)
                    ));
                }
            }
        }
    }
    Ok(out)
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

/// Echoing attacker-sized input into replies and logs helps nobody.
fn truncate(s: &str, max: usize) -> String {
    if s.chars().count() <= max {
        s.to_string()
    } else {
        let mut t: String = s.chars().take(max).collect();
        t.push('…');
        t
    }
}

/// Why a request was refused before reaching the daemon (the text is sent
/// back as the reply's `message`).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct InvalidRequest(pub String);

/// The daemon's answer to one request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reply {
    /// Whether the command was accepted (and, for actions, applied).
    pub ok: bool,
    /// What happened, or what was wrong, for a human.
    pub message: String,
    /// The daemon's state (always for `status`; optional otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub status: Option<StatusReport>,
}

impl Reply {
    /// An accepted command without a status.
    pub fn ok(message: impl Into<String>) -> Reply {
        Reply {
            ok: true,
            message: message.into(),
            status: None,
        }
    }

    /// A refused command.
    pub fn refused(message: impl Into<String>) -> Reply {
        Reply {
            ok: false,
            message: message.into(),
            status: None,
        }
    }

    /// The reply as one JSON line (newline included).
    pub fn to_line(&self) -> String {
        // Non-finite floats serialize as null, so this cannot fail.
        let mut s = serde_json::to_string(self).unwrap_or_else(|_| {
            r#"{"ok":false,"message":"reply could not be encoded"}"#.to_string()
        });
        s.push('\n');
        s
    }
}

/// A snapshot of the daemon for `status` (DESIGN.md State, abridged).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatusReport {
    /// idle / servoing / converged / holding / fault.
    pub mode: String,
    /// Feature error norm in pixels (NaN, sent as null, when unknown).
    #[serde(deserialize_with = "nullable::f64")]
    pub error_norm_px: f64,
    /// Control cycle sequence number.
    pub sequence: u64,
    /// Fault flags (bit set, see telemetry).
    pub faults: u32,
    /// Joint angles in rad.
    #[serde(deserialize_with = "nullable::q")]
    pub q: [f64; 4],
    /// Age of the newest features in seconds (infinite, sent as null, when
    /// none were ever seen).
    #[serde(deserialize_with = "nullable::f64")]
    pub feature_age_s: f64,
}

/// serde_json writes non-finite floats as `null`; read them back as NaN
/// instead of failing the whole status reply.
mod nullable {
    use serde::{Deserialize, Deserializer};

    pub fn f64<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }

    pub fn q<'de, D: Deserializer<'de>>(d: D) -> Result<[f64; 4], D::Error> {
        let v = <[Option<f64>; 4]>::deserialize(d)?;
        Ok(v.map(|x| x.unwrap_or(f64::NAN)))
    }
}
