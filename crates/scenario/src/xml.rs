//! A small streaming element reader over quick-xml that reports faults by file and line.
//!
//! Every SUMO file this crate reads is a tree of elements whose data sits in attributes,
//! so the reader yields elements (name, attributes, depth, byte position) and closings,
//! and turns every quick-xml fault and every unterminated file into a
//! [`ScenarioError`] that names the file and the 1-based line.

use std::fs::File;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use quick_xml::events::{BytesStart, Event};
use quick_xml::Reader;

use crate::error::{Result, ScenarioError};
use crate::guard::{Guarded, Tracker};
use std::cell::RefCell;
use std::rc::Rc;

/// The longest text and tag together (bytes) a SUMO file may hold between two `>`: SUMO's
/// largest elements (a long lane shape) are far shorter.
pub const MAX_TOKEN: u64 = 16 << 20;

/// One opened element.
#[derive(Debug, Clone)]
pub(crate) struct Element {
    /// Tag name.
    pub name: String,
    /// Attributes in document order, values unescaped.
    pub attrs: Vec<(String, String)>,
    /// Nesting depth: 0 for the root element.
    pub depth: usize,
    /// Byte offset of the `<` that opens the element.
    pub pos: u64,
    path: Arc<Path>,
}

/// What the reader yields.
#[derive(Debug)]
pub(crate) enum Item {
    /// An element opened (an empty element yields `Open` then `Close`).
    Open(Element),
    /// The element at this depth closed.
    Close {
        /// Depth of the closed element.
        depth: usize,
    },
}

/// Streaming element reader.
pub(crate) struct ElementReader {
    reader: Reader<Guarded<BufReader<File>>>,
    track: Rc<RefCell<Tracker>>,
    path: Arc<Path>,
    buf: Vec<u8>,
    /// Open elements: name and byte position.
    stack: Vec<(String, u64)>,
    /// A close owed for an empty element just returned.
    pending_close: bool,
    seen_root: bool,
}

impl ElementReader {
    /// Opens `path` for reading.
    pub fn open(path: &Path) -> Result<Self> {
        let file = File::open(path).map_err(|e| ScenarioError::io(path, e))?;
        // Whitespace stays as text events, so the position before an element's event
        // is its `<`, which the line numbers in error messages rely on.
        // Streamed through the guard: a NUL byte (`/dev/zero`) or a text and tag longer than
        // MAX_TOKEN bytes ends the read at once instead of filling memory.
        let guarded = Guarded::new(BufReader::new(file), b">", MAX_TOKEN, "text or tag");
        let track = guarded.tracker();
        let reader = Reader::from_reader(guarded);
        Ok(Self {
            reader,
            track,
            path: Arc::from(path),
            buf: Vec::new(),
            stack: Vec::new(),
            pending_close: false,
            seen_root: false,
        })
    }

    /// The next element opening or closing; `None` at a proper end of file.
    pub fn next_item(&mut self) -> Result<Option<Item>> {
        if self.pending_close {
            self.pending_close = false;
            let (_, _) = self.stack.pop().expect("empty element was pushed");
            return Ok(Some(Item::Close {
                depth: self.stack.len(),
            }));
        }
        loop {
            self.buf.clear();
            let pos = self.reader.buffer_position();
            let event = match self.reader.read_event_into(&mut self.buf) {
                Ok(ev) => ev,
                Err(e) => {
                    let fault = self.track.borrow().fault().cloned();
                    if let Some((line, column, m)) = fault {
                        return Err(ScenarioError::At {
                            path: self.path.to_path_buf(),
                            line,
                            column,
                            message: m,
                        });
                    }
                    let at = self.reader.error_position();
                    return Err(self.xml_error(at, e.to_string()));
                }
            };
            match event {
                Event::Start(ref start) | Event::Empty(ref start) => {
                    let el = element(
                        &self.path,
                        &mut self.seen_root,
                        self.stack.len(),
                        start,
                        pos,
                    )?;
                    self.stack.push((el.name.clone(), pos));
                    // An empty element closes at once, on the next call.
                    self.pending_close = matches!(event, Event::Empty(_));
                    return Ok(Some(Item::Open(el)));
                }
                Event::End(_) => {
                    // quick-xml checks that end names match their start names.
                    self.stack.pop();
                    return Ok(Some(Item::Close {
                        depth: self.stack.len(),
                    }));
                }
                // Attribute-only formats: stray text outside the root is not XML.
                Event::Text(t)
                    if self.stack.is_empty() && !t.iter().all(u8::is_ascii_whitespace) =>
                {
                    return Err(self.xml_error(pos, "text outside the root element".into()));
                }
                Event::Eof => {
                    if let Some((name, open_pos)) = self.stack.last() {
                        let open_line = line_of(&self.path, *open_pos);
                        let message = format!(
                            "file ends inside <{name}> opened at line {open_line} (truncated?)"
                        );
                        let end = self.reader.buffer_position();
                        return Err(self.xml_error(end, message));
                    }
                    if !self.seen_root {
                        return Err(ScenarioError::File {
                            path: self.path.to_path_buf(),
                            message: "no XML element found (empty file?)".into(),
                        });
                    }
                    return Ok(None);
                }
                _ => {}
            }
        }
    }

