//! A sharded evaluation: its trials split into N shards that run apart (a SLURM job array, one
//! task per shard), each writing one shard file, merged into the very reports an unsharded run
//! writes, byte for byte.
//!
//! **Jobs.** An evaluation's trials are its jobs, numbered k = (w·Q + q)·P + p in (world,
//! query, policy) order, the order of its reports. Shard i of N runs the contiguous block
//! ⌊iJ/N⌋ ≤ k < ⌊(i+1)J/N⌋ of the J jobs: contiguous, so that a shard generates only the one or
//! two worlds its block touches (at the paper's scale a world is seconds to generate and
//! hundreds of megabytes), and every block carries the policies in the same proportion.
//!
//! **Shard file** `shard-I-of-N.jsonl`: a header line (the format, the evaluation's identity
//! and fingerprint, the shard's jobs), one line per trial (its job, its record, and for world
//! 0's query 0, the trial `paths.png` draws, the path driven) in the order the trials finished,
//! and an end line with the trial count. While the shard runs the file is
//! `shard-I-of-N.jsonl.partial`, written through after every trial and renamed when complete,
//! so a file of the final name is a finished shard.
//!
//! **Restart.** A finished shard of the same evaluation is not rerun; an unfinished one keeps
//! its trials and runs the others (a line cut short by a kill is dropped).
//!
//! **Identity.** The configuration, the policies in order and the model's SHA-256: its
//! fingerprint is the SHA-256 of their JSON with `threads` set to 0, since the thread count
//! changes no result (each shard runs on the CPUs its task got). Merging refuses shards of
//! another fingerprint, a shard count that differs, and missing or duplicate shards.

use std::collections::BTreeMap;
use std::fmt;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::Mutex;

use fitam_core::CellIndex;
use serde::{Deserialize, Serialize};
use sha2::Digest;

use super::{
    BASELINE, EvalConfig, EvalError, Job, PathFigure, PlotError, Policy, Query, TrialRecord,
    prepare_worlds_of, run_jobs, summarize, test_world, write_figures, write_results,
};

/// Format tag of a shard file's header.
pub const SHARD_FORMAT: &str = "fitam-eval-shard/1";

/// Shard `index` of `count` (`I/N` on the command line, 0 ≤ I < N: SLURM's array task id).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ShardSpec {
    /// Which shard, from 0.
    pub index: usize,
    /// How many shards.
    pub count: usize,
}

impl ShardSpec {
    /// The finished shard's file name.
    pub fn file_name(&self) -> String {
        format!("shard-{}-of-{}.jsonl", self.index, self.count)
    }

    /// The file's name while the shard runs.
    pub fn partial_name(&self) -> String {
        format!("{}.partial", self.file_name())
    }

    /// The shard a file name `shard-I-of-N.jsonl` names.
    pub fn of_file_name(name: &str) -> Option<Self> {
        let (i, n) = name
            .strip_prefix("shard-")?
            .strip_suffix(".jsonl")?
            .split_once("-of-")?;
        format!("{i}/{n}").parse().ok()
    }
}

impl fmt::Display for ShardSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl FromStr for ShardSpec {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("`{s}` is not a shard I/N (e.g. 0/8: the first of 8 shards)");
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let index: usize = i.trim().parse().map_err(|_| bad())?;
        let count: usize = n.trim().parse().map_err(|_| bad())?;
        if count == 0 {
            return Err(format!("`{s}`: the shard count N must be ≥ 1"));
        }
        if index >= count {
            return Err(format!(
                "`{s}`: shards are numbered 0 to N − 1 = {}",
                count - 1
            ));
        }
        Ok(Self { index, count })
    }
}

/// The jobs of an evaluation: every (world, query, policy), numbered in that order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct JobSpace {
    /// Worlds.
    pub worlds: usize,
    /// Queries per world.
    pub queries: usize,
    /// Policies.
    pub policies: usize,
}

impl JobSpace {
    /// The jobs of `cfg` with `policies` policies.
    pub fn new(cfg: &EvalConfig, policies: usize) -> Self {
        Self {
            worlds: cfg.worlds,
            queries: cfg.queries.count,
            policies,
        }
    }

