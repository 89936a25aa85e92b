//! The one CSV format for [`State`] records: `ibvs-monitor record` and the
//! daemon's `--record FILE.csv` both write it, `ibvs-monitor check` and
//! analysis scripts read it.
//!
//! One header line naming every field (arrays as `name_index`, e.g. `q_0`
//! … `q_3`, `corners_0` = u1 … `corners_7` = v4; the always-zero `_pad` is
//! left out), then one row per sample. Integers are written as integers
//! (`mode` as its byte, `faults` as the flag word), floats in Rust's
//! shortest round-trip form (`{:?}`: `0.1`, `1e-7`, `NaN`, `inf`), so
//! reading a file back gives bit-identical `State`s.
//!
//! Header, writer and reader are all driven by one field walk
//! (`visit`), so they cannot disagree on the column order.

use std::fmt::Write as _;
use std::fs::File;
use std::io::{self, BufRead, BufReader, BufWriter, Write};
use std::path::Path;

use super::State;
use super::sink::{ErrorLog, StateSink};

/// A column name: field name and, for array fields, the index.
type Name = (&'static str, Option<usize>);

/// One callback per field kind, called in column order by [`visit`].
trait Visitor {
    fn u8(&mut self, name: Name, v: &mut u8);
    fn u32(&mut self, name: Name, v: &mut u32);
    fn u64(&mut self, name: Name, v: &mut u64);
    fn f64(&mut self, name: Name, v: &mut f64);
}

/// The column order: every field of [`State`] but `_pad`, in declaration order.
fn visit(s: &mut State, v: &mut impl Visitor) {
    fn arr(v: &mut impl Visitor, name: &'static str, a: &mut [f64]) {
        for (i, x) in a.iter_mut().enumerate() {
            v.f64((name, Some(i)), x);
        }
    }
    v.u32(("version", None), &mut s.version);
    v.u8(("mode", None), &mut s.mode);
    v.u8(("features_valid", None), &mut s.features_valid);
    v.u64(("sequence", None), &mut s.sequence);
    v.u64(("time_ns", None), &mut s.time_ns);
    v.u32(("faults", None), &mut s.faults);
    v.u32(("overruns", None), &mut s.overruns);
    arr(v, "q", &mut s.q);
    arr(v, "qdot_measured", &mut s.qdot_measured);
    arr(v, "qdot_command", &mut s.qdot_command);
    arr(v, "camera_twist", &mut s.camera_twist);
    arr(v, "corners", &mut s.corners);
    arr(v, "desired", &mut s.desired);
    v.f64(("feature_age", None), &mut s.feature_age);
    v.f64(("error_norm", None), &mut s.error_norm);
    v.f64(("period", None), &mut s.period);
    v.f64(("jitter", None), &mut s.jitter);
    v.f64(("bus_time", None), &mut s.bus_time);
    v.f64(("inference_time", None), &mut s.inference_time);
}

fn push_name(out: &mut String, (name, idx): Name) {
    out.push_str(name);
    if let Some(i) = idx {
        let _ = write!(out, "_{i}");
    }
}

struct HeaderVisitor(String);

impl HeaderVisitor {
    fn col(&mut self, name: Name) {
        if !self.0.is_empty() {
            self.0.push(',');
        }
        push_name(&mut self.0, name);
    }
}

impl Visitor for HeaderVisitor {
    fn u8(&mut self, name: Name, _: &mut u8) {
        self.col(name)
    }
    fn u32(&mut self, name: Name, _: &mut u32) {
        self.col(name)
    }
    fn u64(&mut self, name: Name, _: &mut u64) {
        self.col(name)
    }
    fn f64(&mut self, name: Name, _: &mut f64) {
        self.col(name)
    }
}

/// The header line (without the newline).
pub fn header() -> String {
    let mut v = HeaderVisitor(String::new());
    visit(&mut State::default(), &mut v);
    v.0
}

/// Number of columns.
pub fn column_count() -> usize {
    header().split(',').count()
}

struct RowVisitor<'a> {
    line: &'a mut String,
    first: bool,
}

impl RowVisitor<'_> {
    fn sep(&mut self) {
        if !self.first {
            self.line.push(',');
        }
        self.first = false;
    }
}

