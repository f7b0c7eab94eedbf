//! `metrics.csv` plus TensorBoard scalars from one call.
//!
//! The CSV has a fixed header chosen when the logger is created; each row is flushed as a whole
//! line, so a crash leaves a readable prefix. The same values go to a TensorBoard event file as
//! scalars tagged by column name.

use crate::tensorboard::EventWriter;
use metarl_core::{Error, Result};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Writes metrics rows to CSV and TensorBoard.
pub struct MetricsLogger {
    path: PathBuf,
    csv: BufWriter<File>,
    columns: Vec<String>,
    tb: Option<EventWriter>,
    rows: u64,
}

impl MetricsLogger {
    /// Creates `dir/metrics.csv` with the given columns (the first is the step column) and,
    /// with `tensorboard`, an event file in `dir`.
    pub fn create(dir: &Path, columns: &[&str], tensorboard: bool) -> Result<Self> {
        let path = dir.join("metrics.csv");
        let file = File::create(&path).map_err(|e| Error::io(&path, e))?;
        let mut csv = BufWriter::new(file);
        writeln!(csv, "{}", columns.join(",")).map_err(|e| Error::io(&path, e))?;
        let tb = if tensorboard {
            Some(EventWriter::create(dir)?)
        } else {
            None
        };
        Ok(MetricsLogger {
            path,
            csv,
            columns: columns.iter().map(|s| s.to_string()).collect(),
            tb,
            rows: 0,
        })
    }

    /// Opens an existing `dir/metrics.csv` for appending (its header must be `columns`) and,
    /// with `tensorboard_dir`, a new event file there: a resumed run's events go to a folder
    /// of their own, because an event file cannot be cut back to a checkpoint.
    pub fn reopen(dir: &Path, columns: &[&str], tensorboard_dir: Option<&Path>) -> Result<Self> {
        let path = dir.join("metrics.csv");
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        let header = columns.join(",");
        if text.lines().next() != Some(header.as_str()) {
            return Err(Error::Corrupt {
                path,
                what: format!("metrics.csv does not start with the header `{header}`"),
            });
        }
        let file = std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .map_err(|e| Error::io(&path, e))?;
        let tb = match tensorboard_dir {
            Some(d) => {
                std::fs::create_dir_all(d).map_err(|e| Error::io(d, e))?;
                Some(EventWriter::create(d)?)
            }
            None => None,
        };
        Ok(MetricsLogger {
            path,
            csv: BufWriter::new(file),
            columns: columns.iter().map(|s| s.to_string()).collect(),
            tb,
            rows: 0,
        })
    }

    /// Appends one row; `values` follow the columns after the step column.
    pub fn log(&mut self, step: u64, values: &[f64]) -> Result<()> {
        if values.len() + 1 != self.columns.len() {
            return Err(Error::Other(format!(
                "metrics row has {} values for {} columns",
                values.len() + 1,
                self.columns.len()
            )));
        }
        let mut line = step.to_string();
        for v in values {
            line.push(',');
            line.push_str(&csv_number(*v));
        }
        line.push('\n');
        self.csv
            .write_all(line.as_bytes())
            .map_err(|e| Error::io(&self.path, e))?;
        if let Some(tb) = &mut self.tb {
            for (name, v) in self.columns[1..].iter().zip(values) {
                tb.add_scalar(name, step as i64, *v as f32)?;
            }
        }
        self.rows += 1;
        if self.rows.is_multiple_of(256) {
            self.flush()?;
        }
        Ok(())
    }

    /// Flushes both files.
    pub fn flush(&mut self) -> Result<()> {
        self.csv.flush().map_err(|e| Error::io(&self.path, e))?;
        if let Some(tb) = &mut self.tb {
            tb.flush()?;
        }
        Ok(())
    }

    /// Path of the TensorBoard event file, if any.
    pub fn tensorboard_path(&self) -> Option<&Path> {
        self.tb.as_ref().map(|t| t.path())
    }
}

impl Drop for MetricsLogger {
    fn drop(&mut self) {
        let _ = self.flush();
    }
}

/// How every metarl CSV writes a number: Rust's shortest round-trip form (`0.25`, `200000`,
/// never an exponent), `inf` / `-inf` for infinities, and `NaN` both for a real NaN and for
/// "no value" (an iteration that finished no episode). One spelling, so that every cell of a
/// numeric column reads with Python's `float()`, pandas and `str::parse::<f64>` alike; an empty
/// cell would break `float()`.
pub fn csv_number(v: f64) -> String {
    if v.is_nan() {
        CSV_NAN.into()
    } else {
        v.to_string()
    }
}

/// [`csv_number`] of an optional value: `None` is `NaN`.
pub fn csv_opt(v: Option<f64>) -> String {
    v.map_or_else(|| CSV_NAN.into(), csv_number)
}

/// The one spelling of NaN (and of a missing value) in metarl's CSV files.
pub const CSV_NAN: &str = "NaN";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_have_one_spelling_that_reads_back() {
        let cases = [
            (0.25, "0.25"),
            (200000.0, "200000"),
            (-3.5, "-3.5"),
            (1e-7, "0.0000001"),
            (f64::INFINITY, "inf"),
            (f64::NEG_INFINITY, "-inf"),
            (f64::NAN, "NaN"),
        ];
        for (v, text) in cases {
            assert_eq!(csv_number(v), text);
            let back: f64 = text.parse().unwrap();
            assert!(back == v || (back.is_nan() && v.is_nan()), "{text}");
        }
        assert_eq!(csv_opt(None), "NaN");
        assert_eq!(csv_opt(Some(1.5)), "1.5");
        // Shortest round trip: the written text gives back the same bits.
        let x = 0.1 + 0.2;
        assert_eq!(csv_number(x).parse::<f64>().unwrap().to_bits(), x.to_bits());
    }

    #[test]
    fn a_logged_nan_is_written_as_nan() {
        let dir = std::env::temp_dir().join(format!("metarl-metrics-nan-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut m = MetricsLogger::create(&dir, &["step", "a", "b"], false).unwrap();
        m.log(1, &[f64::NAN, 2.0]).unwrap();
        drop(m);
        let text = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
        assert_eq!(text, "step,a,b\n1,NaN,2\n");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