    /// Number of jobs.
    pub fn len(&self) -> usize {
        self.worlds * self.queries * self.policies
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Job number `k`.
    pub fn job(&self, k: usize) -> Job {
        let p = k % self.policies;
        let wq = k / self.policies;
        (wq / self.queries, wq % self.queries, p)
    }

    /// The jobs of `shard`: a contiguous block, the blocks of 0..N partitioning 0..len.
    pub fn shard(&self, shard: ShardSpec) -> Range<usize> {
        let at = |i: usize| (i as u128 * self.len() as u128 / shard.count as u128) as usize;
        at(shard.index)..at(shard.index + 1)
    }
}

/// What makes two runs the same evaluation (see the module's notes).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunIdentity {
    /// The evaluation's configuration.
    pub config: EvalConfig,
    /// Policy names, in job order.
    pub policies: Vec<String>,
    /// SHA-256 of the FITAM model's files, when one is evaluated.
    pub model_sha256: Option<String>,
}

impl RunIdentity {
    /// The identity of evaluating `policies` under `config`.
    pub fn new(config: &EvalConfig, policies: &[Policy], model_sha256: Option<String>) -> Self {
        Self {
            config: config.clone(),
            policies: policies.iter().map(Policy::name).collect(),
            model_sha256,
        }
    }

    fn canonical(&self) -> serde_json::Value {
        let mut id = self.clone();
        id.config.threads = 0;
        serde_json::to_value(&id).expect("identities serialise")
    }

    /// SHA-256 (hex) of the identity's JSON, `threads` aside.
    pub fn fingerprint(&self) -> String {
        let json = serde_json::to_vec(&self.canonical()).expect("values serialise");
        hex(&sha2::Sha256::digest(json))
    }

    /// Where `self` and `other` differ (`config.queries.count`, …), `threads` aside.
    pub fn differences(&self, other: &Self) -> Vec<String> {
        let mut out = Vec::new();
        diff_values("", &self.canonical(), &other.canonical(), &mut out);
        out
    }

    /// The jobs of this evaluation.
    pub fn jobs(&self) -> JobSpace {
        JobSpace::new(&self.config, self.policies.len())
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn diff_values(at: &str, a: &serde_json::Value, b: &serde_json::Value, out: &mut Vec<String>) {
    use serde_json::Value;
    let key = |k: &str| {
        if at.is_empty() {
            k.to_string()
        } else {
            format!("{at}.{k}")
        }
    };
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let keys: std::collections::BTreeSet<&String> = x.keys().chain(y.keys()).collect();
            for k in keys {
                match (x.get(k), y.get(k)) {
                    (Some(u), Some(v)) => diff_values(&key(k), u, v, out),
                    _ => out.push(key(k)),
                }
            }
        }
        _ if a != b => out.push(if at.is_empty() {
            "(all)".into()
        } else {
            at.into()
        }),
        _ => {}
    }
}

/// A shard file's first line.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShardHeader {
    /// [`SHARD_FORMAT`].
    pub format: String,
    /// The identity's fingerprint.
    pub fingerprint: String,
    /// Shard index.
    pub shard: usize,
    /// Shard count.
    pub shards: usize,
    /// The evaluation's job count.
    pub jobs: usize,
    /// The shard's first job.
    pub first_job: usize,
    /// One past its last job.
    pub end_job: usize,
    /// What evaluation it belongs to.
    pub identity: RunIdentity,
}

impl ShardHeader {
    fn spec(&self) -> ShardSpec {
        ShardSpec {
            index: self.shard,
            count: self.shards,
        }
    }
}

/// One finished trial in a shard file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShardTrial {
    /// Job number.
    pub job: usize,
    /// Its record, as the reports list it.
    pub record: TrialRecord,
    /// The cells driven, for the trial the path figure draws (world 0, query 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub path: Option<Vec<CellIndex>>,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
enum ShardLine {
    Header(Box<ShardHeader>),
    Trial(Box<ShardTrial>),
    End { trials: usize },
}

