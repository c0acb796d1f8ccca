//! CSV logs of a run: one row per logged step, `step` first, then the caller's columns.
//! Every row is flushed as it is written so a killed run loses at most the row in flight; on
//! resume, rows past the resumed step are dropped so the log matches the checkpoint.

use crate::{Result, TrainError};
use std::fs::{File, OpenOptions};
use std::path::{Path, PathBuf};

use omnitrack_data::durable::write_atomic;

/// Columns of the validation log, after `step`.
pub(crate) const VALIDATION_COLUMNS: [&str; 5] = ["HOTA", "DetA", "AssA", "IDF1", "MOTA"];
/// Columns of the held-out families' scores, after the validation columns.
const HELDOUT_COLUMNS: [&str; 5] = [
    "heldout_HOTA",
    "heldout_DetA",
    "heldout_AssA",
    "heldout_IDF1",
    "heldout_MOTA",
];
/// Column of the training sequence's HOTA, last.
const TRAIN_SEQUENCE_COLUMN: &str = "train_HOTA";

/// The validation log's columns after `step` for a run that scores the held-out families
/// and a training sequence (each when asked).
pub(crate) fn validation_columns(heldout: bool, train_sequence: bool) -> Vec<&'static str> {
    let mut columns = VALIDATION_COLUMNS.to_vec();
    if heldout {
        columns.extend(HELDOUT_COLUMNS);
    }
    if train_sequence {
        columns.push(TRAIN_SEQUENCE_COLUMN);
    }
    columns
}

/// Everything one validation scored.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValidationReport {
    /// The validation sequences: the best network is chosen on these.
    pub val: ValidationMetrics,
    /// The held-out families' sequences (synthetic data).
    pub heldout: Option<ValidationMetrics>,
    /// HOTA of one training sequence, to show memorising.
    pub train_hota: Option<f64>,
}

impl ValidationReport {
    /// The values in the order of [`validation_columns`].
    pub fn values(&self) -> Vec<f64> {
        let mut v = self.val.values().to_vec();
        if let Some(h) = self.heldout {
            v.extend(h.values());
        }
        v.extend(self.train_hota);
        v
    }
}

/// Validation metrics of one evaluation, as fractions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValidationMetrics {
    /// Higher Order Tracking Accuracy.
    pub hota: f64,
    /// Detection accuracy.
    pub deta: f64,
    /// Association accuracy.
    pub assa: f64,
    /// Identity F1.
    pub idf1: f64,
    /// CLEAR MOT accuracy.
    pub mota: f64,
}

impl ValidationMetrics {
    /// The values in the order of the validation log's columns: HOTA, DetA, AssA, IDF1, MOTA.
    pub fn values(&self) -> [f64; 5] {
        [self.hota, self.deta, self.assa, self.idf1, self.mota]
    }
}

/// One row of a log.
#[derive(Debug, Clone, PartialEq)]
pub struct LogRow {
    /// Training step the row belongs to.
    pub step: u64,
    /// Values of the columns after `step`.
    pub values: Vec<f64>,
}

/// A log read back from disk.
#[derive(Debug, Clone, PartialEq)]
pub struct LogTable {
    /// Column names after `step`.
    pub columns: Vec<String>,
    /// The rows, in file order.
    pub rows: Vec<LogRow>,
}

impl LogTable {
    /// Reads a log written by `CsvLog` (`train.csv`, `val.csv`); malformed lines are errors
    /// naming file and line.
    pub fn read(path: &Path) -> Result<Self> {
        let text = omnitrack_data::read_text(path)?;
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(false)
            .flexible(true)
            .trim(csv::Trim::All)
            .from_reader(text.as_bytes());
        let mut records = reader.records();
        let header = records
            .next()
            .ok_or_else(|| csv_error(path, 1, "empty file, no header"))?
            .map_err(|e| from_csv(path, e))?;
        let columns = parse_header(path, &header)?;
        let rows = records
            .map(|record| {
                let record = record.map_err(|e| from_csv(path, e))?;
                parse_row(path, &record, columns.len())
            })
            .collect::<Result<_>>()?;
        Ok(LogTable { columns, rows })
    }

