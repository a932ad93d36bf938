//! The `fit.json` format and the parameter quantile table (the paper's Table 1).
//!
//! A fit object holds the weights `"A".."E"` (`"A".."F"` under the `path` model; a number, or `null` when these data do not
//! identify the weight; see `"unidentified"`), `"preview"`, `"obstacle_width"`, `"loglik"`,
//! `"samples"`, `"controls"`, `"kkt_residual"`, `"solver_status"`, `"iterations"`,
//! `"std_err"` (per weight, `null` at a bound or when not identified), `"profile_ci"` (per
//! weight `{"lower", "upper", "unbounded_above"}`, `upper` `null` when unbounded),
//! `"at_bound"` (weights exactly 0), `"unidentified"` (objects with `"weight"`,
//! `"reason"` = `constant` | `runs_to_infinity` | `unbounded_above`, `"message"`,
//! `"value_used"`, `"lower"`), with a bootstrap `"bootstrap"` (per weight `{"lr_quantile",
//! "critical", "percentile": [lo, hi], "replicates"}`, see [`crate::Bootstrap`]; the
//! `"profile_ci"` then uses `critical` instead of the chi-square quantile),
//! `"preview_profile"` and `"width_profile"`
//! (`{"mode", "range", "best", "on_edge", "points": [{"value", "loglik"}]}`). A segmented
//! fit adds `"segments"`: one such object per obstacle with `"segment"`, `"obstacle"` and
//! `"stations"`. A `path` fit adds `"time_gap"` (the road-user term's `tau`, s) and
//! `"time_gap_profile"` (same layout as `"preview_profile"`; mode `fixed` when `tau` was
//! given). A preview search (continuous, or a grid of several values; with intervals) adds
//! `"preview_uncertainty"`: `{"mode", "level", "loglik", "interval": [lo, hi], "open":
//! [lower, upper], "step", "previews", "profile_ci"}` (`"mode"` `grid` | `search`, `"step"`
//! `null` for a grid), the preview's own likelihood-ratio interval and, per weight, the joint
//! (weight, preview) profile interval, which includes the preview's uncertainty (see
//! [`crate::trial::PreviewUncertainty`]); `"interval_notes"` then says in words which
//! intervals include it.

use serde_json::{json, Map, Value};

use crate::estimate::{Estimate, Interval};
use crate::profile1d::{Profile, Search};
use crate::trial::TrialFit;

fn num(v: f64) -> Value {
    if v.is_finite() {
        json!(v)
    } else {
        Value::Null
    }
}

fn interval_json(iv: Option<&Interval>) -> Value {
    match iv {
        Some(iv) => json!({
            "lower": num(iv.lower),
            "upper": iv.upper.map(num).unwrap_or(Value::Null),
            "unbounded_above": iv.unbounded_above,
        }),
        None => Value::Null,
    }
}

/// The fit fields of an [`Estimate`] as a JSON object.
pub fn estimate_json(est: &Estimate) -> Map<String, Value> {
    let mut m = Map::new();
    let mut se = Map::new();
    let mut ci = Map::new();
    let mut at_bound = Vec::new();
    let mut unid = Vec::new();
    for w in &est.weights {
        m.insert(w.name.clone(), w.value.map(num).unwrap_or(Value::Null));
        se.insert(w.name.clone(), w.std_err.map(num).unwrap_or(Value::Null));
        ci.insert(w.name.clone(), interval_json(w.interval.as_ref()));
        if w.at_bound && w.value.is_some() {
            at_bound.push(json!(w.name));
        }
        if let Some(u) = &w.unidentified {
            let mut o = serde_json::to_value(u)
                .expect("serializable")
                .as_object()
                .cloned()
                .unwrap_or_default();
            o.insert(
                "value_used".into(),
                u.value_used.map(num).unwrap_or(Value::Null),
            );
            unid.push(Value::Object(o));
        }
    }
    m.insert("loglik".into(), num(est.loglik));
    m.insert("samples".into(), json!(est.samples));
    m.insert("kkt_residual".into(), num(est.kkt_residual));
    m.insert(
        "solver_status".into(),
        serde_json::to_value(est.status).expect("serializable"),
    );
    m.insert("iterations".into(), json!(est.iterations));
    m.insert("std_err".into(), Value::Object(se));
    if let Some(note) = &est.std_err_note {
        m.insert("std_err_note".into(), json!(note));
    }
    m.insert("profile_ci".into(), Value::Object(ci));
    if est.weights.iter().any(|w| w.bootstrap.is_some()) {
        let mut b = Map::new();
        for w in &est.weights {
            b.insert(
                w.name.clone(),
                match &w.bootstrap {
                    Some(i) => json!({
                        "lr_quantile": num(i.lr_quantile),
                        "critical": num(i.critical),
                        "percentile": [num(i.percentile.0), num(i.percentile.1)],
                        "replicates": i.replicates,
                    }),
                    None => Value::Null,
                },
            );
        }
        m.insert("bootstrap".into(), Value::Object(b));
    }
    m.insert("at_bound".into(), Value::Array(at_bound));
    m.insert("unidentified".into(), Value::Array(unid));
    m
}

