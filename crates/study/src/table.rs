//! Table 2 of the paper: min / median / max over trials of the position error at each
//! horizon, for the fitted model and the baseline, and the mean absolute speed errors.

use serde::Serialize;

use crate::protocol::{Outcome, TrialResult};

/// Min, median and max of one column.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Spread {
    /// Smallest value.
    pub min: f64,
    /// Median (mean of the two middle values for an even count).
    pub median: f64,
    /// Largest value.
    pub max: f64,
    /// Mean.
    pub mean: f64,
    /// Number of trials with a value.
    pub n: usize,
}

impl Spread {
    /// The spread of the values, `None` when there are none.
    pub fn of(values: impl Iterator<Item = f64>) -> Option<Spread> {
        let mut v: Vec<f64> = values.collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let n = v.len();
        let median = if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        };
        Some(Spread {
            min: v[0],
            median,
            max: v[n - 1],
            mean: v.iter().sum::<f64>() / n as f64,
            n,
        })
    }
}

/// The table of one set of evaluated trials.
#[derive(Debug, Clone, Serialize)]
pub struct Table2 {
    /// Position horizons (s).
    pub horizons: Vec<f64>,
    /// Speed horizons (s).
    pub speed_horizons: Vec<f64>,
    /// Model position errors per horizon.
    pub model: Vec<Option<Spread>>,
    /// Baseline position errors per horizon.
    pub baseline: Vec<Option<Spread>>,
    /// Model speed errors per speed horizon.
    pub model_speed: Vec<Option<Spread>>,
    /// Baseline speed errors per speed horizon.
    pub baseline_speed: Vec<Option<Spread>>,
    /// Trials evaluated.
    pub evaluated: usize,
    /// Trials skipped, with reasons.
    pub skipped: Vec<(String, String)>,
}

fn column(
    results: &[&TrialResult],
    get: impl Fn(&TrialResult) -> &Vec<Option<f64>>,
    k: usize,
) -> Option<Spread> {
    Spread::of(
        results
            .iter()
            .filter_map(|r| get(r).get(k).copied().flatten()),
    )
}

fn label(h: f64) -> String {
    if (h - h.round()).abs() < 1e-9 {
        format!("{}s", h.round())
    } else {
        format!("{h}s")
    }
}

fn cell(s: &Option<Spread>, f: impl Fn(&Spread) -> f64) -> String {
    s.as_ref()
        .map(|s| format!("{:.3}", f(s)))
        .unwrap_or_else(|| "-".into())
}

impl Table2 {
    /// The table of the outcomes.
    pub fn new(outcomes: &[Outcome], horizons: &[f64], speed_horizons: &[f64]) -> Table2 {
        let results: Vec<&TrialResult> = outcomes
            .iter()
            .filter_map(|o| match o {
                Outcome::Evaluated(r) => Some(r.as_ref()),
                _ => None,
            })
            .collect();
        let skipped = outcomes
            .iter()
            .filter_map(|o| match o {
                Outcome::Skipped { id, reason } => Some((id.clone(), reason.clone())),
                _ => None,
            })
            .collect();
        Table2 {
            horizons: horizons.to_vec(),
            speed_horizons: speed_horizons.to_vec(),
            model: (0..horizons.len())
                .map(|k| column(&results, |r| &r.model, k))
                .collect(),
            baseline: (0..horizons.len())
                .map(|k| column(&results, |r| &r.baseline, k))
                .collect(),
            model_speed: (0..speed_horizons.len())
                .map(|k| column(&results, |r| &r.model_speed, k))
                .collect(),
            baseline_speed: (0..speed_horizons.len())
                .map(|k| column(&results, |r| &r.baseline_speed, k))
                .collect(),
            evaluated: results.len(),
            skipped,
        }
    }

    /// Markdown: the position table in Table 2's layout (rows min / median / max, columns
    /// horizons) with the model and the baseline side by side, then the speed errors.
    pub fn to_markdown(&self) -> String {
        let mut s = String::new();
        let hs: Vec<String> = self.horizons.iter().map(|&h| label(h)).collect();
        s.push_str(&format!(
            "| deviation (m) | {} | | {} |\n",
            hs.iter()
                .map(|h| format!("model {h}"))
                .collect::<Vec<_>>()
                .join(" | "),
            hs.iter()
                .map(|h| format!("baseline {h}"))
                .collect::<Vec<_>>()
                .join(" | ")
        ));
        s.push_str(&format!(
            "|:--|{}--|{}\n",
            "--:|".repeat(hs.len()),
            "--:|".repeat(hs.len())
        ));
        type Get = fn(&Spread) -> f64;
        let rows: [(&str, Get); 3] = [
            ("min", |s| s.min),
            ("median", |s| s.median),
            ("max", |s| s.max),
        ];
        for (name, f) in rows {
            let m: Vec<String> = self.model.iter().map(|c| cell(c, f)).collect();
            let b: Vec<String> = self.baseline.iter().map(|c| cell(c, f)).collect();
            s.push_str(&format!(
                "| {name} | {} | | {} |\n",
                m.join(" | "),
                b.join(" | ")
            ));
        }
        let n: Vec<String> = self
            .model
            .iter()
            .map(|c| c.map(|c| c.n).unwrap_or(0).to_string())
            .collect();
        s.push_str(&format!(
            "| trials | {} | | {} |\n",
            n.join(" | "),
            n.join(" | ")
        ));
        s.push('\n');
        let vs: Vec<String> = self.speed_horizons.iter().map(|&h| label(h)).collect();
        s.push_str(&format!(
            "| speed error (m/s) | {} |\n|:--|{}\n",
            vs.join(" | "),
            "--:|".repeat(vs.len())
        ));
        let line = |name: &str, col: &[Option<Spread>], f: Get| {
            format!(
                "| {name} | {} |\n",
                col.iter()
                    .map(|c| cell(c, f))
                    .collect::<Vec<_>>()
                    .join(" | ")
            )
        };
        s.push_str(&line("model, mean", &self.model_speed, |s| s.mean));
        s.push_str(&line("model, median", &self.model_speed, |s| s.median));
        s.push_str(&line("baseline, mean", &self.baseline_speed, |s| s.mean));
        s.push_str(&line("baseline, median", &self.baseline_speed, |s| {
            s.median
        }));
        s
    }

