//! [`ConfigError`]: every way a configuration can be rejected, each naming
//! the file, the key path (`ibvs.desired.corners[2]`) and the reason.
//!
//! Operators read these on a terminal or in the journal, often with the arm
//! powered: an error must say exactly which line to fix, so serde's messages
//! are kept, the key path comes from `serde_path_to_error`, and the line and
//! column from the span the TOML parser attaches.

use std::fmt;

/// A 1-based line and column (in characters) inside the config text.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Location {
    /// Line, counting from 1.
    pub line: usize,
    /// Column in characters, counting from 1.
    pub column: usize,
}

impl Location {
    /// The location of byte offset `offset` in `text` (clamped to its end
    /// and to a character boundary).
    pub fn of_offset(text: &str, offset: usize) -> Self {
        let mut offset = offset.min(text.len());
        while !text.is_char_boundary(offset) {
            offset -= 1;
        }
        let before = &text[..offset];
        let line = before.matches('\n').count() + 1;
        let line_start = before.rfind('\n').map_or(0, |i| i + 1);
        let column = before[line_start..].chars().count() + 1;
        Location { line, column }
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.line, self.column)
    }
}

/// Why a configuration was rejected. The `Display` form is one line:
/// `FILE[:LINE:COL]: KEY.PATH: reason`.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file is missing or unreadable (or not UTF-8).
    #[error("{file}: cannot read config file: {source}")]
    Read {
        /// The path as given.
        file: String,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The text is not valid TOML.
    #[error("{file}:{location}: {}: TOML syntax error: {message}", display_path(.table))]
    Syntax {
        /// The file (or origin name).
        file: String,
        /// Where the parser stopped.
        location: Location,
        /// The innermost `[table]` header above the error (empty: top level).
        table: String,
        /// The parser's description.
        message: String,
    },
    /// A key that the schema does not have (often a typo).
    #[error("{file}{}: {}: unknown key: {message}", display_loc(.location), display_path(.path))]
    UnknownKey {
        /// The file (or origin name).
        file: String,
        /// Where the key is, when the parser knows.
        location: Option<Location>,
        /// Key path of the unknown key itself, e.g. `loop.rate_hzz`.
        path: String,
        /// serde's message (lists the expected keys).
        message: String,
    },
    /// A value of the wrong type, shape or variant, or a missing required key.
    #[error("{file}{}: {}: wrong type or shape: {message}", display_loc(.location), display_path(.path))]
    WrongType {
        /// The file (or origin name).
        file: String,
        /// Where the value is, when the parser knows.
        location: Option<Location>,
        /// Key path of the value, e.g. `loop.rate_hz`.
        path: String,
        /// serde's message.
        message: String,
    },
    /// Well-typed but out of range or inconsistent (found by validation).
    #[error(
        "{file}{}: {}: invalid value: {reason}{}",
        display_loc(.location),
        display_path(.path),
        if *.defaulted { " (the key is not in the file: this is its default)" } else { "" }
    )]
    Invalid {
        /// The file (or origin name).
        file: String,
        /// Where the value is written, when it is in the text.
        location: Option<Location>,
        /// Key path of the offending value, e.g. `servo.bus_watchdog_ms`.
        path: String,
        /// What is wrong and what is allowed.
        reason: String,
        /// The key is absent from the text: the offending value is its
        /// default (the conflict is with another key that was set).
        defaulted: bool,
    },
    /// The resolved config could not be written back as TOML (a bug).
    #[error("{file}: cannot serialise resolved config: {message}")]
    Serialize {
        /// The file (or origin name).
        file: String,
        /// The serialiser's message.
        message: String,
    },
}

impl ConfigError {
    /// The file (or origin name) the error is about.
    pub fn file(&self) -> &str {
        match self {
            ConfigError::Read { file, .. }
            | ConfigError::Syntax { file, .. }
            | ConfigError::UnknownKey { file, .. }
            | ConfigError::WrongType { file, .. }
            | ConfigError::Invalid { file, .. }
            | ConfigError::Serialize { file, .. } => file,
        }
    }

    /// The key path the error is about (`""` for the whole document).
    pub fn key_path(&self) -> &str {
        match self {
            ConfigError::Syntax { table, .. } => table,
            ConfigError::UnknownKey { path, .. }
            | ConfigError::WrongType { path, .. }
            | ConfigError::Invalid { path, .. } => path,
            ConfigError::Read { .. } | ConfigError::Serialize { .. } => "",
        }
    }
}

fn display_path(path: &str) -> &str {
    if path.is_empty() { "(top level)" } else { path }
}

fn display_loc(loc: &Option<Location>) -> String {
    loc.map(|l| format!(":{l}")).unwrap_or_default()
}

/// A validation failure before the file name is attached.
#[derive(Debug, Clone, PartialEq)]
pub struct Invalid {
    /// Key path of the offending value.
    pub path: String,
    /// What is wrong.
    pub reason: String,
}

impl Invalid {
    /// An invalid value at `path`.
    pub fn new(path: impl Into<String>, reason: impl Into<String>) -> Self {
        Invalid {
            path: path.into(),
            reason: reason.into(),
        }
    }

    /// Attach the file name (no text to point into).
    pub fn in_file(self, file: &str) -> ConfigError {
        ConfigError::Invalid {
            file: file.to_owned(),
            location: None,
            path: self.path,
            reason: self.reason,
            defaulted: false,
        }
    }

    /// Attach the file name and, from the config `text`, where the value
    /// is written (or that it is not, i.e. it is a default).
    pub fn in_text(self, file: &str, text: &str) -> ConfigError {
        let found = if self.path.is_empty() {
            None
        } else {
            span_of(text, &self.path)
        };
        ConfigError::Invalid {
            file: file.to_owned(),
            location: found.map(|s| Location::of_offset(text, s)),
            defaulted: !self.path.is_empty() && found.is_none(),
            path: self.path,
            reason: self.reason,
        }
    }
}

