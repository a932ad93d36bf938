//! Driving logs: CSV with a header `t,x,y,v,psi` and optionally `u1,u2` (the control applied
//! from a row to the next). Extra columns are allowed and ignored; columns may come in any
//! order. Every number must be finite, `v` non-negative, and `t` strictly increasing.

use crate::dynamics::{Control, State};
use crate::error::{ModelError, Result};
use std::path::Path;

/// One row of a driving log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogRow {
    /// Time (s).
    pub t: f64,
    /// State at `t`.
    pub state: State,
    /// Control applied from this row to the next, when the log records it.
    pub control: Option<Control>,
}

const REQUIRED: [&str; 5] = ["t", "x", "y", "v", "psi"];

/// Reads a driving log. Errors name the file, the line and the column.
pub fn read_log(path: impl AsRef<Path>) -> Result<Vec<LogRow>> {
    let path = path.as_ref();
    let file = std::fs::File::open(path).map_err(|e| ModelError::io(path, e))?;
    read_log_from(file, path)
}

/// Fails when one of `names` is a column more than once: reading the first of them silently
/// would ignore the other.
pub(crate) fn check_unique_columns<'a>(
    path: &Path,
    headers: &[String],
    names: impl IntoIterator<Item = &'a &'a str>,
) -> Result<()> {
    for name in names {
        let at: Vec<usize> = headers
            .iter()
            .enumerate()
            .filter(|(_, h)| h == name)
            .map(|(i, _)| i + 1)
            .collect();
        if at.len() > 1 {
            return Err(ModelError::parse(
                path,
                1,
                Some(at[1] as u64),
                format!(
                    "column {name:?} appears twice (fields {} and {})",
                    at[0], at[1]
                ),
            ));
        }
    }
    Ok(())
}

/// Reads a driving log from any reader; `path` is used in error messages.
pub fn read_log_from(reader: impl std::io::Read, path: &Path) -> Result<Vec<LogRow>> {
    // Streamed through the guard: a NUL byte or an endless line ends the read at once.
    let (reader, track) = crate::guard::lines(reader);
    let csv_error = |path: &Path, e: &csv::Error| guarded_csv_error(path, e, &track.borrow());
    let mut rdr = csv::ReaderBuilder::new()
        .has_headers(true)
        .trim(csv::Trim::All)
        .from_reader(reader);
    let headers = rdr
        .headers()
        .map_err(|e| csv_error(path, &e))?
        .iter()
        .map(|h| h.to_string())
        .collect::<Vec<_>>();
    let find = |name: &str| headers.iter().position(|h| h == name);
    check_unique_columns(path, &headers, REQUIRED.iter().chain(&["u1", "u2"]))?;
    let mut cols = [0usize; 5];
    for (k, name) in REQUIRED.iter().enumerate() {
        cols[k] = find(name).ok_or_else(|| {
            ModelError::parse(
                path,
                1,
                None,
                format!(
                    "missing column {name:?} (the header needs t,x,y,v,psi; found {})",
                    headers.join(",")
                ),
            )
        })?;
    }
    let ucols = match (find("u1"), find("u2")) {
        (Some(a), Some(b)) => Some((a, b)),
        (None, None) => None,
        (Some(_), None) => {
            return Err(ModelError::parse(
                path,
                1,
                None,
                "column \"u1\" without \"u2\"",
            ))
        }
        (None, Some(_)) => {
            return Err(ModelError::parse(
                path,
                1,
                None,
                "column \"u2\" without \"u1\"",
            ))
        }
    };
    let mut rows = Vec::new();
    let mut record = csv::StringRecord::new();
    let mut prev_t = f64::NEG_INFINITY;
    loop {
        match rdr.read_record(&mut record) {
            Ok(false) => break,
            Ok(true) => {}
            Err(e) => return Err(csv_error(path, &e)),
        }
        let line = record.position().map(|p| p.line()).unwrap_or(0);
        let num = |col: usize| -> Result<f64> {
            let name = &headers[col];
            let cell = record.get(col).unwrap_or("");
            let v: f64 = cell.parse().map_err(|_| {
                ModelError::parse(
                    path,
                    line,
                    Some(col as u64 + 1),
                    format!("{name} = {cell:?} is not a number"),
                )
            })?;
            if !v.is_finite() {
                return Err(ModelError::parse(
                    path,
                    line,
                    Some(col as u64 + 1),
                    format!("{name} = {cell} is not finite"),
                ));
            }
            Ok(v)
        };
        let t = num(cols[0])?;
        let state = State::new(num(cols[1])?, num(cols[2])?, num(cols[3])?, num(cols[4])?);
        if state.v < 0.0 {
            return Err(ModelError::parse(
                path,
                line,
                Some(cols[3] as u64 + 1),
                format!("v = {} is negative", state.v),
            ));
        }
        if t <= prev_t {
            return Err(ModelError::parse(
                path,
                line,
                Some(cols[0] as u64 + 1),
                format!("t = {t} does not increase (previous row has t = {prev_t})"),
            ));
        }
        prev_t = t;
        let control = match ucols {
            Some((a, b)) => Some(Control::new(num(a)?, num(b)?)),
            None => None,
        };
        rows.push(LogRow { t, state, control });
    }
    if rows.is_empty() {
        return Err(ModelError::parse(
            path,
            1,
            None,
            "the log has a header but no rows",
        ));
    }
    Ok(rows)
}