fn mode_name(s: &Search) -> &'static str {
    match s {
        Search::Fixed(_) => "fixed",
        Search::Grid(_) => "grid",
        Search::Continuous { .. } => "search",
    }
}

/// A profile as JSON.
pub fn profile_json(p: &Profile<()>, search: &Search) -> Value {
    json!({
        "mode": mode_name(search),
        "range": [p.range.0, p.range.1],
        "best": p.best,
        "on_edge": p.on_edge,
        "points": p.points.iter().map(|q| json!({"value": q.value, "loglik": num(q.loglik)})).collect::<Vec<_>>(),
    })
}

/// The full fit object of a trial fit.
pub fn trial_json(t: &TrialFit, preview: &Search, width: Option<&Search>) -> Map<String, Value> {
    let mut m = estimate_json(&t.estimate);
    m.insert("preview".into(), json!(t.preview));
    m.insert("obstacle_width".into(), json!(t.width));
    m.insert("controls".into(), json!(t.controls));
    m.insert(
        "preview_profile".into(),
        profile_json(&t.preview_profile, preview),
    );
    if let (Some(p), Some(s)) = (&t.width_profile, width) {
        m.insert("width_profile".into(), profile_json(p, s));
    }
    if let Some(u) = &t.preview_uncertainty {
        let mut ci = Map::new();
        for (w, iv) in t.estimate.weights.iter().zip(&u.weights) {
            ci.insert(w.name.clone(), interval_json(iv.as_ref()));
        }
        m.insert(
            "preview_uncertainty".into(),
            json!({
                "mode": mode_name(preview),
                "level": u.level,
                "loglik": num(u.loglik),
                "interval": [u.interval.0, u.interval.1],
                "open": [u.open.0, u.open.1],
                "step": u.step,
                "previews": u.previews,
                "profile_ci": ci,
            }),
        );
        m.insert(
            "interval_notes".into(),
            json!({
                "profile_ci": "at the chosen preview time, taken as known: does not include the preview's uncertainty",
                "std_err": "at the chosen preview time, taken as known: does not include the preview's uncertainty",
                "bootstrap": "replicates refit at the chosen preview time: does not include the preview's uncertainty",
                "preview_uncertainty.interval": "the preview time's own likelihood-ratio interval",
                "preview_uncertainty.profile_ci": "joint profile likelihood over the weights and the preview time: includes the preview's uncertainty",
            }),
        );
    }
    if let Some(tg) = &t.time_gap {
        m.insert("time_gap".into(), json!(tg.value));
        m.insert(
            "time_gap_profile".into(),
            profile_json(&tg.profile, &tg.search),
        );
    }
    m
}

const FILE_WEIGHTS: [&str; 6] = ["A", "B", "C", "D", "E", "F"];