/// Why a shard could not run or shards could not be merged; each names the file.
#[derive(Debug, thiserror::Error)]
pub enum ShardError {
    /// Reading or writing a file failed.
    #[error("{}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// A line of a shard file is not what it should be.
    #[error("{} line {line}: {what}", path.display())]
    Line {
        /// The shard file.
        path: PathBuf,
        /// Line number, from 1.
        line: usize,
        /// What is wrong.
        what: String,
    },
    /// A shard file is whole but wrong as a shard (no end, missing jobs, …).
    #[error("{}: {what}", path.display())]
    Shard {
        /// The shard file.
        path: PathBuf,
        /// What is wrong.
        what: String,
    },
    /// A shard of another evaluation than the one run or merged.
    #[error(
        "{} is a shard of another evaluation (fingerprint {found}, not {expected}{}); differing: {}",
        path.display(),
        against.as_ref().map(|p| format!(" of {}", p.display())).unwrap_or_default(),
        differing.join(", ")
    )]
    OtherEvaluation {
        /// The shard file.
        path: PathBuf,
        /// Its fingerprint.
        found: String,
        /// The evaluation's.
        expected: String,
        /// The shard it was compared with, when merging.
        against: Option<PathBuf>,
        /// Fields that differ.
        differing: Vec<String>,
    },
    /// Two shard files of the same index.
    #[error("shard {shard} is given twice: {} and {}", first.display(), second.display())]
    Duplicate {
        /// The shard.
        shard: ShardSpec,
        /// One file.
        first: PathBuf,
        /// The other.
        second: PathBuf,
    },
    /// A shard is not among the inputs.
    #[error("shard {shard} is missing: no {} among the inputs{}", shard.file_name(),
        unfinished.as_ref().map(|p| format!(" ({} exists: that shard has not finished)", p.display())).unwrap_or_default())]
    Missing {
        /// The shard.
        shard: ShardSpec,
        /// Its unfinished file, when one is beside the others.
        unfinished: Option<PathBuf>,
    },
    /// An input folder without shard files.
    #[error("{} holds no finished shard file (shard-I-of-N.jsonl){}", path.display(),
        if *unfinished > 0 { format!("; {unfinished} unfinished (.partial)") } else { String::new() })]
    NoShards {
        /// The folder.
        path: PathBuf,
        /// Unfinished shard files in it.
        unfinished: usize,
    },
    /// More shards than jobs.
    #[error("{shards} shards for {jobs} trials: at most one shard per trial")]
    TooManyShards {
        /// Shards asked for.
        shards: usize,
        /// Trials of the evaluation.
        jobs: usize,
    },
    /// The evaluation itself failed (a world, the setup).
    #[error(transparent)]
    Eval(#[from] EvalError),
    /// A figure could not be written.
    #[error(transparent)]
    Plot(#[from] PlotError),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> ShardError + '_ {
    move |source| ShardError::Io {
        path: path.to_owned(),
        source,
    }
}

/// A shard file, read and checked: its header, its trials, whether it has its end line.
#[derive(Debug)]
pub struct ShardFile {
    /// The file.
    pub path: PathBuf,
    /// Its header.
    pub header: ShardHeader,
    /// Its trials, in file order.
    pub trials: Vec<ShardTrial>,
    /// Whether the end line was read.
    pub finished: bool,
    /// Bytes up to the end of the last whole line (where an unfinished shard appends).
    pub whole_len: usize,
}

/// Reads the shard file `path` and checks every line against its header; `unfinished` accepts
/// a file without its end line and drops a last line cut short.
pub fn read_shard(path: &Path, unfinished: bool) -> Result<ShardFile, ShardError> {
    let text = std::fs::read_to_string(path).map_err(io(path))?;
    let line_err = |line: usize, what: String| ShardError::Line {
        path: path.to_owned(),
        line,
        what,
    };
    let shard_err = |what: String| ShardError::Shard {
        path: path.to_owned(),
        what,
    };
    // Whole lines only; a writer killed mid-line leaves a tail without its newline.
    let whole_len = text.rfind('\n').map_or(0, |i| i + 1);
    if whole_len < text.len() && !unfinished {
        return Err(shard_err("its last line is cut short".into()));
    }
    let mut lines = text[..whole_len]
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l));
    let header = match lines.next() {
        None => return Err(shard_err("empty: not a shard file".into())),
        Some((n, l)) => match serde_json::from_str::<ShardLine>(l) {
            Ok(ShardLine::Header(h)) => *h,
            Ok(_) => return Err(line_err(n, "the first line is not a shard header".into())),
            Err(e) => {
                return Err(line_err(
                    n,
                    format!("not a fitam evaluation shard header ({SHARD_FORMAT}): {e}"),
                ));
            }
        },
    };
    if header.format != SHARD_FORMAT {
        return Err(line_err(
            1,
            format!(
                "format {:?}; this fitam reads {SHARD_FORMAT}",
                header.format
            ),
        ));
    }
    // A header whose identity does not hash to its fingerprint was edited, or its floats did
    // not read back exactly: either way its reports would not be the run's.
    if header.identity.fingerprint() != header.fingerprint {
        return Err(line_err(
            1,
            "the header's fingerprint is not its identity's (edited?)".into(),
        ));
    }
    let space = header.identity.jobs();
    let expected_range = (header.shard < header.shards)
        .then(|| space.shard(header.spec()))
        .filter(|r| header.jobs == space.len() && *r == (header.first_job..header.end_job));
    if expected_range.is_none() {
        return Err(line_err(
            1,
            format!(
                "shard {}/{} with jobs {}..{} of {} does not fit its evaluation's {} jobs",
                header.shard,
                header.shards,
                header.first_job,
                header.end_job,
                header.jobs,
                space.len()
            ),
        ));
    }
    let range = header.first_job..header.end_job;
    let mut seen: BTreeMap<usize, usize> = BTreeMap::new();
    let mut trials = Vec::new();
    let mut end = None;
    for (n, l) in lines {
        if let Some(e) = end {
            return Err(line_err(n, format!("a line after the end line (line {e})")));
        }
        match serde_json::from_str::<ShardLine>(l) {
            Err(e) => return Err(line_err(n, format!("not a shard line: {e}"))),
            Ok(ShardLine::Header(_)) => return Err(line_err(n, "a second header".into())),
            Ok(ShardLine::Trial(t)) => {
                if !range.contains(&t.job) {
                    return Err(line_err(
                        n,
                        format!("job {} is not among the shard's jobs {range:?}", t.job),
                    ));
                }
                if let Some(first) = seen.insert(t.job, n) {
                    return Err(line_err(
                        n,
                        format!("job {} again (first on line {first})", t.job),
                    ));
                }
                let (w, q, p) = space.job(t.job);
                let r = &t.record;
                if (r.world, r.query) != (w, q) || r.policy != header.identity.policies[p] {
                    return Err(line_err(
                        n,
                        format!(
                            "job {} is world {w}, query {q}, policy {:?}; the record is world {}, query {}, policy {:?}",
                            t.job, header.identity.policies[p], r.world, r.query, r.policy
                        ),
                    ));
                }
                if t.path.is_some() != (w == 0 && q == 0) {
                    return Err(line_err(
                        n,
                        "a path belongs to the trials of world 0, query 0 alone".into(),
                    ));
                }
                trials.push(*t);
            }
            Ok(ShardLine::End { trials: count }) => {
                if count != trials.len() {
                    return Err(line_err(
                        n,
                        format!(
                            "the end line counts {count} trials; the file has {}",
                            trials.len()
                        ),
                    ));
                }
                end = Some(n);
            }
        }
    }
    let finished = end.is_some();
    if !finished && !unfinished {
        return Err(shard_err(
            "no end line: the shard did not finish (rerun it to complete it)".into(),
        ));
    }
    if finished && trials.len() != range.len() {
        let missing: Vec<usize> = range.filter(|k| !seen.contains_key(k)).take(5).collect();
        return Err(shard_err(format!(
            "ended with {} of its {} trials (missing jobs {missing:?}…)",
            trials.len(),
            header.end_job - header.first_job
        )));
    }
    Ok(ShardFile {
        path: path.to_owned(),
        header,
        trials,
        finished,
        whole_len,
    })
}