impl Visitor for RowVisitor<'_> {
    fn u8(&mut self, _: Name, v: &mut u8) {
        self.sep();
        let _ = write!(self.line, "{v}");
    }
    fn u32(&mut self, _: Name, v: &mut u32) {
        self.sep();
        let _ = write!(self.line, "{v}");
    }
    fn u64(&mut self, _: Name, v: &mut u64) {
        self.sep();
        let _ = write!(self.line, "{v}");
    }
    fn f64(&mut self, _: Name, v: &mut f64) {
        self.sep();
        let _ = write!(self.line, "{v:?}");
    }
}

/// Append one row for `s` to `line` (without the newline). Allocates only
/// while `line` grows.
pub fn format_row(s: &State, line: &mut String) {
    let mut copy = *s;
    visit(&mut copy, &mut RowVisitor { line, first: true });
}

/// Errors reading a State CSV. `source_name` is the file (or stream) name.
#[derive(Debug, thiserror::Error)]
pub enum CsvError {
    #[error("{source_name}: {source}")]
    Io {
        source_name: String,
        source: io::Error,
    },
    #[error("{source_name}: empty, no header line")]
    Empty { source_name: String },
    #[error(
        "{source_name}: line 1 is not this build's State v{version} header \
         (expected {expected} columns starting \"version,mode,\"; got {found:?})"
    )]
    Header {
        source_name: String,
        version: u32,
        expected: usize,
        found: String,
    },
    #[error("{source_name}: line {line}: {found} columns, expected {expected}")]
    Columns {
        source_name: String,
        line: usize,
        found: usize,
        expected: usize,
    },
    #[error("{source_name}: line {line}, column {column} ({name}): {value:?} is not {kind}")]
    Value {
        source_name: String,
        line: usize,
        column: usize,
        name: String,
        value: String,
        kind: &'static str,
    },
}

/// Why a row did not parse (without the source and line, added by the caller).
enum RowError {
    Columns(usize),
    Value {
        column: usize,
        name: String,
        value: String,
        kind: &'static str,
    },
}

struct ParseVisitor<'a, I: Iterator<Item = &'a str>> {
    cells: I,
    column: usize,
    err: Option<RowError>,
}

impl<'a, I: Iterator<Item = &'a str>> ParseVisitor<'a, I> {
    fn cell<T: std::str::FromStr>(&mut self, name: Name, kind: &'static str, v: &mut T) {
        self.column += 1;
        if self.err.is_some() {
            return;
        }
        let Some(cell) = self.cells.next() else {
            self.err = Some(RowError::Columns(self.column - 1));
            return;
        };
        match cell.trim().parse() {
            Ok(x) => *v = x,
            Err(_) => {
                let mut n = String::new();
                push_name(&mut n, name);
                self.err = Some(RowError::Value {
                    column: self.column,
                    name: n,
                    value: cell.to_string(),
                    kind,
                });
            }
        }
    }
}

impl<'a, I: Iterator<Item = &'a str>> Visitor for ParseVisitor<'a, I> {
    fn u8(&mut self, name: Name, v: &mut u8) {
        self.cell(name, "an integer 0..=255", v)
    }
    fn u32(&mut self, name: Name, v: &mut u32) {
        self.cell(name, "an unsigned 32-bit integer", v)
    }
    fn u64(&mut self, name: Name, v: &mut u64) {
        self.cell(name, "an unsigned 64-bit integer", v)
    }
    fn f64(&mut self, name: Name, v: &mut f64) {
        self.cell(name, "a number", v)
    }
}

fn parse_row_inner(line: &str) -> Result<State, RowError> {
    let mut s = State::default();
    let mut p = ParseVisitor {
        cells: line.split(','),
        column: 0,
        err: None,
    };
    visit(&mut s, &mut p);
    if let Some(e) = p.err {
        return Err(e);
    }
    let extra = p.cells.count();
    if extra > 0 {
        return Err(RowError::Columns(p.column + extra));
    }
    Ok(s)
}

/// Parse one data row (no newline). `source_name` and `line_no` (1-based)
/// only go into the error.
pub fn parse_row(line: &str, source_name: &str, line_no: usize) -> Result<State, CsvError> {
    parse_row_inner(line).map_err(|e| match e {
        RowError::Columns(found) => CsvError::Columns {
            source_name: source_name.into(),
            line: line_no,
            found,
            expected: column_count(),
        },
        RowError::Value {
            column,
            name,
            value,
            kind,
        } => CsvError::Value {
            source_name: source_name.into(),
            line: line_no,
            column,
            name,
            value,
            kind,
        },
    })
}