    /// `(step, value)` points of the named column (rows too short for it are skipped); `None`
    /// if there is no such column.
    pub fn column(&self, name: &str) -> Option<Vec<(u64, f64)>> {
        let index = self.columns.iter().position(|c| c == name)?;
        Some(
            self.rows
                .iter()
                .filter_map(|r| r.values.get(index).map(|&v| (r.step, v)))
                .collect(),
        )
    }

    /// The log's bytes, as [`CsvLog`] writes them.
    fn to_csv(&self, path: &Path) -> Result<Vec<u8>> {
        let mut out = csv::Writer::from_writer(Vec::new());
        out.write_record(header_fields(&self.columns))
            .map_err(|e| from_csv(path, e))?;
        for row in &self.rows {
            out.write_record(row_fields(row.step, &row.values))
                .map_err(|e| from_csv(path, e))?;
        }
        out.into_inner()
            .map_err(|e| TrainError::io(path, e.into_error()))
    }
}

/// An open log that appends rows.
#[derive(Debug)]
pub(crate) struct CsvLog {
    path: PathBuf,
    file: csv::Writer<File>,
    columns: usize,
}

impl CsvLog {
    /// Starts a new log at `path` (replacing any file there) with header `step,<columns>`.
    pub(crate) fn create(path: &Path, columns: &[&str]) -> Result<Self> {
        let table = LogTable {
            columns: columns.iter().map(|c| c.to_string()).collect(),
            rows: Vec::new(),
        };
        write_atomic(path, &table.to_csv(path)?)?;
        Self::open_append(path, columns.len())
    }

    /// Continues the log of a run resumed at `step`: rows after `step` are dropped (the file is
    /// rewritten atomically). The header must match `columns`; a missing file starts a new log.
    pub(crate) fn resume(path: &Path, columns: &[&str], step: u64) -> Result<Self> {
        if !path.exists() {
            return Self::create(path, columns);
        }
        let mut table = LogTable::read(path)?;
        if table.columns != columns {
            let message = format!(
                "header {:?} does not match the expected {columns:?}",
                table.columns
            );
            return Err(csv_error(path, 1, &message));
        }
        table.rows.retain(|r| r.step <= step);
        write_atomic(path, &table.to_csv(path)?)?;
        Self::open_append(path, columns.len())
    }

    fn open_append(path: &Path, columns: usize) -> Result<Self> {
        let file = OpenOptions::new()
            .append(true)
            .open(path)
            .map_err(|e| TrainError::io(path, e))?;
        Ok(CsvLog {
            path: path.to_path_buf(),
            file: csv::Writer::from_writer(file),
            columns,
        })
    }

    /// Appends one row and flushes it.
    pub(crate) fn append(&mut self, step: u64, values: &[f64]) -> Result<()> {
        if values.len() != self.columns {
            return Err(TrainError::InvalidInput(format!(
                "{}: row has {} values, the log has {} columns",
                self.path.display(),
                values.len(),
                self.columns
            )));
        }
        let path = &self.path;
        self.file
            .write_record(row_fields(step, values))
            .map_err(|e| from_csv(path, e))?;
        self.file.flush().map_err(|e| TrainError::io(path, e))
    }

    /// The log's file.
    pub(crate) fn path(&self) -> &Path {
        &self.path
    }
}

fn header_fields(columns: &[String]) -> impl Iterator<Item = &str> {
    std::iter::once("step").chain(columns.iter().map(String::as_str))
}

/// `step` and the values, each as `{}` prints it: the shortest text that parses back to the
/// same f64 (the csv crate's own number format would differ from the logs written so far).
fn row_fields(step: u64, values: &[f64]) -> impl Iterator<Item = String> {
    std::iter::once(step.to_string()).chain(values.iter().map(f64::to_string))
}

