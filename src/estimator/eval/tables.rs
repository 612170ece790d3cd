//! The paper's tables from any set of records, and their Markdown.

use super::*;

// ---------------------------------------------------------------- tables

/// One row of the tables (an object, or the mean over objects).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// Object id, or `None` for the mean row.
    pub obj_id: Option<u32>,
    /// `"ADD"`, `"ADD-S"`, or `"mixed"` in the mean row.
    pub metric: String,
    pub queries: usize,
    pub failures: usize,
    /// Percentages.
    pub add_01d: f64,
    pub proj2d_5px: f64,
    pub cm_deg_1: f64,
    pub cm_deg_3: f64,
    pub cm_deg_5: f64,
    /// Rotation error < 10 deg and translation error < 10 cm (the training issue's bar).
    #[serde(default)]
    pub cm_deg_10: f64,
    /// `None` = infinite (over half of the queries failed).
    pub median_rotation_deg: Option<f64>,
    pub median_translation_cm: Option<f64>,
    /// Mean per-query time (crop + network share + PnP), milliseconds.
    pub mean_time_ms: f64,
    pub mean_network_ms: f64,
    pub mean_pnp_ms: f64,
}

/// The paper's tables.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub objects: Vec<Row>,
    pub mean: Row,
}

fn pct(records: &[&QueryRecord], ok: impl Fn(&QueryMetrics) -> bool) -> f64 {
    if records.is_empty() {
        return 0.0;
    }
    let n = records.iter().filter(|r| r.metrics.as_ref().is_some_and(&ok)).count();
    100.0 * n as f64 / records.len() as f64
}

/// Median with failures as `+inf`; `None` when the median is infinite or there are no records.
fn median(records: &[&QueryRecord], f: impl Fn(&QueryMetrics) -> f64) -> Option<f64> {
    let v: Vec<f64> = records.iter().map(|r| r.metrics.as_ref().map_or(f64::INFINITY, &f)).collect();
    crate::stats::median(&v).filter(|m| m.is_finite())
}

fn mean_of(records: &[&QueryRecord], f: impl Fn(&QueryRecord) -> f64) -> f64 {
    if records.is_empty() {
        0.0
    } else {
        records.iter().map(|r| f(r)).sum::<f64>() / records.len() as f64
    }
}

fn row(obj_id: Option<u32>, metric: String, recs: &[&QueryRecord]) -> Row {
    Row {
        obj_id,
        metric,
        queries: recs.len(),
        failures: recs.iter().filter(|r| r.pose.is_none()).count(),
        add_01d: pct(recs, |m| m.add_correct),
        proj2d_5px: pct(recs, |m| m.proj2d_correct),
        cm_deg_1: pct(recs, |m| m.cm_deg[0]),
        cm_deg_3: pct(recs, |m| m.cm_deg[1]),
        cm_deg_5: pct(recs, |m| m.cm_deg[2]),
        cm_deg_10: pct(recs, |m| m.rotation_error_deg < 10.0 && m.translation_error_cm < 10.0),
        median_rotation_deg: median(recs, |m| m.rotation_error_deg),
        median_translation_cm: median(recs, |m| m.translation_error_cm),
        mean_time_ms: mean_of(recs, |r| r.total_ms),
        mean_network_ms: mean_of(recs, |r| r.network_ms),
        mean_pnp_ms: mean_of(recs, |r| r.pnp_ms),
    }
}

/// Tables from records; `symmetric` says which objects use ADD-S.
pub fn summarize(records: &[QueryRecord], symmetric: &BTreeMap<u32, bool>) -> Summary {
    let mut by_obj: BTreeMap<u32, Vec<&QueryRecord>> = BTreeMap::new();
    for r in records {
        by_obj.entry(r.obj_id).or_default().push(r);
    }
    let metric_of = |id: u32| {
        if symmetric.get(&id).copied().unwrap_or(false) {
            "ADD-S"
        } else {
            "ADD"
        }
    };
    let objects: Vec<Row> = by_obj.iter().map(|(&id, recs)| row(Some(id), metric_of(id).into(), recs)).collect();
    let all: Vec<&QueryRecord> = records.iter().collect();
    let metrics: Vec<&str> = by_obj.keys().map(|&id| metric_of(id)).collect();
    let metric = if metrics.iter().all(|m| *m == "ADD") {
        "ADD"
    } else if metrics.iter().all(|m| *m == "ADD-S") {
        "ADD-S"
    } else {
        "mixed"
    };
    let mut mean = row(None, metric.into(), &all);
    // Accuracies: unweighted mean over objects (SPEC 8).
    if !objects.is_empty() {
        let avg = |f: fn(&Row) -> f64| objects.iter().map(f).sum::<f64>() / objects.len() as f64;
        mean.add_01d = avg(|r| r.add_01d);
        mean.proj2d_5px = avg(|r| r.proj2d_5px);
        mean.cm_deg_1 = avg(|r| r.cm_deg_1);
        mean.cm_deg_3 = avg(|r| r.cm_deg_3);
        mean.cm_deg_5 = avg(|r| r.cm_deg_5);
        mean.cm_deg_10 = avg(|r| r.cm_deg_10);
    }
    Summary { objects, mean }
}

fn opt(v: Option<f64>) -> String {
    v.map_or("inf".into(), |x| format!("{x:.2}"))
}

/// The tables as Markdown.
pub fn markdown(s: &Summary) -> String {
    let mut out = String::from(
        "| object | metric | queries | no pose | ADD(S)-0.1d | Proj2D@5px | 1cm-1deg | 3cm-3deg | 5cm-5deg | med. rot (deg) | med. trans (cm) | ms/query (net, pnp) |\n\
         |---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    let line = |name: String, r: &Row| {
        format!(
            "| {name} | {} | {} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {} | {} | {:.2} ({:.2}, {:.2}) |\n",
            r.metric,
            r.queries,
            r.failures,
            r.add_01d,
            r.proj2d_5px,
            r.cm_deg_1,
            r.cm_deg_3,
            r.cm_deg_5,
            opt(r.median_rotation_deg),
            opt(r.median_translation_cm),
            r.mean_time_ms,
            r.mean_network_ms,
            r.mean_pnp_ms
        )
    };
    for r in &s.objects {
        out.push_str(&line(format!("{}", r.obj_id.unwrap_or(0)), r));
    }
    out.push_str(&line("**mean**".into(), &s.mean));
    out
}