/// Writes the header on creation, then one row per [`State`].
///
/// As a [`StateSink`] its write errors are counted and logged at most once
/// per second. Writing is buffered file I/O: in the control thread prefer
/// handing states to a writer thread (or recording with `ibvs-monitor`).
#[derive(Debug)]
pub struct CsvWriter<W: Write> {
    out: W,
    line: String,
    rows: u64,
    errors: ErrorLog,
}

impl<W: Write> CsvWriter<W> {
    /// Write the header to `out`.
    pub fn new(mut out: W) -> io::Result<Self> {
        let mut line = header();
        line.push('\n');
        out.write_all(line.as_bytes())?;
        line.clear();
        Ok(Self {
            out,
            line,
            rows: 0,
            errors: ErrorLog::new("telemetry CSV write"),
        })
    }

    /// Append one row.
    pub fn write_state(&mut self, s: &State) -> io::Result<()> {
        self.line.clear();
        format_row(s, &mut self.line);
        self.line.push('\n');
        self.out.write_all(self.line.as_bytes())?;
        self.rows += 1;
        Ok(())
    }

    /// Flush the underlying writer.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    /// Rows written so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Write errors seen through [`StateSink`] so far.
    pub fn error_count(&self) -> u64 {
        self.errors.count()
    }

    /// The underlying writer (not flushed).
    pub fn into_inner(self) -> W {
        self.out
    }
}

impl CsvWriter<BufWriter<File>> {
    /// Create (truncate) `path` and write the header.
    pub fn create(path: &Path) -> Result<Self, CsvError> {
        let io = |source| CsvError::Io {
            source_name: path.display().to_string(),
            source,
        };
        let file = File::create(path).map_err(io)?;
        CsvWriter::new(BufWriter::with_capacity(64 * 1024, file)).map_err(io)
    }
}

impl<W: Write> StateSink for CsvWriter<W> {
    fn publish(&mut self, s: &State) {
        if let Err(e) = self.write_state(s) {
            self.errors.record(&e);
        }
    }
}

/// Reads a State CSV: checks the header, then yields one `State` per row
/// (blank lines skipped).
#[derive(Debug)]
pub struct CsvReader<R: BufRead> {
    input: R,
    source_name: String,
    line_no: usize,
    buf: String,
    header_checked: bool,
}

impl<R: BufRead> CsvReader<R> {
    /// A reader over `input`; `source_name` names it in errors.
    pub fn new(input: R, source_name: &str) -> Self {
        Self {
            input,
            source_name: source_name.into(),
            line_no: 0,
            buf: String::new(),
            header_checked: false,
        }
    }

    fn next_line(&mut self) -> Result<bool, CsvError> {
        self.buf.clear();
        self.line_no += 1;
        match self.input.read_line(&mut self.buf) {
            Ok(0) => Ok(false),
            Ok(_) => Ok(true),
            Err(source) => Err(CsvError::Io {
                source_name: self.source_name.clone(),
                source,
            }),
        }
    }

    fn check_header(&mut self) -> Result<(), CsvError> {
        if !self.next_line()? {
            return Err(CsvError::Empty {
                source_name: self.source_name.clone(),
            });
        }
        let found = self.buf.trim_end_matches(['\n', '\r']);
        if found != header() {
            let mut shown: String = found.chars().take(120).collect();
            if shown.len() < found.len() {
                shown.push('…');
            }
            return Err(CsvError::Header {
                source_name: self.source_name.clone(),
                version: State::VERSION,
                expected: column_count(),
                found: shown,
            });
        }
        Ok(())
    }
}

impl CsvReader<BufReader<File>> {
    /// Open `path`.
    pub fn open(path: &Path) -> Result<Self, CsvError> {
        let file = File::open(path).map_err(|source| CsvError::Io {
            source_name: path.display().to_string(),
            source,
        })?;
        Ok(Self::new(BufReader::new(file), &path.display().to_string()))
    }
}

impl<R: BufRead> Iterator for CsvReader<R> {
    type Item = Result<State, CsvError>;