fn parse_header(path: &Path, header: &csv::StringRecord) -> Result<Vec<String>> {
    let mut names = header.iter();
    if names.next() != Some("step") {
        return Err(csv_error(path, 1, "the first column must be `step`"));
    }
    Ok(names.map(str::to_string).collect())
}

fn parse_row(path: &Path, record: &csv::StringRecord, columns: usize) -> Result<LogRow> {
    let line_no = record_line(record);
    let mut fields = record.iter();
    let step_text = fields.next().unwrap_or_default();
    let step = step_text.parse::<u64>().map_err(|_| {
        csv_error(
            path,
            line_no,
            &format!("step `{step_text}` is not a whole number"),
        )
    })?;
    let values = fields
        .map(|f| {
            f.parse::<f64>()
                .map_err(|_| csv_error(path, line_no, &format!("`{f}` is not a number")))
        })
        .collect::<Result<Vec<f64>>>()?;
    if values.len() != columns {
        let message = format!("{} values, the header has {columns} columns", values.len());
        return Err(csv_error(path, line_no, &message));
    }
    Ok(LogRow { step, values })
}

/// The 1-based line a record starts on.
fn record_line(record: &csv::StringRecord) -> usize {
    record.position().map_or(0, |p| p.line() as usize)
}

/// A reader's or writer's error, at the line it names.
fn from_csv(path: &Path, error: csv::Error) -> TrainError {
    let line = error.position().map_or(0, |p| p.line() as usize);
    let message = error.to_string();
    match error.into_kind() {
        csv::ErrorKind::Io(error) => TrainError::io(path, error),
        _ => csv_error(path, line, &message),
    }
}