/// [`csv_error`], or the guard's refusal at its line when the guard refused the input.
pub(crate) fn guarded_csv_error(
    path: &Path,
    e: &csv::Error,
    track: &crate::guard::Tracker,
) -> ModelError {
    match (e.kind(), track.fault()) {
        (csv::ErrorKind::Io(_), Some((line, col, m))) => {
            ModelError::parse(path, *line as u64, Some(*col as u64), m.clone())
        }
        _ => csv_error(path, e),
    }
}

pub(crate) fn csv_error(path: &Path, e: &csv::Error) -> ModelError {
    let line = e.position().map(|p| p.line()).unwrap_or(1);
    let msg = match e.kind() {
        csv::ErrorKind::UnequalLengths {
            expected_len, len, ..
        } => {
            format!("row has {len} fields, the header has {expected_len}")
        }
        csv::ErrorKind::Utf8 { .. } => "invalid UTF-8".to_string(),
        _ => e.to_string(),
    };
    ModelError::parse(path, line, None, msg)
}

/// Writes a driving log with the columns `t,x,y,v,psi` and, when every row has one, `u1,u2`.
pub fn write_log(path: impl AsRef<Path>, rows: &[LogRow]) -> Result<()> {
    let path = path.as_ref();
    let with_u = !rows.is_empty() && rows.iter().all(|r| r.control.is_some());
    let io = |e: std::io::Error| ModelError::io(path, e);
    let mut w = csv::Writer::from_path(path).map_err(|e| io(e.into()))?;
    let mut header = REQUIRED.to_vec();
    if with_u {
        header.extend(["u1", "u2"]);
    }
    w.write_record(&header).map_err(|e| io(e.into()))?;
    for r in rows {
        let mut rec = vec![r.t, r.state.x, r.state.y, r.state.v, r.state.psi];
        if with_u {
            let u = r.control.expect("checked above");
            rec.extend([u.u1, u.u2]);
        }
        // `{}` of f64 prints the shortest string that reads back to the same bits.
        w.write_record(rec.iter().map(|v| v.to_string()))
            .map_err(|e| io(e.into()))?;
    }
    w.flush().map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read(s: &str) -> Result<Vec<LogRow>> {
        read_log_from(s.as_bytes(), Path::new("log.csv"))
    }

    fn err(s: &str) -> String {
        read(s).unwrap_err().to_string()
    }

    #[test]
    fn reads_any_column_order_and_extras() {
        let r = read("psi,t,x,y,v,extra\n0.1,0,1,2,3,a\n0.2,0.1,1.5,2,3,b\n").unwrap();
        assert_eq!(r.len(), 2);
        assert_eq!(r[1].state, State::new(1.5, 2.0, 3.0, 0.2));
        assert!(r[0].control.is_none());
        let r = read("t,x,y,v,psi,u1,u2\n0,0,0,1,0,0.5,-0.1\n").unwrap();
        assert_eq!(r[0].control, Some(Control::new(0.5, -0.1)));
    }

    #[test]
    fn bad_logs_name_file_line_and_column() {
        assert_eq!(
            err("t,x,y,psi\n0,0,0,0\n")
                .split(':')
                .take(2)
                .collect::<Vec<_>>(),
            ["log.csv", "1"]
        );
        assert!(err("t,x,y,psi\n0,0,0,0\n").contains("missing column \"v\""));
        assert!(err("t,x,y,v,psi\n0,0,0,1,0\n0.1,0,abc,1,0\n")
            .starts_with("log.csv:3:3: y = \"abc\" is not a number"));
        assert!(err("t,x,y,v,psi\n0,0,0,NaN,0\n").starts_with("log.csv:2:4: v = NaN is not finite"));
        assert!(err("t,x,y,v,psi\n0,0,0,1,0\n0,0,0,1,0\n")
            .starts_with("log.csv:3:1: t = 0 does not increase"));
        assert!(err("t,x,y,v,psi\n0,0,0,1,0\n0.1,0,0\n").starts_with("log.csv:3: row has 3 fields"));
        assert!(err("t,x,y,v,psi,u1\n0,0,0,1,0,1\n").contains("\"u1\" without \"u2\""));
        assert!(err("t,x,y,v,psi\n").contains("no rows"));
        assert!(err("t,x,y,v,psi\n0,0,0,-1,0\n").contains("negative"));
        assert!(err("").contains("missing column"));
        // A column given twice is an error, not silently the first.
        assert_eq!(
            err("t,x,y,v,psi,x\n0,0,0,1,0,5\n"),
            "log.csv:1:6: column \"x\" appears twice (fields 2 and 6)"
        );
        assert!(
            err("t,x,y,v,psi,u1,u2,u1\n0,0,0,1,0,0,0,1\n").contains("column \"u1\" appears twice")
        );
    }

    #[test]
    fn endless_input_stops_after_a_bounded_read() {
        use crate::guard::Endless;
        let e = read_log_from(Endless(0), Path::new("zero.csv")).unwrap_err();
        assert_eq!(e.to_string(), "zero.csv:1:1: a NUL byte: not a text file");
        let e = read_log_from(Endless(b'x'), Path::new("x.csv")).unwrap_err();
        assert!(e.to_string().starts_with("x.csv:1:"), "{e}");
        assert!(e.to_string().contains("line longer than"), "{e}");
        // A NUL byte after a good header and row names its line.
        let text = b"t,x,y,v,psi\n0,0,0,1,0\n".iter().copied();
        let input: Vec<u8> = text.chain(std::iter::repeat_n(0, 10)).collect();
        let e = read_log_from(&input[..], Path::new("l.csv")).unwrap_err();
        assert_eq!(e.to_string(), "l.csv:3:1: a NUL byte: not a text file");
    }

    #[test]
    fn round_trips_bits() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("l.csv");
        let rows = vec![
            LogRow {
                t: 0.0,
                state: State::new(0.1 + 0.2, 1e-17, 20.0, -3.0),
                control: Some(Control::new(0.1, -0.45)),
            },
            LogRow {
                t: 0.1,
                state: State::new(1.0 / 3.0, 2.0, 19.9, 0.0),
                control: Some(Control::new(0.0, 0.0)),
            },
        ];
        write_log(&p, &rows).unwrap();
        assert_eq!(read_log(&p).unwrap(), rows);
    }
}
