//! Where a [`crate::Dataset`] keeps its dense feature chunks: in memory, or, past a memory
//! budget, in an unnamed temporary file read back through a small per-thread window.
//!
//! A long log's dense distance term is about 3.5 KB per row on the paper's grid (441
//! controls x 8 bytes): 7 GB for a 2 M-row log, more than many machines hold. Past
//! [`memory_budget`] bytes a store moves its chunks to a file in the temporary folder
//! (`TMPDIR`, created already unlinked, so nothing is left behind) and appends there; reads
//! copy the chunks asked for from a window of [`WINDOW_CHUNKS`] chunks that each thread
//! refills from the file with one positioned read. The likelihood visits samples in order,
//! so a pass reads the file once, sequentially, in 256 KB pieces, and its memory is the
//! window per thread. The bytes written are the bytes read back: every number the
//! likelihood sees is the one the in-memory store holds, bit for bit.

use std::cell::RefCell;
use std::fs::File;
use std::ops::Range;
use std::os::unix::fs::FileExt;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::OnceLock;

use crate::dataset::{Chunk, LANES};

/// Chunks a thread reads from a file store at once (256 KB).
pub const WINDOW_CHUNKS: usize = 8192;

/// The default [`memory_budget`] (MB).
pub const DEFAULT_MEMORY_MB: usize = 256;

const CHUNK_BYTES: usize = LANES * std::mem::size_of::<f64>();

/// Bytes of dense chunks a data set keeps in memory before it moves them to a temporary
/// file: `RISKFIELD_FIT_MEMORY_MB` (megabytes, `0` = always a file) if set, else
/// [`DEFAULT_MEMORY_MB`].
pub fn memory_budget() -> usize {
    static BUDGET: OnceLock<usize> = OnceLock::new();
    *BUDGET.get_or_init(|| {
        std::env::var("RISKFIELD_FIT_MEMORY_MB")
            .ok()
            .and_then(|v| v.trim().parse::<usize>().ok())
            .unwrap_or(DEFAULT_MEMORY_MB)
            .saturating_mul(1 << 20)
    })
}

/// A fresh id for a file store's contents (the windows of the threads are keyed by it).
fn next_id() -> u64 {
    static NEXT: AtomicU64 = AtomicU64::new(1);
    NEXT.fetch_add(1, Ordering::Relaxed)
}

/// The dense chunks of a data set.
#[derive(Debug)]
pub(crate) enum Store {
    /// In memory.
    Mem(Vec<Chunk>),
    /// In an unlinked temporary file.
    File(FileStore),
}

/// Chunks `0..len` of `file`; `id` names these contents for the read windows.
#[derive(Debug)]
pub(crate) struct FileStore {
    file: File,
    len: usize,
    id: u64,
}

/// What a thread last read from a file store.
struct Window {
    id: u64,
    start: usize,
    data: Vec<Chunk>,
}

thread_local! {
    static WINDOW: RefCell<Window> = const { RefCell::new(Window { id: 0, start: 0, data: Vec::new() }) };
}

fn io_panic(what: &str, e: std::io::Error) -> ! {
    panic!(
        "the fit's feature file in {} could not be {what}: {e}",
        std::env::temp_dir().display()
    )
}

impl Default for Store {
    fn default() -> Self {
        Store::Mem(Vec::new())
    }
}

impl Clone for Store {
    fn clone(&self) -> Self {
        match self {
            Store::Mem(v) => Store::Mem(v.clone()),
            Store::File(f) => {
                let mut out = Store::File(FileStore {
                    file: tempfile::tempfile().unwrap_or_else(|e| io_panic("created", e)),
                    len: 0,
                    id: next_id(),
                });
                let mut buf = Vec::new();
                for lo in (0..f.len).step_by(WINDOW_CHUNKS) {
                    let hi = (lo + WINDOW_CHUNKS).min(f.len);
                    buf.resize(hi - lo, [0.0; LANES]);
                    self.read(lo..hi, &mut buf);
                    out.extend(&buf, 0)
                        .unwrap_or_else(|e| io_panic("written", e));
                }
                out
            }
        }
    }
}

impl Store {
    /// Number of chunks.
    pub fn len(&self) -> usize {
        match self {
            Store::Mem(v) => v.len(),
            Store::File(f) => f.len,
        }
    }

    /// Whether the chunks are in a file.
    pub fn in_file(&self) -> bool {
        matches!(self, Store::File(_))
    }

    /// Reserves room for `more` chunks in memory (nothing for a file, or when they would
    /// pass `budget`).
    pub fn reserve(&mut self, more: usize, budget: usize) {
        if let Store::Mem(v) = self {
            if (v.len() + more).saturating_mul(CHUNK_BYTES) <= budget {
                v.reserve(more);
            }
        }
    }