fn csv_error(path: &Path, line: usize, message: &str) -> TrainError {
    TrainError::Csv {
        path: path.to_path_buf(),
        line,
        message: message.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::fs;

    const COLUMNS: [&str; 3] = ["lr", "loss", "loss_class"];

    #[test]
    fn report_values_follow_the_columns() {
        let m = |x: f64| ValidationMetrics {
            hota: x,
            deta: x + 0.01,
            assa: x + 0.02,
            idf1: x + 0.03,
            mota: x + 0.04,
        };
        let report = ValidationReport {
            val: m(0.5),
            heldout: Some(m(0.3)),
            train_hota: Some(0.9),
        };
        let columns = validation_columns(true, true);
        let values = report.values();
        assert_eq!(columns.len(), values.len());
        let at = |name: &str| values[columns.iter().position(|c| *c == name).unwrap()];
        assert_eq!((at("HOTA"), at("MOTA")), (0.5, m(0.5).mota));
        assert_eq!((at("heldout_HOTA"), at("heldout_IDF1")), (0.3, m(0.3).idf1));
        assert_eq!(at("train_HOTA"), 0.9);
        assert_eq!(validation_columns(false, false), VALIDATION_COLUMNS);
        let only_val = ValidationReport {
            heldout: None,
            train_hota: None,
            ..report
        };
        assert_eq!(only_val.values(), m(0.5).values());
    }

    #[test]
    fn rows_are_readable_immediately() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("train.csv");
        let mut log = CsvLog::create(&path, &COLUMNS).unwrap();
        log.append(1, &[1e-4, 2.5, 0.125]).unwrap();
        log.append(2, &[2e-4, f64::NAN, 0.1]).unwrap();
        // Read while the log is still open: every row was flushed.
        let table = LogTable::read(&path).unwrap();
        assert_eq!(table.columns, COLUMNS);
        assert_eq!(table.rows.len(), 2);
        assert_eq!(
            table.rows[0],
            LogRow {
                step: 1,
                values: vec![1e-4, 2.5, 0.125]
            }
        );
        assert!(table.rows[1].values[1].is_nan());
        assert_eq!(
            table.column("loss_class").unwrap(),
            vec![(1, 0.125), (2, 0.1)]
        );
        assert!(table.column("nope").is_none());
        assert!(log.append(3, &[1.0]).is_err());
    }

    #[test]
    fn resume_drops_rows_after_the_step() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("train.csv");
        let mut log = CsvLog::create(&path, &COLUMNS).unwrap();
        for step in 1..=5 {
            log.append(step, &[0.1, step as f64, 0.0]).unwrap();
        }
        drop(log);
        let mut log = CsvLog::resume(&path, &COLUMNS, 3).unwrap();
        log.append(4, &[0.1, 40.0, 0.0]).unwrap();
        let steps: Vec<(u64, f64)> = LogTable::read(&path).unwrap().column("loss").unwrap();
        assert_eq!(steps, vec![(1, 1.0), (2, 2.0), (3, 3.0), (4, 40.0)]);
    }

    #[test]
    fn resume_without_a_file_starts_fresh_and_checks_the_header() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("val.csv");
        let mut log = CsvLog::resume(&path, &VALIDATION_COLUMNS, 10).unwrap();
        let m = ValidationMetrics {
            hota: 0.4,
            deta: 0.5,
            assa: 0.3,
            idf1: 0.6,
            mota: 0.2,
        };
        log.append(10, &m.values()).unwrap();
        assert_eq!(
            LogTable::read(&path).unwrap().column("AssA").unwrap(),
            vec![(10, 0.3)]
        );
        let err = CsvLog::resume(&path, &COLUMNS, 10).unwrap_err();
        assert!(err.to_string().contains("val.csv:1:"), "{err}");
    }

    #[test]
    fn header_and_numbers_are_written_as_before() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("train.csv");
        let mut log = CsvLog::create(&path, &COLUMNS).unwrap();
        log.append(1, &[1e-4, 2.5, 0.125]).unwrap();
        log.append(2, &[2e-4, f64::NAN, 1e-10]).unwrap();
        log.append(30, &[f64::INFINITY, -0.0, 3.0]).unwrap();
        assert_eq!(
            fs::read_to_string(&path).unwrap(),
            "step,lr,loss,loss_class\n1,0.0001,2.5,0.125\n2,0.0002,NaN,0.0000000001\n30,inf,-0,3\n"
        );
    }

    #[test]
    fn the_shipped_logs_are_rewritten_byte_for_byte() {
        let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../checkpoints/small-synth");
        let dir = tempfile::tempdir().unwrap();
        for file in [
            "train.csv",
            "val.csv",
            "patchwork/train.csv",
            "patchwork/val.csv",
            "patchwork-75/train.csv",
            "patchwork-75/val.csv",
            "classic-more/train.csv",
            "classic-more/val.csv",
            "ctl256/train.csv",
            "ctl256/val.csv",
            "ft128/train.csv",
            "ft128/val.csv",
            "varied-ft32/train.csv",
            "varied-ft32/val.csv",
            "classic-ft/train.csv",
            "classic-ft/val.csv",
        ] {
            let bytes = fs::read(shipped.join(file)).unwrap();
            let name = file.replace('/', "-");
            let path = dir.path().join(&name);
            fs::write(&path, &bytes).unwrap();
            let columns = LogTable::read(&path).unwrap().columns;
            let columns: Vec<&str> = columns.iter().map(String::as_str).collect();
            drop(CsvLog::resume(&path, &columns, u64::MAX).unwrap());
            assert!(fs::read(&path).unwrap() == bytes, "{name} changed");
        }
    }

    #[test]
    fn malformed_lines_name_file_and_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.csv");
        fs::write(&path, "step,loss\n1,0.5\n2,abc\n").unwrap();
        let err = LogTable::read(&path).unwrap_err();
        assert!(err.to_string().contains("bad.csv:3:"), "{err}");
        fs::write(&path, "step,loss\n1,0.5,7\n").unwrap();
        assert!(
            LogTable::read(&path)
                .unwrap_err()
                .to_string()
                .contains("bad.csv:2:")
        );
        fs::write(&path, "loss\n").unwrap();
        assert!(LogTable::read(&path).is_err());
        fs::write(&path, "").unwrap();
        assert!(LogTable::read(&path).is_err());
    }
}