    fn next(&mut self) -> Option<Self::Item> {
        if !self.header_checked {
            self.header_checked = true;
            if let Err(e) = self.check_header() {
                return Some(Err(e));
            }
        }
        loop {
            match self.next_line() {
                Err(e) => return Some(Err(e)),
                Ok(false) => return None,
                Ok(true) => {}
            }
            let line = self.buf.trim_end_matches(['\n', '\r']);
            if line.trim().is_empty() {
                continue;
            }
            return Some(parse_row(line, &self.source_name, self.line_no));
        }
    }
}

/// Read every State of the file at `path`.
pub fn read_file(path: &Path) -> Result<Vec<State>, CsvError> {
    CsvReader::open(path)?.collect()
}

/// A break in the sequence numbers: `next` followed `after` instead of
/// `after + 1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Gap {
    /// Row index (0-based, data rows) of `next`.
    pub row: u64,
    /// The sequence number before the break.
    pub after: u64,
    /// The sequence number after it.
    pub next: u64,
}

impl Gap {
    /// Samples missing in a forward gap; 0 for a repeat or a step back.
    pub fn missing(&self) -> u64 {
        self.next.saturating_sub(self.after).saturating_sub(1)
    }

    /// True for a repeat or a step back (a restart, or rows out of order).
    pub fn is_backwards(&self) -> bool {
        self.next <= self.after
    }
}

/// Checks that sequence numbers go up by exactly one.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SequenceCheck {
    /// Samples seen.
    pub rows: u64,
    /// First and last sequence numbers seen.
    pub first: Option<u64>,
    pub last: Option<u64>,
    /// Number of breaks (forward gaps and steps back).
    pub breaks: u64,
    /// Samples missing in forward gaps.
    pub missing: u64,
    /// The first [`SequenceCheck::KEPT_GAPS`] breaks.
    pub gaps: Vec<Gap>,
}

impl SequenceCheck {
    /// How many breaks are kept for reporting (all are counted).
    pub const KEPT_GAPS: usize = 100;

    /// An empty check.
    pub fn new() -> Self {
        Self::default()
    }

    /// Account for the next sample's sequence number.
    pub fn push(&mut self, sequence: u64) {
        if let Some(after) = self.last
            && sequence != after.wrapping_add(1)
        {
            let g = Gap {
                row: self.rows,
                after,
                next: sequence,
            };
            self.breaks += 1;
            self.missing += g.missing();
            if self.gaps.len() < Self::KEPT_GAPS {
                self.gaps.push(g);
            }
        }
        self.first.get_or_insert(sequence);
        self.last = Some(sequence);
        self.rows += 1;
    }