    /// Appends `chunks`, moving everything to a file first when the store would pass
    /// `budget` bytes in memory.
    pub fn extend(&mut self, chunks: &[Chunk], budget: usize) -> std::io::Result<()> {
        if let Store::Mem(v) = self {
            if (v.len() + chunks.len()).saturating_mul(CHUNK_BYTES) <= budget {
                v.extend_from_slice(chunks);
                return Ok(());
            }
            let file = tempfile::tempfile()?;
            file.write_all_at(bytemuck::cast_slice(v), 0)?;
            *self = Store::File(FileStore {
                file,
                len: v.len(),
                id: next_id(),
            });
        }
        let Store::File(f) = self else {
            unreachable!("moved to a file above")
        };
        f.file
            .write_all_at(bytemuck::cast_slice(chunks), (f.len * CHUNK_BYTES) as u64)?;
        f.len += chunks.len();
        Ok(())
    }

    /// Keeps the first `len` chunks.
    pub fn truncate(&mut self, len: usize) {
        match self {
            Store::Mem(v) => v.truncate(len),
            Store::File(f) => {
                if len < f.len {
                    // Later appends overwrite what the windows may hold: new contents.
                    f.len = len;
                    f.id = next_id();
                }
            }
        }
    }

    /// The chunks `range`, borrowed when they are in memory.
    pub fn borrow(&self, range: Range<usize>) -> Option<&[Chunk]> {
        match self {
            Store::Mem(v) => Some(&v[range]),
            Store::File(_) => None,
        }
    }

    /// Copies the chunks `range` into `dst` (of the same length).
    pub fn read(&self, range: Range<usize>, dst: &mut [Chunk]) {
        match self {
            Store::Mem(v) => dst.copy_from_slice(&v[range]),
            Store::File(f) => {
                assert!(
                    range.end <= f.len,
                    "chunks {range:?} beyond the {} stored",
                    f.len
                );
                WINDOW.with(|w| {
                    let mut w = w.borrow_mut();
                    if !(w.id == f.id
                        && range.start >= w.start
                        && range.end <= w.start + w.data.len())
                    {
                        let end = (range.start + WINDOW_CHUNKS.max(range.len())).min(f.len);
                        w.data.resize(end - range.start, [0.0; LANES]);
                        f.file
                            .read_exact_at(
                                bytemuck::cast_slice_mut(&mut w.data),
                                (range.start * CHUNK_BYTES) as u64,
                            )
                            .unwrap_or_else(|e| io_panic("read", e));
                        w.id = f.id;
                        w.start = range.start;
                    }
                    dst.copy_from_slice(&w.data[range.start - w.start..range.end - w.start]);
                });
            }
        }
    }

    /// Bytes of chunks held in memory.
    pub fn memory_bytes(&self) -> usize {
        match self {
            Store::Mem(v) => v.len() * CHUNK_BYTES,
            Store::File(_) => 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chunks(n: usize, from: usize) -> Vec<Chunk> {
        (from..from + n)
            .map(|i| {
                [
                    i as f64,
                    -(i as f64),
                    0.5 * i as f64,
                    f64::from_bits(i as u64),
                ]
            })
            .collect()
    }

    #[test]
    fn a_file_store_reads_back_what_memory_holds() {
        let (mut mem, mut file) = (Store::default(), Store::default());
        let mut all = Vec::new();
        for (n, from) in [(3, 0), (WINDOW_CHUNKS + 5, 3), (17, WINDOW_CHUNKS + 8)] {
            let c = chunks(n, from);
            mem.extend(&c, usize::MAX).unwrap();
            file.extend(&c, 64).unwrap();
            all.extend(c);
        }
        assert!(!mem.in_file() && file.in_file());
        assert_eq!((mem.len(), file.len()), (all.len(), all.len()));
        let cmp = |s: &Store, all: &[Chunk], r: Range<usize>| {
            let mut d = vec![[0.0; LANES]; r.len()];
            s.read(r.clone(), &mut d);
            let bits = |c: &[Chunk]| c.iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&d), bits(&all[r]));
        };
        for r in [
            0..1,
            2..9,
            5..WINDOW_CHUNKS + 20,
            WINDOW_CHUNKS - 1..WINDOW_CHUNKS + 1,
            all.len() - 4..all.len(),
            0..all.len(),
        ] {
            cmp(&mem, &all, r.clone());
            cmp(&file, &all, r);
        }
        // A clone is its own file; a truncated store overwritten reads the new chunks.
        let copy = file.clone();
        cmp(&copy, &all, 0..all.len());
        file.truncate(10);
        let c = chunks(4, 1000);
        file.extend(&c, 64).unwrap();
        all.truncate(10);
        all.extend(c);
        cmp(&file, &all, 0..all.len());
        let mut d = vec![[0.0; LANES]; 4];
        copy.read(10..14, &mut d);
        assert_eq!(d, chunks(4, 10));
    }
}