/// What `run_shard` did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ShardRun {
    /// The shard had finished before: nothing ran.
    AlreadyFinished {
        /// Its file.
        path: PathBuf,
        /// Its trials.
        trials: usize,
    },
    /// The shard ran to its end.
    Finished {
        /// Its file.
        path: PathBuf,
        /// Trials run now.
        ran: usize,
        /// Trials kept from an unfinished earlier run.
        kept: usize,
        /// Trials that failed (did not reach the goal, a reason recorded), run now.
        failed: usize,
    },
}

fn line_of(line: &ShardLine) -> String {
    let mut s = serde_json::to_string(line).expect("shard lines serialise");
    s.push('\n');
    s
}

fn check_identity(file: &ShardFile, identity: &RunIdentity) -> Result<(), ShardError> {
    if file.header.fingerprint == identity.fingerprint() {
        return Ok(());
    }
    Err(ShardError::OtherEvaluation {
        path: file.path.clone(),
        found: file.header.fingerprint.clone(),
        expected: identity.fingerprint(),
        against: None,
        differing: identity.differences(&file.header.identity),
    })
}

/// Runs shard `spec` of the evaluation `identity` with `policies` (its named policies, in
/// order) into `dir/shard-I-of-N.jsonl`; `progress` is called after each trial with the
/// shard's trials done so far (those kept from an earlier run included). A finished
/// shard of the same evaluation is not rerun; an unfinished one is completed. Only the worlds
/// of the shard's remaining trials are generated.
pub fn run_shard(
    identity: &RunIdentity,
    policies: &[Policy],
    spec: ShardSpec,
    dir: &Path,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<ShardRun, ShardError> {
    let names: Vec<String> = policies.iter().map(Policy::name).collect();
    assert_eq!(
        names, identity.policies,
        "the identity names these policies"
    );
    let cfg = &identity.config;
    cfg.validate()?;
    let space = identity.jobs();
    if spec.count > space.len() {
        return Err(ShardError::TooManyShards {
            shards: spec.count,
            jobs: space.len(),
        });
    }
    let range = space.shard(spec);
    let done_path = dir.join(spec.file_name());
    let partial_path = dir.join(spec.partial_name());
    if done_path.exists() {
        let file = read_shard(&done_path, false)?;
        check_identity(&file, identity)?;
        if file.header.spec() != spec {
            return Err(ShardError::Shard {
                path: done_path,
                what: format!("holds shard {}", file.header.spec()),
            });
        }
        return Ok(ShardRun::AlreadyFinished {
            path: done_path,
            trials: file.trials.len(),
        });
    }
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    // Opened without truncating and locked before it is read: a second run of the same shard
    // (a requeued task while the first still runs) must neither clobber nor interleave.
    let mut out = OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&partial_path)
        .map_err(io(&partial_path))?;
    match out.try_lock() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => {
            return Err(ShardError::Shard {
                path: partial_path,
                what: "is locked: another run of this shard is writing it".into(),
            });
        }
        Err(std::fs::TryLockError::Error(e)) => return Err(io(&partial_path)(e)),
    }
    // A file killed before its header's newline holds nothing to keep.
    let resumable = std::fs::read(&partial_path).is_ok_and(|b| b.contains(&b'\n'));
    let kept = if resumable {
        let file = read_shard(&partial_path, true)?;
        check_identity(&file, identity)?;
        if file.header.spec() != spec {
            return Err(ShardError::Shard {
                path: partial_path,
                what: format!("holds shard {}", file.header.spec()),
            });
        }
        if file.finished {
            // Killed between its end line and the rename.
            std::fs::rename(&partial_path, &done_path).map_err(io(&done_path))?;
            return Ok(ShardRun::AlreadyFinished {
                path: done_path,
                trials: file.trials.len(),
            });
        }
        // Drop a line cut short, then append after the whole ones.
        out.set_len(file.whole_len as u64)
            .and_then(|()| std::io::Seek::seek(&mut out, std::io::SeekFrom::End(0)))
            .map_err(io(&partial_path))?;
        file.trials
    } else {
        let header = ShardHeader {
            format: SHARD_FORMAT.into(),
            fingerprint: identity.fingerprint(),
            shard: spec.index,
            shards: spec.count,
            jobs: space.len(),
            first_job: range.start,
            end_job: range.end,
            identity: identity.clone(),
        };
        out.set_len(0)
            .and_then(|()| out.write_all(line_of(&ShardLine::Header(Box::new(header))).as_bytes()))
            .map_err(io(&partial_path))?;
        Vec::new()
    };
    let kept_jobs: std::collections::HashSet<usize> = kept.iter().map(|t| t.job).collect();
    let todo: Vec<usize> = range.clone().filter(|k| !kept_jobs.contains(k)).collect();
    let jobs: Vec<Job> = todo.iter().map(|&k| space.job(k)).collect();
    let mut world_ids: Vec<usize> = jobs.iter().map(|j| j.0).collect();
    world_ids.dedup();
    let worlds = prepare_worlds_of(cfg, &world_ids)?;
    // Trials are written through as they finish, so a killed shard keeps them.
    let done = std::sync::atomic::AtomicUsize::new(kept.len());
    let writer: Mutex<(File, Option<std::io::Error>)> = Mutex::new((out, None));
    let (records, _) = run_jobs(
        cfg,
        &worlds,
        policies,
        &jobs,
        &|(w, q, p), record, outcome| {
            let trial = ShardTrial {
                job: (w * space.queries + q) * space.policies + p,
                record: record.clone(),
                path: (w == 0 && q == 0).then(|| outcome.path.clone()),
            };
            let line = line_of(&ShardLine::Trial(Box::new(trial)));
            let mut guard = writer.lock().unwrap_or_else(|e| e.into_inner());
            if guard.1.is_none()
                && let Err(e) = guard.0.write_all(line.as_bytes())
            {
                guard.1 = Some(e);
            }
            drop(guard);
            progress(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1);
        },
    )?;
    let (mut out, failed_write) = writer.into_inner().unwrap_or_else(|e| e.into_inner());
    if let Some(e) = failed_write {
        return Err(io(&partial_path)(e));
    }
    out.write_all(
        line_of(&ShardLine::End {
            trials: kept.len() + records.len(),
        })
        .as_bytes(),
    )
    .and_then(|()| out.sync_all())
    .map_err(io(&partial_path))?;
    drop(out);
    std::fs::rename(&partial_path, &done_path).map_err(io(&done_path))?;
    Ok(ShardRun::Finished {
        path: done_path,
        ran: records.len(),
        kept: kept.len(),
        failed: records.iter().filter(|r| r.failure.is_some()).count(),
    })
}

