//! A streaming input guard for the text readers (CommonRoad, NGSIM, FCD, SUMO XML, CSV logs
//! and road users, parameter tables).
//!
//! [`Guarded`] wraps a [`BufRead`] and, as the parser consumes bytes,
//!
//! - counts lines, so that a fault can be placed at a line and column without holding the
//!   file in memory ([`Tracker::line_col`]);
//! - refuses NUL bytes (neither XML nor a text table holds one; a file of NUL bytes such as
//!   `/dev/zero` ends at the first one instead of being read whole);
//! - refuses a run of more than `max_run` bytes without one of its delimiters (for XML `<`
//!   and `>`: a text or tag longer than that; for a table `\n`: a line longer than that), so
//!   that no single token can make the parser buffer gigabytes;
//! - skips a UTF-8 byte-order mark at the start (positions count from after it).
//!
//! A refusal is an I/O error of kind `InvalidData` whose text is kept in the shared
//! [`Tracker`] ([`Tracker::fault`]), so the reader can report it with its line.

use std::cell::RefCell;
use std::collections::VecDeque;
use std::io::{self, BufRead, Read};
use std::rc::Rc;

/// How many recent line starts are kept to place an offset behind the current line.
const RECENT: usize = 4096;

/// Line bookkeeping shared between the guard and the reader that reports faults.
#[derive(Debug, Clone)]
pub struct Tracker {
    consumed: u64,
    line: usize,
    line_start: u64,
    recent: VecDeque<(u64, usize)>,
    run: u64,
    fault: Option<(usize, usize, String)>,
}

impl Default for Tracker {
    fn default() -> Self {
        Tracker {
            consumed: 0,
            line: 1,
            line_start: 0,
            recent: VecDeque::new(),
            run: 0,
            fault: None,
        }
    }
}

impl Tracker {
    /// 1-based line and column (bytes) of byte offset `pos` (at most the bytes consumed; an
    /// older offset than the recent lines kept is placed at the oldest kept line).
    pub fn line_col(&self, pos: u64) -> (usize, usize) {
        if pos >= self.line_start {
            return (self.line, (pos - self.line_start) as usize + 1);
        }
        match self.recent.iter().rev().find(|(start, _)| *start <= pos) {
            Some((start, line)) => (*line, (pos - start) as usize + 1),
            None => self
                .recent
                .front()
                .map_or((1, pos as usize + 1), |(_, l)| (*l, 1)),
        }
    }

    /// Bytes consumed so far.
    pub fn consumed(&self) -> u64 {
        self.consumed
    }

    /// The refusal, if the guard refused the input: line, column and what was wrong.
    pub fn fault(&self) -> Option<&(usize, usize, String)> {
        self.fault.as_ref()
    }
}

/// The guard (see the module docs).
pub struct Guarded<R> {
    inner: R,
    track: Rc<RefCell<Tracker>>,
    delims: &'static [u8],
    max_run: u64,
    what: &'static str,
    started: bool,
    /// Bytes from the start known to hold no NUL (a parser asks for the same buffer many
    /// times; each byte is looked at once).
    checked: u64,
}

impl<R: BufRead> Guarded<R> {
    /// Guards `inner`: runs without a byte of `delims` may be at most `max_run` bytes long
    /// (`what` names such a run in the message, e.g. "line").
    pub fn new(inner: R, delims: &'static [u8], max_run: u64, what: &'static str) -> Self {
        Guarded {
            inner,
            track: Rc::new(RefCell::new(Tracker::default())),
            delims,
            max_run,
            what,
            started: false,
            checked: 0,
        }
    }

    /// The shared line bookkeeping.
    pub fn tracker(&self) -> Rc<RefCell<Tracker>> {
        self.track.clone()
    }
}

fn refuse(msg: &str) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidData, msg.to_string())
}

