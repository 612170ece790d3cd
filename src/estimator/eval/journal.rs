//! The evaluation journal: every finished query appended as one JSON line
//! (flushed), so an interrupted run resumes where it stopped instead of
//! starting over. The first line names the config and shard; a resumed run
//! must match them. A torn last line (the process killed mid-write) is
//! dropped and its query evaluated again.

use std::fs::File;
use std::io::Write;

use super::*;

/// One journal line. Only one is alive at a time, so variant sizes do not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
enum Line {
    Header { config: EvalConfig, shard: Option<Shard> },
    Record(QueryRecord),
    Encode { obj_id: u32, ms: f64 },
}

/// An open journal file and what it already holds.
pub struct Journal {
    path: PathBuf,
    file: File,
    done: BTreeMap<usize, QueryRecord>,
    encode_ms: BTreeMap<u32, f64>,
}

impl std::fmt::Debug for Journal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Journal({}, {} records)", self.path.display(), self.done.len())
    }
}

fn io_err(path: &Path, e: std::io::Error) -> EstimatorError {
    EstimatorError::Input { what: format!("journal {}", path.display()), message: e.to_string() }
}

impl Journal {
    /// The journal that belongs to a report file: `<report>.journal.jsonl`.
    pub fn path_for(report: &Path) -> PathBuf {
        let mut name = report.file_name().unwrap_or_default().to_os_string();
        name.push(".journal.jsonl");
        report.with_file_name(name)
    }

    /// Start an empty journal (replacing any old one).
    pub fn create(path: &Path, config: &EvalConfig, shard: Option<Shard>) -> Result<Journal> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
        }
        let file = File::create(path).map_err(|e| io_err(path, e))?;
        let mut j = Journal { path: path.to_path_buf(), file, done: BTreeMap::new(), encode_ms: BTreeMap::new() };
        j.append(&Line::Header { config: config.clone(), shard })?;
        Ok(j)
    }

    /// Reopen a journal to continue it; fails when it was written for another
    /// config or shard. A journal that does not exist starts empty.
    pub fn resume(path: &Path, config: &EvalConfig, shard: Option<Shard>) -> Result<Journal> {
        let text = match std::fs::read_to_string(path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Self::create(path, config, shard),
            Err(e) => return Err(io_err(path, e)),
        };
        let bad = |m: String| EstimatorError::Input { what: format!("journal {}", path.display()), message: m };
        let mut lines = text.split_inclusive('\n');
        match lines.next().map(serde_json::from_str::<Line>) {
            Some(Ok(Line::Header { config: c, shard: s })) if c == *config && s == shard => {}
            Some(Ok(Line::Header { .. })) => {
                return Err(
                    bad("written for another configuration or shard; run without --resume to start over".into()),
                )
            }
            _ => return Err(bad("no header line; not an evaluation journal".into())),
        }
        let (mut done, mut encode_ms) = (BTreeMap::new(), BTreeMap::new());
        let mut valid = text.find('\n').map_or(text.len(), |i| i + 1);
        for line in lines {
            // Only complete lines count: the last one may be torn.
            let parsed = line.ends_with('\n').then(|| serde_json::from_str::<Line>(line).ok()).flatten();
            match parsed {
                Some(Line::Record(r)) => {
                    done.insert(r.index, r);
                }
                Some(Line::Encode { obj_id, ms }) => {
                    encode_ms.insert(obj_id, ms);
                }
                Some(Line::Header { .. }) => return Err(bad("a second header line".into())),
                None => break,
            }
            valid += line.len();
        }
        let file = std::fs::OpenOptions::new().write(true).open(path).map_err(|e| io_err(path, e))?;
        // Cut a torn tail so appends start on a fresh line.
        file.set_len(valid as u64).map_err(|e| io_err(path, e))?;
        let mut j = Journal { path: path.to_path_buf(), file, done, encode_ms };
        use std::io::Seek;
        j.file.seek(std::io::SeekFrom::End(0)).map_err(|e| io_err(path, e))?;
        Ok(j)
    }

    /// Queries already evaluated, by global index.
    pub fn done(&self) -> &BTreeMap<usize, QueryRecord> {
        &self.done
    }

    pub fn encode_ms(&self) -> &BTreeMap<u32, f64> {
        &self.encode_ms
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn append(&mut self, line: &Line) -> Result<()> {
        let mut text = serde_json::to_string(line)
            .map_err(|e| EstimatorError::Input { what: "journal".into(), message: e.to_string() })?;
        text.push('\n');
        self.file.write_all(text.as_bytes()).and_then(|_| self.file.flush()).map_err(|e| io_err(&self.path, e))
    }

    pub(super) fn record(&mut self, r: &QueryRecord) -> Result<()> {
        self.append(&Line::Record(r.clone()))?;
        self.done.insert(r.index, r.clone());
        Ok(())
    }

    pub(super) fn encoded(&mut self, obj_id: u32, ms: f64) -> Result<()> {
        self.append(&Line::Encode { obj_id, ms })?;
        self.encode_ms.insert(obj_id, ms);
        Ok(())
    }

    /// The run is complete (its report saved): remove the journal.
    pub fn finish(self) -> Result<()> {
        let path = self.path.clone();
        drop(self); // closes the file first (Windows will not remove an open one)
        std::fs::remove_file(&path).map_err(|e| io_err(&path, e))
    }
}