    /// True when no sample is missing or out of order.
    pub fn is_contiguous(&self) -> bool {
        self.breaks == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(k: u64) -> State {
        let f = k as f64;
        State {
            version: State::VERSION,
            mode: (k % 5) as u8,
            features_valid: 1,
            _pad: [0; 2],
            sequence: k,
            time_ns: 5_000_000 * k,
            faults: 0x401,
            overruns: 3,
            q: [0.1 * f, -0.2, 1e-7, f64::MAX],
            qdot_measured: [f64::MIN_POSITIVE, -0.0, 2.5, -1.0 / 3.0],
            qdot_command: [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 0.0],
            camera_twist: [1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
            corners: [10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0],
            desired: [11.5; 8],
            feature_age: 0.012,
            error_norm: 123.456,
            period: 0.005,
            jitter: 1e-5,
            bus_time: 0.0013,
            inference_time: 0.02,
        }
    }

    fn same_bits(a: &State, b: &State) -> bool {
        let (mut a, mut b) = (*a, *b);
        let mut va = Bits(Vec::new());
        let mut vb = Bits(Vec::new());
        visit(&mut a, &mut va);
        visit(&mut b, &mut vb);
        va.0 == vb.0
    }

    struct Bits(Vec<u64>);
    impl Visitor for Bits {
        fn u8(&mut self, _: Name, v: &mut u8) {
            self.0.push(*v as u64)
        }
        fn u32(&mut self, _: Name, v: &mut u32) {
            self.0.push(*v as u64)
        }
        fn u64(&mut self, _: Name, v: &mut u64) {
            self.0.push(*v)
        }
        fn f64(&mut self, _: Name, v: &mut f64) {
            self.0.push(v.to_bits())
        }
    }

    /// Sums the sizes of the visited fields: with `_pad` (2 bytes) that
    /// must be the whole struct, so a field added to `State` but not to
    /// [`visit`] fails here.
    struct Size(usize);
    impl Visitor for Size {
        fn u8(&mut self, _: Name, _: &mut u8) {
            self.0 += 1
        }
        fn u32(&mut self, _: Name, _: &mut u32) {
            self.0 += 4
        }
        fn u64(&mut self, _: Name, _: &mut u64) {
            self.0 += 8
        }
        fn f64(&mut self, _: Name, _: &mut f64) {
            self.0 += 8
        }
    }

    #[test]
    fn every_field_is_a_column() {
        let mut s = Size(0);
        visit(&mut State::default(), &mut s);
        assert_eq!(s.0 + 2, std::mem::size_of::<State>());
        let h = header();
        assert!(h.starts_with("version,mode,features_valid,sequence,time_ns,faults,overruns,q_0,"));
        assert!(h.ends_with(",feature_age,error_norm,period,jitter,bus_time,inference_time"));
        assert!(h.contains(",corners_7,desired_0,"));
        assert_eq!(column_count(), 7 + 4 * 3 + 6 + 8 * 2 + 6);
    }

    #[test]
    fn rows_round_trip_bit_for_bit() {
        let mut w = CsvWriter::new(Vec::new()).unwrap();
        for k in 0..50 {
            w.write_state(&sample(k)).unwrap();
        }
        assert_eq!(w.rows(), 50);
        let bytes = w.into_inner();
        let back: Vec<State> = CsvReader::new(&bytes[..], "mem")
            .collect::<Result<_, _>>()
            .unwrap();
        assert_eq!(back.len(), 50);
        for (k, s) in back.iter().enumerate() {
            assert!(same_bits(s, &sample(k as u64)), "row {k}: {s:?}");
        }
        let text = String::from_utf8(bytes).unwrap();
        assert!(text.contains(",NaN,inf,-inf,"), "{text}");
    }

    #[test]
    fn bad_files_name_line_column_and_value() {
        let h = header();
        let e = CsvReader::new(&b""[..], "f.csv")
            .next()
            .unwrap()
            .unwrap_err();
        assert!(matches!(e, CsvError::Empty { .. }), "{e}");

        let e = CsvReader::new(&b"a,b\n"[..], "f.csv")
            .next()
            .unwrap()
            .unwrap_err();
        assert!(e.to_string().starts_with("f.csv: line 1"), "{e}");

        let mut row = String::new();
        format_row(&sample(7), &mut row);
        let bad = row.replacen("123.456", "12x", 1);
        let text = format!("{h}\n{row}\n\n{bad}\n");
        let mut r = CsvReader::new(text.as_bytes(), "f.csv");
        assert_eq!(r.next().unwrap().unwrap().sequence, 7);
        let e = r.next().unwrap().unwrap_err().to_string();
        assert!(
            e.contains("line 4") && e.contains("(error_norm)") && e.contains("\"12x\""),
            "{e}"
        );

        let short = row.rsplit_once(',').unwrap().0;
        let e = parse_row(short, "f.csv", 2).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("columns"), "{e}");
        let long = format!("{row},1");
        let e = parse_row(&long, "f.csv", 3).unwrap_err().to_string();
        assert!(
            e.contains(&format!("{} columns", column_count() + 1)),
            "{e}"
        );
        let e = parse_row(&row.replacen("7", "-7", 1), "f.csv", 2)
            .unwrap_err()
            .to_string();
        assert!(e.contains("unsigned"), "{e}");
    }

    #[test]
    fn sequence_check_reports_gaps_and_steps_back() {
        let mut c = SequenceCheck::new();
        for s in [5, 6, 7, 10, 11, 11, 3, 4] {
            c.push(s);
        }
        assert_eq!(c.rows, 8);
        assert_eq!((c.first, c.last), (Some(5), Some(4)));
        assert_eq!(c.breaks, 3);
        assert_eq!(c.missing, 2);
        assert_eq!(
            c.gaps,
            vec![
                Gap {
                    row: 3,
                    after: 7,
                    next: 10
                },
                Gap {
                    row: 5,
                    after: 11,
                    next: 11
                },
                Gap {
                    row: 6,
                    after: 11,
                    next: 3
                },
            ]
        );
        assert!(c.gaps[1].is_backwards() && !c.gaps[0].is_backwards());
        assert!(!c.is_contiguous());
        let mut ok = SequenceCheck::new();
        (100..200).for_each(|s| ok.push(s));
        assert!(ok.is_contiguous());
    }
}