impl<R: BufRead> BufRead for Guarded<R> {
    fn fill_buf(&mut self) -> io::Result<&[u8]> {
        if let Some((_, _, m)) = &self.track.borrow().fault {
            return Err(refuse(m));
        }
        if !self.started {
            self.started = true;
            let b = self.inner.fill_buf()?;
            if b.starts_with(b"\xef\xbb\xbf") {
                self.inner.consume(3);
            }
        }
        let buf = self.inner.fill_buf()?;
        // Refuse before the parser sees a NUL byte (it would otherwise take the bytes in).
        let consumed = self.track.borrow().consumed;
        let from = (self.checked.saturating_sub(consumed) as usize).min(buf.len());
        let nul = buf[from..].iter().position(|&b| b == 0).map(|i| i + from);
        self.checked = consumed + nul.unwrap_or(buf.len()) as u64;
        if let Some(i) = nul {
            let mut t = self.track.borrow_mut();
            let pos = t.consumed + i as u64;
            // Place it: count the newlines before it in this buffer.
            let mut line = t.line;
            let mut start = t.line_start;
            for (k, &b) in buf[..i].iter().enumerate() {
                if b == b'\n' {
                    line += 1;
                    start = t.consumed + k as u64 + 1;
                }
            }
            let m = "a NUL byte: not a text file".to_string();
            t.fault = Some((line, (pos - start) as usize + 1, m.clone()));
            return Err(refuse(&m));
        }
        Ok(buf)
    }

    fn consume(&mut self, amt: usize) {
        {
            let buf = match self.inner.fill_buf() {
                Ok(b) => b,
                Err(_) => {
                    self.inner.consume(amt);
                    return;
                }
            };
            let mut t = self.track.borrow_mut();
            let n = amt.min(buf.len());
            let chunk = &buf[..n];
            // Line starts (a search per line, not a test per byte).
            let mut k = 0;
            while let Some(i) = chunk[k..].iter().position(|&b| b == b'\n') {
                let off = t.consumed + (k + i) as u64;
                t.line += 1;
                t.line_start = off + 1;
                let entry = (t.line_start, t.line);
                t.recent.push_back(entry);
                if t.recent.len() > RECENT {
                    t.recent.pop_front();
                }
                k += i + 1;
            }
            // Runs between delimiters.
            let mut k = 0;
            loop {
                let next = chunk[k..]
                    .iter()
                    .position(|b| self.delims.contains(b))
                    .map(|i| k + i);
                let len = (next.unwrap_or(n) - k) as u64;
                if t.run + len > self.max_run && t.fault.is_none() {
                    // The first byte past the limit.
                    let off = t.consumed + k as u64 + (self.max_run - t.run);
                    let (line, col) = t.line_col(off);
                    t.fault = Some((
                        line,
                        col,
                        format!(
                            "a {} longer than {} bytes: not a file of this kind",
                            self.what, self.max_run
                        ),
                    ));
                }
                t.run += len;
                match next {
                    Some(i) => {
                        t.run = 0;
                        k = i + 1;
                    }
                    None => break,
                }
            }
            t.consumed += n as u64;
        }
        self.inner.consume(amt);
    }
}

impl<R: BufRead> Read for Guarded<R> {
    fn read(&mut self, out: &mut [u8]) -> io::Result<usize> {
        let n = {
            let buf = self.fill_buf()?;
            let n = buf.len().min(out.len());
            out[..n].copy_from_slice(&buf[..n]);
            n
        };
        self.consume(n);
        Ok(n)
    }
}

/// The longest line the CSV readers take (bytes): a row of a log, of road users or of a
/// parameter table is far shorter; a file without line breaks (`/dev/zero`, a binary) ends
/// there instead of being read whole.
pub const MAX_LINE: u64 = 1 << 20;

/// The largest whole text file [`read_text`] takes by default (bytes): course, parameter and
/// plan files are far smaller.
pub const MAX_TEXT: u64 = 256 << 20;

/// `reader` guarded as a line-based text (lines of at most [`MAX_LINE`] bytes), with its
/// tracker.
pub fn lines<R: std::io::Read>(reader: R) -> (Guarded<io::BufReader<R>>, Rc<RefCell<Tracker>>) {
    let g = Guarded::new(io::BufReader::new(reader), b"\n", MAX_LINE, "line");
    let t = g.tracker();
    (g, t)
}

/// What was wrong with a text file that [`read_text`] refused.
#[derive(Debug)]
pub enum TextError {
    /// It could not be opened or read.
    Io(io::Error),
    /// Its content, at a 1-based line and column (bytes).
    At {
        /// Line.
        line: usize,
        /// Column (bytes).
        column: usize,
        /// What was wrong.
        message: String,
    },
}

impl TextError {
    /// As a [`crate::error::ModelError`] naming `path`.
    pub fn at(self, path: &std::path::Path) -> crate::error::ModelError {
        match self {
            TextError::Io(e) => crate::error::ModelError::io(path, e),
            TextError::At {
                line,
                column,
                message,
            } => crate::error::ModelError::parse(path, line as u64, Some(column as u64), message),
        }
    }
}

