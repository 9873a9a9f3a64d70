//! What an evaluation over many formations says as a distribution: per
//! policy, the median and 10th percentile of the normalised score S, the
//! share of formations where it beats the classical controller, and its
//! tracking error on the feasible ones. A generated held-out set is read
//! this way; a table of a hundred rows per policy is not.

use serde::Serialize;

use crate::app::eval::Row;

/// One policy's figures over every formation of a report.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct PolicySummary {
    pub policy: String,
    pub formations: usize,
    /// Formations with a score (random and oracle were both run).
    pub scored: usize,
    pub median_s: Option<f64>,
    /// 10th percentile of S (linear between order statistics).
    pub p10_s: Option<f64>,
    pub mean_s: Option<f64>,
    /// Share of formations where the mean return is above classical's
    /// (absent for classical itself or when classical was not run).
    pub above_classical: Option<f64>,
    /// Formations whose file says `feasible = true`.
    pub feasible: usize,
    /// Mean tracking error (after the settle time) over the feasible ones, m.
    pub feasible_tracking_error_m: Option<f64>,
    pub feasible_median_s: Option<f64>,
}

/// The `q`-quantile (0..=1) of `v`, linear between order statistics.
pub fn quantile(v: &[f64], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let pos = q.clamp(0.0, 1.0) * (s.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    Some(s[lo] + (s[hi] - s[lo]) * (pos - lo as f64))
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// Policies in the order they first appear in `rows`.
pub fn policies(rows: &[Row]) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for r in rows {
        if !out.contains(&r.policy) {
            out.push(r.policy.clone());
        }
    }
    out
}

/// Every policy's summary over the table rows (one per formation and policy).
pub fn summarise(rows: &[Row]) -> Vec<PolicySummary> {
    let classical = |formation: &str| {
        rows.iter()
            .find(|r| r.formation == formation && r.policy == "classical")
            .map(|r| r.mean_return)
    };
    policies(rows)
        .into_iter()
        .map(|p| {
            let mine: Vec<&Row> = rows.iter().filter(|r| r.policy == p).collect();
            let s: Vec<f64> = mine.iter().filter_map(|r| r.score).collect();
            let feasible: Vec<&&Row> = mine.iter().filter(|r| r.feasible == Some(true)).collect();
            let fs: Vec<f64> = feasible.iter().filter_map(|r| r.score).collect();
            let fe: Vec<f64> = feasible
                .iter()
                .map(|r| r.tracking_error_m)
                .filter(|e| e.is_finite())
                .collect();
            let vs: Vec<bool> = mine
                .iter()
                .filter_map(|r| classical(&r.formation).map(|c| r.mean_return > c))
                .collect();
            PolicySummary {
                policy: p.clone(),
                formations: mine.len(),
                scored: s.len(),
                median_s: quantile(&s, 0.5),
                p10_s: quantile(&s, 0.1),
                mean_s: mean(&s),
                above_classical: (p != "classical" && !vs.is_empty())
                    .then(|| vs.iter().filter(|b| **b).count() as f64 / vs.len() as f64),
                feasible: feasible.len(),
                feasible_tracking_error_m: mean(&fe),
                feasible_median_s: quantile(&fs, 0.5),
            }
        })
        .collect()
}

fn opt(v: Option<f64>, prec: usize) -> String {
    v.map(|x| format!("{x:.prec$}"))
        .unwrap_or_else(|| "-".into())
}

fn pct(v: Option<f64>) -> String {
    v.map(|x| format!("{:.0}%", 100.0 * x))
        .unwrap_or_else(|| "-".into())
}

/// One row's cells, in the order of the headers below.
fn cells(p: &PolicySummary) -> [String; 9] {
    [
        p.policy.clone(),
        p.formations.to_string(),
        opt(p.median_s, 3),
        opt(p.p10_s, 3),
        opt(p.mean_s, 3),
        pct(p.above_classical),
        p.feasible.to_string(),
        opt(p.feasible_tracking_error_m, 2),
        opt(p.feasible_median_s, 3),
    ]
}

/// The summary as a Markdown table.
pub fn markdown(summary: &[PolicySummary]) -> String {
    let mut s = String::from(
        "| policy | formations | median S | 10th pct S | mean S | above classical | feasible | tracking error on feasible (m) | median S on feasible |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for p in summary {
        s += &format!("| {} |\n", cells(p).join(" | "));
    }
    s
}

/// The summary as plain text for the terminal.
pub fn text(summary: &[PolicySummary]) -> String {
    let head = [
        "policy", "forms", "median S", "p10 S", "mean S", ">classic", "feas", "err feas", "S feas",
    ];
    let w = summary.iter().map(|p| p.policy.len()).fold(28, usize::max);
    let row = |c: &[String]| {
        let mut line = format!("{:<w$}", c[0]);
        for x in &c[1..] {
            line += &format!(" {x:>8}");
        }
        line + "\n"
    };
    let mut s = row(&head.map(String::from));
    for p in summary {
        s += &row(&cells(p));
    }
    s
}

/// Each policy's scores, for the distribution plot.
pub fn scores(rows: &[Row]) -> Vec<(String, Vec<f64>)> {
    policies(rows)
        .into_iter()
        .map(|p| {
            let s = rows
                .iter()
                .filter(|r| r.policy == p)
                .filter_map(|r| r.score)
                .collect();
            (p, s)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(formation: &str, policy: &str, ret: f64, score: f64, feasible: bool, err: f64) -> Row {
        Row {
            formation: formation.into(),
            feasible: Some(feasible),
            policy: policy.into(),
            setting: None,
            horizon_s: None,
            episodes: 1,
            mean_return: ret,
            std_return: 0.0,
            score: Some(score),
            tracking_error_m: err,
            time_to_reach_s: None,
            reached_fraction: 1.0,
            min_separation_m: None,
        }
    }

    #[test]
    fn quantiles_interpolate_between_order_statistics() {
        assert_eq!(quantile(&[], 0.5), None);
        assert_eq!(quantile(&[3.0], 0.1), Some(3.0));
        assert_eq!(quantile(&[4.0, 1.0, 3.0, 2.0], 0.5), Some(2.5));
        let v: Vec<f64> = (0..=10).map(f64::from).collect();
        assert!((quantile(&v, 0.1).unwrap() - 1.0).abs() < 1e-12);
        assert!((quantile(&[0.0, 10.0], 0.25).unwrap() - 2.5).abs() < 1e-12);
    }

    #[test]
    fn the_summary_counts_wins_over_classical_and_feasible_errors() {
        let rows = vec![
            row("a", "classical", 100.0, 0.5, true, 1.0),
            row("a", "agent", 150.0, 0.9, true, 0.2),
            row("b", "classical", 100.0, 0.8, false, 3.0),
            row("b", "agent", 90.0, 0.7, false, 5.0),
            row("c", "classical", 10.0, 0.1, true, 2.0),
            row("c", "agent", 20.0, 0.3, true, 0.4),
        ];
        let s = summarise(&rows);
        assert_eq!(s.len(), 2);
        let agent = &s[1];
        assert_eq!(agent.policy, "agent");
        assert_eq!(agent.formations, 3);
        assert_eq!(agent.median_s, Some(0.7));
        assert!((agent.above_classical.unwrap() - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(agent.feasible, 2);
        assert!((agent.feasible_tracking_error_m.unwrap() - 0.3).abs() < 1e-12);
        assert!((agent.feasible_median_s.unwrap() - 0.6).abs() < 1e-12);
        assert_eq!(s[0].above_classical, None);
        assert!(markdown(&s).contains("| agent | 3 | 0.700 |"));
    }
}