/// Byte offset where the value at key path `path` (`a.b[2].c`) is written
/// in `text`, if it is.
fn span_of(text: &str, path: &str) -> Option<usize> {
    let root = toml::de::DeTable::parse(text).ok()?;
    let root = toml::de::DeValue::Table(root.into_inner());
    let mut value = &root;
    let mut span = None;
    for segment in path.split('.') {
        let (key, indices) = match segment.find('[') {
            Some(i) => (&segment[..i], &segment[i..]),
            None => (segment, ""),
        };
        if !key.is_empty() {
            let v = value.get(key)?;
            span = Some(v.span().start);
            value = v.get_ref();
        }
        for index in indices.split(['[', ']']).filter(|s| !s.is_empty()) {
            let v = value.get(index.parse::<usize>().ok()?)?;
            span = Some(v.span().start);
            value = v.get_ref();
        }
    }
    span
}

/// Turn a serde error with its path into a [`ConfigError`].
pub(crate) fn from_serde(
    file: &str,
    text: &str,
    err: serde_path_to_error::Error<toml::de::Error>,
) -> ConfigError {
    let path = err.path().to_string();
    let mut path = if path == "." { String::new() } else { path };
    let inner = err.into_inner();
    let location = inner.span().map(|s| Location::of_offset(text, s.start));
    let message = inner.message().trim().to_owned();
    if let Some(key) = unknown_key_name(&message) {
        // serde_path_to_error records the unknown key as the last segment
        // already; add it when it did not (errors raised before the key).
        if !(path == key || path.ends_with(&format!(".{key}"))) {
            if !path.is_empty() {
                path.push('.');
            }
            path.push_str(key);
        }
        ConfigError::UnknownKey {
            file: file.to_owned(),
            location,
            path,
            message,
        }
    } else {
        ConfigError::WrongType {
            file: file.to_owned(),
            location,
            path,
            message,
        }
    }
}

/// The key named in serde's "unknown field `x`, expected ..." message, or
/// the first one in the TOML deserializer's own "unexpected keys in table:
/// x, y, available keys: ..." (which it uses for enum struct variants).
fn unknown_key_name(message: &str) -> Option<&str> {
    if let Some(rest) = message.strip_prefix("unknown field `") {
        return rest.split('`').next();
    }
    let rest = message.strip_prefix("unexpected keys in table: ")?;
    rest.split([',', ' ']).next().filter(|k| !k.is_empty())
}

/// Turn a TOML parse error into [`ConfigError::Syntax`].
pub(crate) fn from_syntax(file: &str, text: &str, err: &toml::de::Error) -> ConfigError {
    let offset = err.span().map_or(text.len(), |s| s.start);
    ConfigError::Syntax {
        file: file.to_owned(),
        location: Location::of_offset(text, offset),
        table: enclosing_table(text, offset),
        message: err.message().trim().replace('\n', "; "),
    }
}

/// The last `[table]` or `[[array]]` header before `offset`: the parser
/// cannot give a key path for text it could not parse, but the table the
/// error sits in is what the reader needs to find it.
fn enclosing_table(text: &str, offset: usize) -> String {
    let mut offset = offset.min(text.len());
    while !text.is_char_boundary(offset) {
        offset -= 1;
    }
    text[..offset]
        .lines()
        .filter_map(|l| {
            let l = l.trim();
            let inner = l.strip_prefix('[')?;
            let inner = inner.strip_prefix('[').unwrap_or(inner);
            let end = inner.find(']')?;
            Some(inner[..end].trim().to_owned())
        })
        .next_back()
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn locations_are_one_based_and_count_characters() {
        let text = "a = 1\nbé = x\n";
        assert_eq!(
            Location::of_offset(text, 0),
            Location { line: 1, column: 1 }
        );
        let x = text.find('x').unwrap();
        assert_eq!(
            Location::of_offset(text, x),
            Location { line: 2, column: 6 }
        );
        assert_eq!(Location::of_offset(text, 10_000).line, 3);
    }

    #[test]
    fn enclosing_table_finds_last_header() {
        let text = "[loop]\nrate_hz = 1\n[[robot.dh]]\na = \n";
        assert_eq!(enclosing_table(text, text.len()), "robot.dh");
        assert_eq!(enclosing_table(text, 3), "");
    }

    #[test]
    fn span_of_finds_nested_values() {
        let text = "[ibvs.desired]\ncorners = [[1, 2], [3, 4]]\n[[robot.dh]]\na = 1\n[[robot.dh]]\na = 2\n";
        let at = |p| span_of(text, p).map(|s| Location::of_offset(text, s));
        assert_eq!(
            at("ibvs.desired.corners[1]"),
            Some(Location {
                line: 2,
                column: 20
            })
        );
        assert_eq!(
            at("ibvs.desired.corners[1][0]"),
            Some(Location {
                line: 2,
                column: 21
            })
        );
        assert_eq!(at("robot.dh[1].a").map(|l| l.line), Some(6));
        assert_eq!(at("robot.dh[2]"), None);
        assert_eq!(at("loop.rate_hz"), None);
    }

    #[test]
    fn unknown_key_name_parses_serde_message() {
        assert_eq!(
            unknown_key_name("unknown field `rate_hzz`, expected one of `rate_hz`"),
            Some("rate_hzz")
        );
        assert_eq!(
            unknown_key_name("unexpected keys in table: w, available keys: z"),
            Some("w")
        );
        assert_eq!(unknown_key_name("invalid type: string"), None);
    }
}