/// Reads the whole text file at `path` (a UTF-8 byte-order mark skipped) through the guard,
/// without holding more than `max_bytes` of it: a NUL byte, more than `max_bytes` bytes or
/// text that is not UTF-8 is a [`TextError::At`] at its line.
pub fn read_text(path: &std::path::Path, max_bytes: u64) -> Result<String, TextError> {
    let file = std::fs::File::open(path).map_err(TextError::Io)?;
    read_text_from(file, max_bytes)
}

/// [`read_text`] from any reader.
pub fn read_text_from(reader: impl Read, max_bytes: u64) -> Result<String, TextError> {
    let g = Guarded::new(io::BufReader::new(reader), b"", u64::MAX, "text");
    let track = g.tracker();
    let mut bytes = Vec::new();
    let fault = |e: io::Error| match track.borrow().fault() {
        Some((line, column, m)) => TextError::At {
            line: *line,
            column: *column,
            message: m.clone(),
        },
        None => TextError::Io(e),
    };
    g.take(max_bytes + 1)
        .read_to_end(&mut bytes)
        .map_err(fault)?;
    if bytes.len() as u64 > max_bytes {
        let (line, column) = track.borrow().line_col(max_bytes);
        return Err(TextError::At {
            line,
            column,
            message: format!("longer than {max_bytes} bytes: not a file of this kind"),
        });
    }
    String::from_utf8(bytes).map_err(|e| {
        let at = e.utf8_error().valid_up_to();
        let b = e.as_bytes();
        let line = b[..at].iter().filter(|&&c| c == b'\n').count() + 1;
        let start = b[..at]
            .iter()
            .rposition(|&c| c == b'\n')
            .map_or(0, |i| i + 1);
        TextError::At {
            line,
            column: at - start + 1,
            message: format!("not UTF-8 text (byte {at})"),
        }
    })
}

/// An endless reader of one byte, for tests of the readers' bounds.
#[doc(hidden)]
pub struct Endless(pub u8);

impl Read for Endless {
    fn read(&mut self, out: &mut [u8]) -> io::Result<usize> {
        out.fill(self.0);
        Ok(out.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_lines_and_refuses_nul_and_long_runs() {
        let g = Guarded::new(&b"\xef\xbb\xbfab\ncd\nef"[..], b"\n", 100, "line");
        let t = g.tracker();
        let mut s = String::new();
        let mut g = g;
        g.read_to_string(&mut s).unwrap();
        assert_eq!(s, "ab\ncd\nef");
        assert_eq!(t.borrow().line_col(7), (3, 2));
        assert_eq!(t.borrow().line_col(4), (2, 2));
        let mut g = Guarded::new(&b"ab\nc\0d"[..], b"\n", 100, "line");
        let t = g.tracker();
        let e = g.read_to_end(&mut Vec::new()).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::InvalidData);
        assert_eq!(t.borrow().fault().unwrap().0, 2);
        assert_eq!(t.borrow().fault().unwrap().1, 2);
        let long = vec![b'x'; 1000];
        let mut g = Guarded::new(
            std::io::BufReader::with_capacity(16, &long[..]),
            b"\n",
            100,
            "line",
        );
        let t = g.tracker();
        assert!(g.read_to_end(&mut Vec::new()).is_err());
        assert!(t
            .borrow()
            .fault()
            .unwrap()
            .2
            .contains("line longer than 100 bytes"));
    }

    #[test]
    fn read_text_stops_early_on_endless_input() {
        match read_text_from(Endless(0), 1 << 20) {
            Err(TextError::At {
                line: 1,
                column: 1,
                message,
            }) => assert!(message.contains("NUL")),
            other => panic!("{other:?}"),
        }
        match read_text_from(Endless(b'a'), 1000) {
            Err(TextError::At { message, .. }) => assert!(message.contains("longer than 1000")),
            other => panic!("{other:?}"),
        }
        match read_text_from(&b"ab\n\xffc"[..], 1000) {
            Err(TextError::At {
                line: 2, column: 1, ..
            }) => {}
            other => panic!("{other:?}"),
        }
        assert_eq!(read_text_from(&b"\xef\xbb\xbfok"[..], 10).unwrap(), "ok");
    }
}
