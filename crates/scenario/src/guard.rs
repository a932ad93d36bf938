//! A streaming input guard for the CommonRoad and NGSIM readers.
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
pub(crate) struct Tracker {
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
pub(crate) struct Guarded<R> {
    inner: R,
    track: Rc<RefCell<Tracker>>,
    delims: &'static [u8],
    max_run: u64,
    what: &'static str,
    started: bool,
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
        if let Some(i) = buf.iter().position(|&b| b == 0) {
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
            for (k, &b) in buf[..n].iter().enumerate() {
                let off = t.consumed + k as u64;
                if b == b'\n' {
                    t.line += 1;
                    t.line_start = off + 1;
                    let entry = (t.line_start, t.line);
                    t.recent.push_back(entry);
                    if t.recent.len() > RECENT {
                        t.recent.pop_front();
                    }
                }
                if self.delims.contains(&b) {
                    t.run = 0;
                } else {
                    t.run += 1;
                    if t.run > self.max_run && t.fault.is_none() {
                        let (line, col) = (t.line, (off - t.line_start) as usize + 1);
                        t.fault = Some((
                            line,
                            col,
                            format!(
                                "a {} longer than {} bytes: not a file of this kind",
                                self.what, self.max_run
                            ),
                        ));
                    }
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
}
