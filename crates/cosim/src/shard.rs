//! Shards of a batch plan, and the merge of their results.
//!
//! A plan is the list of [`Job`]s of a batch, one SUMO run each, fixed by the batch's
//! settings alone (never by how many workers run it). [`Shard`] `K/N` takes the `K`-th of `N`
//! consecutive, near-equal blocks of those runs ([`Shard::runs`]), so every machine that
//! holds the plan agrees on the split without asking anyone.
//!
//! A shard runs like any batch ([`crate::batch::run_batch`] over its jobs, resumable, in its
//! own output folder) and leaves beside its results a [`ShardManifest`] (`shard.json`):
//! which shard of how many, and the fingerprint of the whole plan ([`plan_fingerprint`]).
//! [`merge`] reads the shard folders, refuses shards of different plans, a shard given twice,
//! missing shards and unfinished shards, and returns every driver's result in plan order:
//! the list an unsharded batch of the same plan collects, so that
//! [`crate::batch::write_summary`] writes the same bytes from it.

use crate::batch::{relative_plan, write_atomic, DriverResult, Job};
use crate::{io_err, CosimError};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::str::FromStr;

/// Shard `index` of `count` (1-based: `1/4` .. `4/4`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// Which shard, from 1.
    pub index: usize,
    /// How many shards.
    pub count: usize,
}

impl Shard {
    /// The whole plan as one shard.
    pub const WHOLE: Shard = Shard { index: 1, count: 1 };

    /// Shard `index` of `count`; `index` must be in `1..=count`.
    pub fn new(index: usize, count: usize) -> Result<Self, String> {
        if count == 0 || index == 0 || index > count {
            return Err(format!(
                "shard {index}/{count}: K/N needs 1 <= K <= N (shards are numbered from 1)"
            ));
        }
        Ok(Self { index, count })
    }

    /// The runs of a plan of `runs` runs that belong to this shard: the `index`-th of `count`
    /// consecutive blocks whose sizes differ by at most one.
    pub fn runs(&self, runs: usize) -> Range<usize> {
        let at = |k: usize| k * runs / self.count;
        at(self.index - 1)..at(self.index)
    }

    /// This shard's jobs of `plan`. A plan with fewer runs than shards is refused: some
    /// shards would hold nothing.
    pub fn select<'a>(&self, plan: &'a [Job]) -> Result<&'a [Job], CosimError> {
        if plan.len() < self.count {
            return Err(CosimError::Invalid(format!(
                "--shard {self}: the plan has {} SUMO run(s), fewer than {} shards; use at most {} shards (or fewer --egos-per-run)",
                plan.len(),
                self.count,
                plan.len()
            )));
        }
        Ok(&plan[self.runs(plan.len())])
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (k, n) = s
            .split_once('/')
            .ok_or_else(|| format!("{s:?}: expected K/N, e.g. 2/4"))?;
        let num = |x: &str| {
            x.trim()
                .parse::<usize>()
                .map_err(|_| format!("{s:?}: expected K/N with whole numbers, e.g. 2/4"))
        };
        Self::new(num(k)?, num(n)?)
    }
}

/// What `shard.json` says about a shard folder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShardManifest {
    /// Which shard of how many.
    pub shard: Shard,
    /// [`plan_fingerprint`] of the whole plan.
    pub plan: String,
    /// The shard's runs in the plan: `[first, end)`.
    pub runs: [usize; 2],
    /// Runs of the whole plan.
    pub plan_runs: usize,
    /// Drivers of the whole plan.
    pub plan_drivers: usize,
}

impl ShardManifest {
    /// The manifest of `shard` of `plan`, whose course files lie in `base` (the folder the
    /// plan's relative paths are relative to).
    pub fn new(shard: Shard, plan: &[Job], base: &Path) -> Result<Self, CosimError> {
        let r = shard.runs(plan.len());
        Ok(Self {
            shard,
            plan: plan_fingerprint(plan, base)?,
            runs: [r.start, r.end],
            plan_runs: plan.len(),
            plan_drivers: plan.iter().map(|j| j.drivers.len()).sum(),
        })
    }