    fn xml_error(&self, pos: u64, message: String) -> ScenarioError {
        xml_error(&self.path, pos, message)
    }
}

fn xml_error(path: &Path, pos: u64, message: String) -> ScenarioError {
    ScenarioError::Xml {
        path: path.to_path_buf(),
        line: line_of(path, pos),
        message,
    }
}

/// Builds an [`Element`] from a start tag at `depth`.
fn element(
    path: &Arc<Path>,
    seen_root: &mut bool,
    depth: usize,
    start: &BytesStart<'_>,
    pos: u64,
) -> Result<Element> {
    if depth == 0 {
        if *seen_root {
            return Err(xml_error(path, pos, "a second root element".into()));
        }
        *seen_root = true;
    }
    let name = String::from_utf8_lossy(start.name().as_ref()).into_owned();
    let mut attrs = Vec::new();
    for attr in start.attributes() {
        let attr = attr.map_err(|e| xml_error(path, pos, format!("in <{name}>: {e}")))?;
        let key = String::from_utf8_lossy(attr.key.as_ref()).into_owned();
        let value = attr
            .unescape_value()
            .map_err(|e| xml_error(path, pos, format!("in <{name} {key}=...>: {e}")))?
            .into_owned();
        attrs.push((key, value));
    }
    Ok(Element {
        name,
        attrs,
        depth,
        pos,
        path: path.clone(),
    })
}

impl Element {
    /// The value of attribute `key`, if present.
    pub fn get(&self, key: &str) -> Option<&str> {
        self.attrs
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }

    /// The value of a required attribute.
    pub fn require(&self, key: &str) -> Result<&str> {
        self.get(key)
            .ok_or_else(|| self.error(format!("<{}> lacks the attribute `{key}`", self.name)))
    }

    /// A required attribute parsed as a finite number.
    pub fn require_f64(&self, key: &str) -> Result<f64> {
        let v = self.require(key)?;
        self.parse_f64(key, v)
    }

    /// An optional attribute parsed as a finite number.
    pub fn get_f64(&self, key: &str) -> Result<Option<f64>> {
        self.get(key).map(|v| self.parse_f64(key, v)).transpose()
    }

    /// A required attribute parsed as a non-negative integer.
    pub fn require_usize(&self, key: &str) -> Result<usize> {
        let v = self.require(key)?;
        v.trim().parse::<usize>().map_err(|_| {
            self.error(format!(
                "<{}> attribute `{key}` = {v:?} is not a non-negative integer",
                self.name
            ))
        })
    }

    fn parse_f64(&self, key: &str, v: &str) -> Result<f64> {
        match v.trim().parse::<f64>() {
            Ok(x) if x.is_finite() => Ok(x),
            _ => Err(self.error(format!(
                "<{}> attribute `{key}` = {v:?} is not a finite number",
                self.name
            ))),
        }
    }

    /// A SUMO shape attribute (`"x,y x,y ..."`, an optional third coordinate ignored).
    pub fn require_shape(&self, key: &str) -> Result<Vec<[f64; 2]>> {
        let v = self.require(key)?;
        let mut points = Vec::new();
        for pair in v.split_whitespace() {
            let mut it = pair.split(',');
            let x = it.next().and_then(|s| s.parse::<f64>().ok());
            let y = it.next().and_then(|s| s.parse::<f64>().ok());
            match (x, y) {
                (Some(x), Some(y)) if x.is_finite() && y.is_finite() => points.push([x, y]),
                _ => {
                    return Err(self.error(format!(
                        "<{}> attribute `{key}` holds {pair:?}, not a point \"x,y\"",
                        self.name
                    )))
                }
            }
        }
        if points.is_empty() {
            return Err(self.error(format!("<{}> attribute `{key}` is empty", self.name)));
        }
        Ok(points)
    }