/// Parses the text of a `fit.json` (named `path` in errors), as `riskfield params-table`
/// reads it: a UTF-8 byte-order mark is skipped; the value must be an object with `"A".."E"`
/// fields, `"segments"` or `"vehicles"`, and every weight of the fit and of its segments `null` or a
/// finite number >= 0 (what `riskfield fit` writes). Errors name the file and the line.
pub fn parse_fit_file(text: &str, path: &std::path::Path) -> Result<Value, crate::FitError> {
    use crate::FitError;
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let v: Value = serde_json::from_str(text).map_err(|e| FitError::Data {
        path: path.into(),
        line: e.line(),
        what: format!("not JSON: {e}"),
    })?;
    riskfield_model::json::check_unique_keys(text).map_err(|(line, what)| FitError::Data {
        path: path.into(),
        line,
        what,
    })?;
    if !v.is_object()
        || FILE_WEIGHTS[..5].iter().all(|n| v.get(*n).is_none())
            && v.get("segments").is_none()
            && v.get("vehicles").is_none()
    {
        return Err(FitError::File {
            path: path.into(),
            what: "not a fit file (no \"A\"..\"E\" fields)".into(),
        });
    }
    // A segmented fit's segments, and a pooled CommonRoad/NGSIM fit's vehicles.
    let segments: Vec<&Value> = ["segments", "vehicles"]
        .iter()
        .flat_map(|k| {
            v.get(*k)
                .and_then(Value::as_array)
                .map(|s| s.iter().collect::<Vec<_>>())
                .unwrap_or_default()
        })
        .collect();
    for (k, o) in std::iter::once(&v).chain(segments).enumerate() {
        for name in FILE_WEIGHTS {
            let ok = match o.get(name) {
                None | Some(Value::Null) => true,
                Some(x) => x.as_f64().is_some_and(|w| w.is_finite() && w >= 0.0),
            };
            if !ok {
                let at = if k == 0 {
                    String::new()
                } else {
                    format!("segment {}: ", k - 1)
                };
                // The line of the offending entry: the first `"A": value` with this value.
                let (key, val) = (format!("\"{name}\""), o[name].to_string());
                let line = text
                    .match_indices(&key)
                    .find(|(i, _)| {
                        text[i + key.len()..]
                            .trim_start()
                            .strip_prefix(':')
                            .is_some_and(|r| r.trim_start().starts_with(&val))
                    })
                    .map_or(1, |(i, _)| 1 + text[..i].matches('\n').count());
                return Err(FitError::Data {
                    path: path.into(),
                    line,
                    what: format!(
                        "{at}weight {name} = {}: a weight must be a finite number >= 0 (or null)",
                        o[name]
                    ),
                });
            }
        }
    }
    Ok(v)
}

/// The weight names a fit file carries: `A..E`, plus `F` when any fit in `v` (or one of
/// its segments) has an `"F"` field (a `path` fit).
pub fn weight_names_in(v: &Value) -> Vec<&'static str> {
    let has_f = |o: &Value| o.get("F").is_some();
    let seg_f = ["segments", "vehicles"].iter().any(|k| {
        v.get(*k)
            .and_then(Value::as_array)
            .is_some_and(|s| s.iter().any(has_f))
    });
    if has_f(v) || seg_f {
        vec!["A", "B", "C", "D", "E", "F"]
    } else {
        vec!["A", "B", "C", "D", "E"]
    }
}

/// Parameter values of one fit read back from JSON: `None` for `null` or missing.
pub type FitValues = Vec<Option<f64>>;

/// The fits in a `fit.json` value: its segments (or, in a pooled CommonRoad fit, its
/// vehicles' own fits, those that were fitted) when it has any and `segments` is true, else
/// the object itself.
pub fn fits_in(v: &Value, names: &[&str], segments: bool) -> Vec<FitValues> {
    let one = |o: &Value| {
        names
            .iter()
            .map(|n| o.get(*n).and_then(Value::as_f64))
            .collect::<FitValues>()
    };
    if let Some(vs) = v.get("vehicles").and_then(Value::as_array) {
        let fitted: Vec<&Value> = vs.iter().filter(|o| o.get("error").is_none()).collect();
        if segments && !fitted.is_empty() {
            return fitted.into_iter().map(one).collect();
        }
    }
    match v.get("segments").and_then(Value::as_array) {
        Some(segs) if segments && !segs.is_empty() => segs.iter().map(one).collect(),
        _ => vec![one(v)],
    }
}

/// Linear-interpolation quantile of sorted data (numpy's default), `q` in [0, 1].
pub fn quantile(sorted: &[f64], q: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let h = (sorted.len() - 1) as f64 * q;
    let lo = h.floor() as usize;
    let hi = h.ceil() as usize;
    Some(sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo]))
}

/// Quantiles of each parameter over many fits.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamsTable {
    /// Parameter names (columns).
    pub names: Vec<String>,
    /// Quantile levels (rows), e.g. 0.05, 0.5, 0.95.
    pub levels: Vec<f64>,
    /// `values[row][col]`: quantile over the identified fits; `None` if there are none.
    pub values: Vec<Vec<Option<f64>>>,
    /// Fits in which each parameter was identified.
    pub identified: Vec<usize>,
    /// Total fits.
    pub fits: usize,
}