/// The finished shard files among `inputs`: a folder gives its `shard-I-of-N.jsonl` files, a
/// file is taken as it is.
pub fn shard_files(inputs: &[PathBuf]) -> Result<Vec<PathBuf>, ShardError> {
    let mut files = Vec::new();
    for input in inputs {
        if !input.is_dir() {
            if !input.exists() {
                return Err(io(input)(std::io::ErrorKind::NotFound.into()));
            }
            files.push(input.clone());
            continue;
        }
        let mut found: Vec<PathBuf> = Vec::new();
        let mut unfinished = 0;
        for entry in std::fs::read_dir(input).map_err(io(input))? {
            let entry = entry.map_err(io(input))?;
            let name = entry.file_name();
            let name = name.to_string_lossy();
            if ShardSpec::of_file_name(&name).is_some() {
                found.push(entry.path());
            } else if name
                .strip_suffix(".partial")
                .and_then(ShardSpec::of_file_name)
                .is_some()
            {
                unfinished += 1;
            }
        }
        if found.is_empty() {
            return Err(ShardError::NoShards {
                path: input.clone(),
                unfinished,
            });
        }
        found.sort();
        files.extend(found);
    }
    Ok(files)
}

/// Shards merged: the evaluation, its records in report order, and the path figure's paths.
#[derive(Debug)]
pub struct MergedShards {
    /// The evaluation (shard 0's `threads`).
    pub identity: RunIdentity,
    /// Every record, in (world, query, policy) order.
    pub records: Vec<TrialRecord>,
    /// Each policy's path on world 0's query 0, in policy order.
    pub first_paths: Vec<(String, Vec<CellIndex>)>,
    /// How many shards.
    pub shards: usize,
}