    /// A content error located at this element.
    pub fn error(&self, message: String) -> ScenarioError {
        ScenarioError::Content {
            path: self.path.to_path_buf(),
            line: self.line(),
            message,
        }
    }

    /// 1-based line of the element (re-reads the file up to the element, so only call
    /// this when reporting).
    pub fn line(&self) -> usize {
        line_of(&self.path, self.pos)
    }
}

/// 1-based line number of byte offset `pos` in the file (1 if the file cannot be read).
pub(crate) fn line_of(path: &Path, pos: u64) -> usize {
    let Ok(file) = File::open(path) else {
        return 1;
    };
    let mut reader = BufReader::new(file).take(pos);
    let mut line = 1;
    loop {
        let chunk = match reader.fill_buf() {
            Ok(c) if !c.is_empty() => c,
            _ => break,
        };
        line += chunk.iter().filter(|&&b| b == b'\n').count();
        let n = chunk.len();
        reader.consume(n);
    }
    line
}

/// Paths inside a config file are relative to the config file's folder.
pub(crate) fn resolve(base: &Path, value: &str) -> PathBuf {
    let p = Path::new(value);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        base.parent().unwrap_or(Path::new(".")).join(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn write(content: &str) -> tempfile::NamedTempFile {
        let mut f = tempfile::NamedTempFile::new().unwrap();
        f.write_all(content.as_bytes()).unwrap();
        f
    }

    fn drain(path: &Path) -> Result<usize> {
        let mut r = ElementReader::open(path)?;
        let mut n = 0;
        while let Some(item) = r.next_item()? {
            if let Item::Open(_) = item {
                n += 1;
            }
        }
        Ok(n)
    }

    #[test]
    fn nul_bytes_and_endless_tags_end_the_read_early() {
        let mut f = tempfile::NamedTempFile::new().unwrap();
        f.write_all(b"<net>\n<edge id=\"a\"/>\n").unwrap();
        f.write_all(&[0u8; 1 << 16]).unwrap();
        let m = drain(f.path()).unwrap_err().to_string();
        assert!(m.contains(":3:1: a NUL byte: not a text file"), "{m}");
        // A tag that never ends: refused after MAX_TOKEN bytes, not read whole.
        let mut f = tempfile::NamedTempFile::new().unwrap();
        f.write_all(b"<net>\n<edge id=\"").unwrap();
        f.write_all(&vec![b'<'; (MAX_TOKEN + 10) as usize]).unwrap();
        let m = drain(f.path()).unwrap_err().to_string();
        assert!(m.contains("longer than 16777216 bytes"), "{m}");
    }

    #[test]
    fn reads_nested_and_empty_elements() {
        let f = write("<?xml version=\"1.0\"?>\n<a>\n  <b x=\"1\"/>\n  <c><d/></c>\n</a>\n");
        assert_eq!(drain(f.path()).unwrap(), 4);
    }

    #[test]
    fn truncated_file_names_the_open_element() {
        let f = write("<a>\n  <b x=\"1\"/>\n  <c>\n");
        let e = drain(f.path()).unwrap_err().to_string();
        assert!(e.contains(":4:") || e.contains(":3:"), "{e}");
        assert!(e.contains("<c> opened at line 3"), "{e}");
    }

    #[test]
    fn mismatched_end_tag_names_its_line() {
        let f = write("<a>\n<b>\n</c>\n</a>\n");
        let e = drain(f.path()).unwrap_err().to_string();
        assert!(e.contains(":3: malformed XML"), "{e}");
    }

    #[test]
    fn broken_attribute_names_its_line() {
        let f = write("<a>\n\n<b x=\"1 y=\"2\"/>\n</a>\n");
        let e = drain(f.path()).unwrap_err().to_string();
        assert!(e.contains(":3:"), "{e}");
    }

    #[test]
    fn bad_number_names_element_and_line() {
        let f = write("<a>\n<b x=\"one\"/>\n</a>\n");
        let mut r = ElementReader::open(f.path()).unwrap();
        r.next_item().unwrap();
        let Some(Item::Open(b)) = r.next_item().unwrap() else {
            panic!("expected <b>")
        };
        let e = b.require_f64("x").unwrap_err().to_string();
        assert!(
            e.ends_with(":2: <b> attribute `x` = \"one\" is not a finite number"),
            "{e}"
        );
    }
}