impl ParamsTable {
    /// The table of `fits` (one value list per fit, `None` = not identified).
    pub fn new(names: &[&str], fits: &[FitValues], levels: &[f64]) -> Self {
        let mut cols: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
        for f in fits {
            for (c, v) in f.iter().enumerate() {
                if let Some(x) = v {
                    cols[c].push(*x);
                }
            }
        }
        for c in cols.iter_mut() {
            c.sort_by(f64::total_cmp);
        }
        ParamsTable {
            names: names.iter().map(|s| s.to_string()).collect(),
            levels: levels.to_vec(),
            values: levels
                .iter()
                .map(|&q| cols.iter().map(|c| quantile(c, q)).collect())
                .collect(),
            identified: cols.iter().map(Vec::len).collect(),
            fits: fits.len(),
        }
    }

    fn level_label(q: f64) -> String {
        let p = q * 100.0;
        if (p - p.round()).abs() < 1e-9 {
            format!("{}%", p.round())
        } else {
            format!("{p}%")
        }
    }

    /// Markdown in the layout of the paper's Table 1, with a last row counting the fits in
    /// which each parameter was identified.
    pub fn to_markdown(&self) -> String {
        let mut s = String::new();
        s.push_str("| Quantile |");
        for n in &self.names {
            s.push_str(&format!(" {n} |"));
        }
        s.push_str("\n|:--|");
        for _ in &self.names {
            s.push_str("--:|");
        }
        s.push('\n');
        for (r, &q) in self.levels.iter().enumerate() {
            s.push_str(&format!("| {} |", Self::level_label(q)));
            for v in &self.values[r] {
                match v {
                    Some(x) => s.push_str(&format!(" {x:.3} |")),
                    None => s.push_str(" - |"),
                }
            }
            s.push('\n');
        }
        s.push_str("| identified |");
        for &n in &self.identified {
            s.push_str(&format!(" {n}/{} |", self.fits));
        }
        s.push('\n');
        s
    }

    /// CSV: `quantile,A,B,...`, one row per level, then an `identified` row; empty cells
    /// where no fit identified the parameter.
    pub fn to_csv(&self) -> String {
        let mut s = format!("quantile,{}\n", self.names.join(","));
        for (r, &q) in self.levels.iter().enumerate() {
            let cells: Vec<String> = self.values[r]
                .iter()
                .map(|v| v.map(|x| format!("{x}")).unwrap_or_default())
                .collect();
            s.push_str(&format!("{q},{}\n", cells.join(",")));
        }
        let counts: Vec<String> = self.identified.iter().map(|n| n.to_string()).collect();
        s.push_str(&format!("identified,{}\n", counts.join(",")));
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_interpolate_like_numpy() {
        let d = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(quantile(&d, 0.5), Some(2.5));
        assert_eq!(quantile(&d, 0.0), Some(1.0));
        assert_eq!(quantile(&d, 1.0), Some(4.0));
        assert!((quantile(&d, 0.05).unwrap() - 1.15).abs() < 1e-12);
        assert_eq!(quantile(&[], 0.5), None);
    }

    #[test]
    fn table_layout() {
        let fits = vec![vec![Some(1.0), None], vec![Some(3.0), Some(5.0)]];
        let t = ParamsTable::new(&["A", "B"], &fits, &[0.05, 0.5, 0.95]);
        let md = t.to_markdown();
        assert!(md.contains("| 50% | 2.000 | 5.000 |"), "{md}");
        assert!(md.contains("| identified | 2/2 | 1/2 |"), "{md}");
        let csv = t.to_csv();
        assert!(csv.starts_with("quantile,A,B\n0.05,1.1,5\n"), "{csv}");
        let v = json!({"A": 1.0, "B": null, "segments": [{"A": 2.0, "B": 3.0}, {"A": 4.0}]});
        assert_eq!(
            fits_in(&v, &["A", "B"], true),
            vec![vec![Some(2.0), Some(3.0)], vec![Some(4.0), None]]
        );
        assert_eq!(fits_in(&v, &["A", "B"], false), vec![vec![Some(1.0), None]]);
    }
}