/// Reads the shard files `files` and merges them, refusing shards of another evaluation or
/// shard count, a shard given twice and a missing one.
pub fn merge_shards(files: &[PathBuf]) -> Result<MergedShards, ShardError> {
    let mut by_index: BTreeMap<usize, ShardFile> = BTreeMap::new();
    let mut reference: Option<(PathBuf, ShardHeader)> = None;
    for path in files {
        let file = read_shard(path, false)?;
        if let Some((ref_path, ref_header)) = &reference {
            if file.header.fingerprint != ref_header.fingerprint {
                return Err(ShardError::OtherEvaluation {
                    path: path.clone(),
                    found: file.header.fingerprint.clone(),
                    expected: ref_header.fingerprint.clone(),
                    against: Some(ref_path.clone()),
                    differing: ref_header.identity.differences(&file.header.identity),
                });
            }
            if file.header.shards != ref_header.shards {
                return Err(ShardError::Shard {
                    path: path.clone(),
                    what: format!(
                        "is shard {} of {}; {} is one of {}",
                        file.header.shard,
                        file.header.shards,
                        ref_path.display(),
                        ref_header.shards
                    ),
                });
            }
        } else {
            reference = Some((path.clone(), file.header.clone()));
        }
        if let Some(other) = by_index.get(&file.header.shard) {
            return Err(ShardError::Duplicate {
                shard: file.header.spec(),
                first: other.path.clone(),
                second: path.clone(),
            });
        }
        by_index.insert(file.header.shard, file);
    }
    let Some((_, header)) = reference else {
        return Err(io(Path::new("(no shard files)"))(
            std::io::ErrorKind::NotFound.into(),
        ));
    };
    for index in 0..header.shards {
        if !by_index.contains_key(&index) {
            let shard = ShardSpec {
                index,
                count: header.shards,
            };
            // An unfinished file beside the given ones says why it is missing.
            let unfinished = files
                .iter()
                .filter_map(|f| f.parent())
                .map(|d| d.join(shard.partial_name()))
                .find(|p| p.exists());
            return Err(ShardError::Missing { shard, unfinished });
        }
    }
    let identity = by_index[&0].header.identity.clone();
    let mut trials: Vec<ShardTrial> = by_index.into_values().flat_map(|f| f.trials).collect();
    trials.sort_by_key(|t| t.job);
    let first_paths = trials
        .iter()
        .filter_map(|t| Some((t.record.policy.clone(), t.path.clone()?)))
        .collect();
    Ok(MergedShards {
        identity,
        records: trials.into_iter().map(|t| t.record).collect(),
        first_paths,
        shards: header.shards,
    })
}

