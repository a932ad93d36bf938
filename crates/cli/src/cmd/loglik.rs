//! `riskfield loglik`: the log-likelihood of a driving log under given weights.

use super::common::{parse_seconds, ModelArgs};
use anyhow::{bail, Result};
use riskfield_model::{read_log, Model, Scene, Workspace};
use std::path::PathBuf;

/// Options of `riskfield loglik`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    model: ModelArgs,
    /// Driving log (CSV with t,x,y,v,psi and optionally u1,u2).
    #[arg(long)]
    log: PathBuf,
    /// Weights A,B,C,D,E (A..F under --risk path).
    #[arg(long, value_name = "A,B,C,D,E[,F]")]
    params: String,
    /// Preview time delta_p (s).
    #[arg(long, value_parser = parse_seconds)]
    preview: f64,
}

/// Sum over rows of log P(u_i | x_i), each u_i snapped to the nearest grid control.
///
/// Rows whose control is recorded count, the last row included. A log without `u1,u2` is
/// rejected here: deriving controls from the states is the fitting command's job.
pub fn run(a: Args) -> Result<()> {
    let weights = a.model.weights(&a.params)?;
    let rows = read_log(&a.log)?;
    if rows.iter().any(|r| r.control.is_none()) {
        bail!(
            "{}: the log has no u1,u2 columns; `riskfield loglik` needs the applied controls",
            a.log.display()
        );
    }
    let others = a.model.others()?;
    let model = Model::from_field(a.model.field(a.preview)?, weights)?;
    let mut ws = Workspace::default();
    let mut scene = Scene::new();
    let mut ll = 0.0;
    for (i, r) in rows.iter().enumerate() {
        if let Some(o) = &others {
            o.scene_at(r.t, None, &mut scene);
        }
        let j = model.field().grid().nearest(r.control.expect("checked"));
        let lp = model.decide_in(&r.state, &scene, &mut ws).log_probs()[j];
        if !lp.is_finite() {
            // JSON has no NaN or infinity: say which row and why instead of printing null.
            // Line i + 2: after the header, one row per line, as read_log requires.
            let why = if lp == f64::NEG_INFINITY {
                "the recorded control has probability 0 under these weights"
            } else {
                "a state or weight is too large for the model's arithmetic"
            };
            let s = &r.state;
            let n = |v: f64| {
                if v.abs() >= 1e15 {
                    format!("{v:e}")
                } else {
                    format!("{v}")
                }
            };
            bail!(
                "{}:{}: log P(u | x) = {lp} at t = {} (x = {}, y = {}, v = {}, psi = {}, --params {}): {why}",
                a.log.display(),
                i + 2,
                n(r.t),
                n(s.x),
                n(s.y),
                n(s.v),
                n(s.psi),
                a.params
            );
        }
        ll += lp;
    }
    if !ll.is_finite() {
        bail!(
            "{}: the log-likelihood {ll} is not finite (the sum over rows overflowed)",
            a.log.display()
        );
    }
    println!(
        "{}",
        serde_json::json!({ "loglik": ll, "samples": rows.len() })
    );
    Ok(())
}
