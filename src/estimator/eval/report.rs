//! The report file: config, shard, records, tables; merging shards.

use super::*;

// ---------------------------------------------------------------- reports

/// What `evaluate` writes: the config, the shard, every record and the tables.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    pub config: EvalConfig,
    /// `None` for an unsharded or merged report.
    pub shard: Option<Shard>,
    /// Total queries before sharding.
    pub total_queries: usize,
    /// Which objects use ADD-S.
    pub symmetric: BTreeMap<u32, bool>,
    pub records: Vec<QueryRecord>,
    pub summary: Summary,
    /// Per object: milliseconds to select, crop, render and encode the references.
    pub encode_ms: BTreeMap<u32, f64>,
}

impl EvalReport {
    pub fn load(path: &Path) -> Result<Self> {
        let what = || format!("report {}", path.display());
        let text = std::fs::read_to_string(path)
            .map_err(|e| EstimatorError::Input { what: what(), message: e.to_string() })?;
        serde_json::from_str(&text).map_err(|e| EstimatorError::Input { what: what(), message: e.to_string() })
    }

    pub fn save(&self, path: &Path) -> Result<()> {
        let what = || format!("report {}", path.display());
        let text = serde_json::to_string_pretty(self)
            .map_err(|e| EstimatorError::Input { what: what(), message: e.to_string() })?;
        // Atomic (temporary file + rename): an interrupted save never leaves a torn report.
        crate::data::write_atomic(path, text.as_bytes()).context(what)
    }
}

/// Combine shard reports (same config, shards `0..n` each once) into the unsharded report.
pub fn merge_reports(parts: Vec<EvalReport>) -> Result<EvalReport> {
    let bad = |m: String| EstimatorError::Input { what: "merge".into(), message: m };
    let Some(first) = parts.first() else {
        return Err(bad("no reports given".into()));
    };
    let (config, total, symmetric) = (first.config.clone(), first.total_queries, first.symmetric.clone());
    let count = first.shard.map_or(1, |s| s.count);
    let mut seen = vec![false; count];
    let mut records = Vec::new();
    let mut encode_ms = BTreeMap::new();
    for (i, p) in parts.into_iter().enumerate() {
        if p.config != config || p.total_queries != total {
            return Err(bad(format!("report {i} was made with a different configuration")));
        }
        let s = p.shard.unwrap_or(Shard { index: 0, count: 1 });
        if s.count != count || seen[s.index] {
            return Err(bad(format!(
                "report {i}: shard {}/{} repeated or from another split of {count}",
                s.index, s.count
            )));
        }
        seen[s.index] = true;
        records.extend(p.records);
        for (obj, ms) in p.encode_ms {
            *encode_ms.entry(obj).or_insert(0.0f64) += ms;
        }
    }
    if let Some(missing) = seen.iter().position(|s| !s) {
        return Err(bad(format!("shard {missing}/{count} is missing")));
    }
    records.sort_by_key(|r| r.index);
    if records.len() != total || records.iter().enumerate().any(|(i, r)| r.index != i) {
        return Err(bad(format!("{} records for {total} queries (duplicates or gaps)", records.len())));
    }
    let summary = summarize(&records, &symmetric);
    Ok(EvalReport { config, shard: None, total_queries: total, symmetric, records, summary, encode_ms })
}