/// Writes the merged evaluation's reports into `out`, as an unsharded run writes them:
/// `config.json`, `trials.jsonl`, `trials.csv`, `summary.json`, `table.md`, `scatter.png`,
/// `paths.png` (world 0 is generated again for it). Returns the summaries.
pub fn write_merged(
    out: &Path,
    merged: &MergedShards,
) -> Result<Vec<super::MethodSummary>, ShardError> {
    let cfg = &merged.identity.config;
    std::fs::create_dir_all(out).map_err(io(out))?;
    let config = out.join("config.json");
    std::fs::write(
        &config,
        serde_json::to_string_pretty(cfg).expect("configs serialise"),
    )
    .map_err(io(&config))?;
    let summaries = summarize(&merged.records, BASELINE);
    write_results(out, &merged.records, &summaries)?;
    let first = merged
        .records
        .first()
        .filter(|r| r.world == 0 && r.query == 0);
    let world = first.map(|_| test_world(cfg, 0)).transpose()?;
    let figure = first.zip(world.as_ref()).map(|(r, world)| PathFigure {
        world,
        query: Query {
            start: CellIndex::new(r.start.0, r.start.1),
            goal: CellIndex::new(r.goal.0, r.goal.1),
        },
        paths: &merged.first_paths,
    });
    write_figures(out, &merged.records, &merged.identity.policies, figure)?;
    Ok(summaries)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shard_specs_parse_and_name_their_files() {
        let s: ShardSpec = "2/5".parse().unwrap();
        assert_eq!(s, ShardSpec { index: 2, count: 5 });
        assert_eq!(s.file_name(), "shard-2-of-5.jsonl");
        assert_eq!(ShardSpec::of_file_name("shard-2-of-5.jsonl"), Some(s));
        assert_eq!(ShardSpec::of_file_name("shard-2-of-5.jsonl.partial"), None);
        for bad in ["5/5", "1/0", "x/3", "3", "-1/4"] {
            assert!(bad.parse::<ShardSpec>().is_err(), "{bad}");
        }
    }

    #[test]
    fn shards_partition_the_jobs_in_order() {
        let space = JobSpace {
            worlds: 3,
            queries: 4,
            policies: 5,
        };
        for count in [1, 2, 7, 60] {
            let mut next = 0;
            for index in 0..count {
                let r = space.shard(ShardSpec { index, count });
                assert_eq!(r.start, next);
                assert!(r.len() >= space.len() / count && r.len() <= space.len() / count + 1);
                next = r.end;
            }
            assert_eq!(next, space.len());
        }
        let jobs: Vec<Job> = (0..space.len()).map(|k| space.job(k)).collect();
        let mut sorted = jobs.clone();
        sorted.sort();
        sorted.dedup();
        assert_eq!(
            jobs, sorted,
            "job numbers follow (world, query, policy) order"
        );
        assert_eq!(space.job(space.len() - 1), (2, 3, 4));
    }

    /// Reports are written from records read back from shard files: every float must parse
    /// back to the value written (serde_json's `float_roundtrip`), or the merged
    /// `summary.json` and `trials.csv` could differ from an unsharded run's in the last digit.
    #[test]
    fn floats_read_back_exactly() {
        let mut x = 0.1f64;
        for i in 0..10_000u64 {
            x = (x * 1.000_123_456_789 + i as f64 * 1e-7).rem_euclid(1e6) + 1.0 / 3.0;
            let back: f64 = serde_json::from_str(&serde_json::to_string(&x).unwrap()).unwrap();
            assert_eq!(back.to_bits(), x.to_bits(), "{x:?}");
        }
    }

    /// A predictor that fails one way or the other on every frame.
    struct Faulty {
        panics: bool,
    }

    impl super::super::FarFieldPredictor for Faulty {
        fn name(&self) -> &str {
            if self.panics { "Panics" } else { "Errs" }
        }

        fn predict(
            &self,
            _: &super::super::FrameContext<'_>,
            _: &mut Vec<Option<fitam_core::Measurement>>,
        ) -> Result<(), super::super::PredictError> {
            if self.panics {
                panic!("the predictor exploded");
            }
            Err(super::super::PredictError::new(self.name(), "no camera"))
        }
    }

    /// A trial that panics or whose predictor errs is a recorded failure with its reason; the
    /// shard runs its other trials and finishes.
    #[test]
    fn failing_trials_are_recorded_and_the_shard_finishes() {
        use std::sync::Arc;
        let mut config = EvalConfig {
            seed: 3,
            worlds: 1,
            world: crate::worldgen::WorldConfig::square(150.0, 0),
            threads: 2,
            ..EvalConfig::default()
        };
        config.queries.count = 2;
        config.queries.min_distance_m = 60.0;
        config.queries.edge_margin_m = 20.0;
        let policies = vec![
            Policy::NoFarField,
            Policy::FarField(Arc::new(Faulty { panics: true })),
            Policy::FarField(Arc::new(Faulty { panics: false })),
        ];
        let identity = RunIdentity::new(&config, &policies, None);
        let dir = std::env::temp_dir().join(format!("fitam-shard-faulty-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let spec = ShardSpec { index: 0, count: 1 };
        let run = run_shard(&identity, &policies, spec, &dir, &|_| {}).unwrap();
        let ShardRun::Finished { ran, failed, .. } = run else {
            panic!("{run:?}")
        };
        assert_eq!((ran, failed), (6, 4));
        let file = read_shard(&dir.join(spec.file_name()), false).unwrap();
        for t in &file.trials {
            let failure = t.record.failure.clone();
            match t.record.policy.as_str() {
                "No FF" => assert!(t.record.reached_goal, "{t:?}"),
                "Panics" => assert!(
                    matches!(&failure, Some(super::super::TrialFailure::Panic(m)) if m.contains("exploded")),
                    "{failure:?}"
                ),
                _ => assert!(
                    matches!(&failure, Some(super::super::TrialFailure::Predictor(m)) if m.contains("no camera")),
                    "{failure:?}"
                ),
            }
        }
        // Run again: finished, nothing runs.
        let again =
            run_shard(&identity, &policies, spec, &dir, &|_| panic!("a trial ran")).unwrap();
        assert!(
            matches!(again, ShardRun::AlreadyFinished { trials: 6, .. }),
            "{again:?}"
        );
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn fingerprints_ignore_threads_and_name_what_differs() {
        let a = RunIdentity::new(&EvalConfig::default(), &[Policy::NoFarField], None);
        let mut b = a.clone();
        b.config.threads = 7;
        assert_eq!(a.fingerprint(), b.fingerprint());
        b.config.queries.count += 1;
        b.model_sha256 = Some("00".into());
        assert_ne!(a.fingerprint(), b.fingerprint());
        assert_eq!(
            a.differences(&b),
            vec!["config.queries.count".to_string(), "model_sha256".into()]
        );
    }
}