    /// Writes `dir/shard.json`, unless it holds this already.
    pub fn write(&self, dir: &Path) -> Result<(), CosimError> {
        let bytes = serde_json::to_vec_pretty(self).expect("manifest serialises");
        let path = dir.join(SHARD_FILE);
        if std::fs::read(&path).ok().as_deref() != Some(&bytes[..]) {
            write_atomic(&path, &bytes)?;
        }
        Ok(())
    }

    /// Reads `dir/shard.json`.
    pub fn read(dir: &Path) -> Result<Self, CosimError> {
        let path = dir.join(SHARD_FILE);
        let text = riskfield_model::guard::read_text(&path, riskfield_model::guard::MAX_TEXT)
            .map_err(|e| match e {
                riskfield_model::guard::TextError::Io(e)
                    if e.kind() == std::io::ErrorKind::NotFound =>
                {
                    CosimError::Invalid(format!(
                        "{}: no {SHARD_FILE}: not an output folder of `riskfield population`",
                        dir.display()
                    ))
                }
                e => crate::text_err(&path, e),
            })?;
        serde_json::from_str(&text).map_err(|e| CosimError::Parse {
            path,
            line: e.line(),
            message: format!("not a shard manifest: {e}"),
        })
    }
}

/// The manifest's file name in a shard folder.
pub const SHARD_FILE: &str = "shard.json";

/// A fingerprint of a plan: 128-bit FNV-1a over `plan.json` as an unsharded batch stores it
/// (course files named relative to `base`) and the bytes of every course file it names. It
/// tells plans apart by accident (another seed, driver count, scenario, course), not by
/// design: it is no cryptographic hash.
pub fn plan_fingerprint(plan: &[Job], base: &Path) -> Result<String, CosimError> {
    let stored = relative_plan(base, plan);
    let mut h = Fnv128::new();
    h.write(&serde_json::to_vec_pretty(&stored).expect("plan serialises"));
    let mut seen: Vec<&PathBuf> = Vec::new();
    for j in &stored {
        for p in std::iter::once(&j.course).chain(&j.lanes).chain(&j.road) {
            if seen.contains(&p) {
                continue;
            }
            seen.push(p);
            let path = base.join(p);
            let bytes = std::fs::read(&path).map_err(|e| io_err(&path, e))?;
            h.write(p.to_string_lossy().as_bytes());
            h.write(&(bytes.len() as u64).to_le_bytes());
            h.write(&bytes);
        }
    }
    Ok(format!("{:032x}", h.0))
}

struct Fnv128(u128);

impl Fnv128 {
    fn new() -> Self {
        Self(0x6c62272e07bb014262b821756295c58d)
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= b as u128;
            self.0 = self.0.wrapping_mul(0x0000000001000000000000000000013b);
        }
    }
}

/// Reads `dir/plan.json` (a batch's jobs, course files relative to `dir`) with the course
/// files resolved against `dir`.
pub fn read_plan(path: &Path) -> Result<Vec<Job>, CosimError> {
    let plan = parse_plan_from(
        std::fs::File::open(path).map_err(|e| io_err(path, e))?,
        path,
    )?;
    let base = path.parent().unwrap_or(Path::new("."));
    let abs = |p: &PathBuf| {
        if p.is_absolute() {
            p.clone()
        } else {
            base.join(p)
        }
    };
    Ok(plan
        .into_iter()
        .map(|j| Job {
            course: abs(&j.course),
            lanes: j.lanes.iter().map(abs).collect(),
            road: j.road.as_ref().map(abs),
            ..j
        })
        .collect())
}