    /// CSV: `predictor,statistic,<horizon>...` for positions, then `speed_*` rows.
    pub fn to_csv(&self) -> String {
        let mut s = format!(
            "table,predictor,statistic,{}\n",
            self.horizons
                .iter()
                .map(|h| h.to_string())
                .collect::<Vec<_>>()
                .join(",")
        );
        type Get = fn(&Spread) -> f64;
        let stats: [(&str, Get); 4] = [
            ("min", |s| s.min),
            ("median", |s| s.median),
            ("max", |s| s.max),
            ("mean", |s| s.mean),
        ];
        let fmt =
            |c: &Option<Spread>, f: Get| c.as_ref().map(|c| f(c).to_string()).unwrap_or_default();
        for (pred, cols) in [("model", &self.model), ("baseline", &self.baseline)] {
            for (name, f) in stats {
                s.push_str(&format!(
                    "position,{pred},{name},{}\n",
                    cols.iter().map(|c| fmt(c, f)).collect::<Vec<_>>().join(",")
                ));
            }
        }
        s.push_str(&format!(
            "table,predictor,statistic,{}\n",
            self.speed_horizons
                .iter()
                .map(|h| h.to_string())
                .collect::<Vec<_>>()
                .join(",")
        ));
        for (pred, cols) in [
            ("model", &self.model_speed),
            ("baseline", &self.baseline_speed),
        ] {
            for (name, f) in stats {
                s.push_str(&format!(
                    "speed,{pred},{name},{}\n",
                    cols.iter().map(|c| fmt(c, f)).collect::<Vec<_>>().join(",")
                ));
            }
        }
        s
    }
}

/// Per-trial results as CSV: id, preview, A..E, then each model and baseline error.
pub fn trials_csv(outcomes: &[Outcome], horizons: &[f64], speed_horizons: &[f64]) -> String {
    let mut head = vec![
        "id".to_string(),
        "status".into(),
        "preview".into(),
        "A".into(),
        "B".into(),
        "C".into(),
        "D".into(),
        "E".into(),
        "t0".into(),
        "held_out".into(),
    ];
    for p in ["model", "baseline"] {
        head.extend(horizons.iter().map(|h| format!("{p}_{h}s")));
    }
    for p in ["model_speed", "baseline_speed"] {
        head.extend(speed_horizons.iter().map(|h| format!("{p}_{h}s")));
    }
    head.push("note".into());
    let mut s = head.join(",") + "\n";
    let f = |v: &Option<f64>| v.map(|x| format!("{x:.6}")).unwrap_or_default();
    for o in outcomes {
        match o {
            Outcome::Evaluated(r) => {
                let mut row = vec![r.id.clone(), "evaluated".into(), r.preview.to_string()];
                row.extend(r.params.iter().map(|p| format!("{p:.6}")));
                row.push(format!("{:.3}", r.t0));
                row.push(format!("{:.3}", r.held_out));
                for v in r
                    .model
                    .iter()
                    .chain(&r.baseline)
                    .chain(&r.model_speed)
                    .chain(&r.baseline_speed)
                {
                    row.push(f(v));
                }
                row.push(format!(
                    "\"{}\"",
                    r.unidentified.join("; ").replace('"', "'")
                ));
                s.push_str(&(row.join(",") + "\n"));
            }
            Outcome::Skipped { id, reason } => {
                let empty = head.len() - 3;
                s.push_str(&format!(
                    "{id},skipped,{}\"{}\"\n",
                    ",".repeat(empty),
                    reason.replace('"', "'")
                ));
            }
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_of_values() {
        let s = Spread::of([3.0, 1.0, 2.0, 10.0].into_iter()).unwrap();
        assert_eq!(
            (s.min, s.median, s.max, s.mean, s.n),
            (1.0, 2.5, 10.0, 4.0, 4)
        );
        assert!(Spread::of(std::iter::empty()).is_none());
    }
}