/// [`parse_plan`] streamed from `input` through the input guard: a plan is parsed as it is
/// read (it can hold millions of drivers, so its size is not capped), but a NUL byte ends it
/// at once and no line may exceed [`riskfield_model::guard::MAX_LINE`] bytes (a plan is
/// written one value a line), so neither `/dev/zero` nor a file without line breaks is read
/// whole; either is one error naming the file and the line.
pub fn parse_plan_from(input: impl std::io::Read, path: &Path) -> Result<Vec<Job>, CosimError> {
    let (g, track) = riskfield_model::guard::lines(input);
    let plan: Vec<Job> = serde_json::from_reader(g).map_err(|e| match track.borrow().fault() {
        Some((line, column, m)) => CosimError::Parse {
            path: path.to_owned(),
            line: *line,
            message: format!("{m} (column {column})"),
        },
        None => CosimError::Parse {
            path: path.to_owned(),
            line: e.line(),
            message: format!("not a batch plan: {e}"),
        },
    })?;
    crate::batch::check_plan(&plan, path)?;
    Ok(plan)
}

/// The jobs of a `plan.json`'s bytes (named `path` in errors), ids checked
/// ([`crate::batch::check_plan`]); course paths as stored. The same reader as
/// [`parse_plan_from`], which [`read_plan`] streams the file through.
pub fn parse_plan(bytes: &[u8], path: &Path) -> Result<Vec<Job>, CosimError> {
    parse_plan_from(bytes, path)
}

/// Result of [`merge`].
#[derive(Debug)]
pub struct Merged {
    /// The whole plan, its course files in the first shard's folder.
    pub plan: Vec<Job>,
    /// Every driver's result, in plan order.
    pub results: Vec<DriverResult>,
    /// The shards' manifest (of the first shard).
    pub manifest: ShardManifest,
}

/// Merges the results of shard folders (in any order): they must be the shards `1..=N` of
/// one plan, each exactly once, each finished (a result for every driver, none left to
/// retry). Errors name the folder and what is wrong with it.
pub fn merge(dirs: &[PathBuf]) -> Result<Merged, CosimError> {
    if dirs.is_empty() {
        return Err(CosimError::Invalid(
            "population merge: no shard folders given".into(),
        ));
    }
    let manifests = dirs
        .iter()
        .map(|d| ShardManifest::read(d))
        .collect::<Result<Vec<_>, _>>()?;
    let first = &manifests[0];
    let count = first.shard.count;
    let mut by_index: Vec<Option<usize>> = vec![None; count];
    for (i, m) in manifests.iter().enumerate() {
        if m.plan != first.plan || m.shard.count != count {
            return Err(CosimError::Invalid(format!(
                "{} is shard {} of plan {} but {} is shard {} of plan {}: the shards come from different plans",
                dirs[i].display(),
                m.shard,
                m.plan,
                dirs[0].display(),
                first.shard,
                first.plan
            )));
        }
        let slot = &mut by_index[m.shard.index - 1];
        if let Some(j) = *slot {
            return Err(CosimError::Invalid(format!(
                "shard {} is given twice: {} and {}",
                m.shard,
                dirs[j].display(),
                dirs[i].display()
            )));
        }
        *slot = Some(i);
    }
    let missing: Vec<String> = (0..count)
        .filter(|&k| by_index[k].is_none())
        .map(|k| format!("{}/{count}", k + 1))
        .collect();
    if !missing.is_empty() {
        let shown = if missing.len() > 10 {
            format!(
                "{} ... ({} shards)",
                missing[..10].join(", "),
                missing.len()
            )
        } else {
            missing.join(", ")
        };
        return Err(CosimError::Invalid(format!(
            "shard(s) {shown} missing: {} of {count} shards given",
            count - missing.len()
        )));
    }
    let mut plan = Vec::with_capacity(first.plan_runs);
    let mut results = Vec::with_capacity(first.plan_drivers);
    for (k, slot) in by_index.iter().enumerate() {
        let (dir, m) = (
            &dirs[slot.expect("every shard present")],
            &manifests[slot.expect("every shard present")],
        );
        let jobs = read_plan(&dir.join("plan.json"))?;
        let want = Shard {
            index: k + 1,
            count,
        }
        .runs(first.plan_runs);
        if m.runs != [want.start, want.end] || jobs.len() != want.len() {
            return Err(CosimError::Invalid(format!(
                "{}: shard {} holds {} runs, but shard {} of a plan of {} runs has runs {}..{}",
                dir.display(),
                m.shard,
                jobs.len(),
                m.shard,
                first.plan_runs,
                want.start,
                want.end
            )));
        }
        for j in &jobs {
            for d in &j.drivers {
                let path = dir.join("drivers").join(format!("{}.json", d.id));
                let unfinished = |why: &str| {
                    CosimError::Invalid(format!("{}: shard {} is not finished: driver {} {why}; run the shard again to finish it", dir.display(), m.shard, d.id))
                };
                let text = match riskfield_model::guard::read_text(&path, crate::MAX_RESULT) {
                    Ok(t) => t,
                    Err(riskfield_model::guard::TextError::Io(e))
                        if e.kind() == std::io::ErrorKind::NotFound =>
                    {
                        return Err(unfinished("has no result"))
                    }
                    Err(e) => return Err(crate::text_err(&path, e)),
                };
                let r: DriverResult = crate::batch::parse_result(&text, &path)?;
                if r.retryable() {
                    return Err(unfinished(
                        "was stopped by a kill from outside (its result says retry)",
                    ));
                }
                if !crate::batch::is_result_of(&r, j, d) {
                    return Err(CosimError::Invalid(format!(
                        "{}: not the result of driver {} of this plan (it names driver {:?} of run {:?}); remove it and run the shard again",
                        path.display(),
                        d.id,
                        crate::cap(&r.id),
                        crate::cap(&r.run)
                    )));
                }
                results.push(r);
            }
        }
        // The course files of the first shard stand for all (their bytes are in the
        // fingerprint every shard checked).
        let base = &dirs[by_index[0].expect("shard 1 present")];
        plan.extend(jobs.into_iter().map(|j| {
            let rebase = |p: &PathBuf| {
                p.strip_prefix(dir)
                    .map(|r| base.join(r))
                    .unwrap_or_else(|_| p.clone())
            };
            Job {
                course: rebase(&j.course),
                lanes: j.lanes.iter().map(rebase).collect(),
                road: j.road.as_ref().map(rebase),
                ..j
            }
        }));
    }
    // The shards' plans put together must be the plan their manifests name.
    let base = &dirs[by_index[0].expect("shard 1 present")];
    let got = plan_fingerprint(&plan, base)?;
    if got != first.plan {
        return Err(CosimError::Invalid(format!(
            "the plans of the shard folders put together have fingerprint {got}, not the {} their shard.json files name: a plan.json was changed",
            first.plan
        )));
    }
    Ok(Merged {
        plan,
        results,
        manifest: first.clone(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_cover_every_run_once_in_order() {
        for runs in [1usize, 2, 3, 7, 40, 101] {
            for count in 1..=runs.min(12) {
                let mut next = 0;
                for index in 1..=count {
                    let r = Shard::new(index, count).unwrap().runs(runs);
                    assert_eq!(r.start, next, "{runs} runs, shard {index}/{count}");
                    assert!(
                        !r.is_empty() && r.len() <= runs.div_ceil(count) && r.len() >= runs / count
                    );
                    next = r.end;
                }
                assert_eq!(next, runs);
            }
        }
    }

    #[test]
    fn shard_syntax_is_checked() {
        assert_eq!("2/4".parse::<Shard>(), Ok(Shard { index: 2, count: 4 }));
        assert_eq!(
            Shard {
                index: 3,
                count: 10
            }
            .to_string(),
            "3/10"
        );
        for bad in ["0/4", "5/4", "1/0", "2", "a/4", "-1/4", "1/4/5"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
    }
}
