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
        bail!("{}: the log has no u1,u2 columns; `riskfield loglik` needs the applied controls", a.log.display());
    }
    let others = a.model.others()?;
    let model = Model::from_field(a.model.field(a.preview)?, weights)?;
    let mut ws = Workspace::default();
    let mut scene = Scene::new();
    let mut ll = 0.0;
    for r in &rows {
        if let Some(o) = &others {
            o.scene_at(r.t, None, &mut scene);
        }
        let j = model.field().grid().nearest(r.control.expect("checked"));
        ll += model.decide_in(&r.state, &scene, &mut ws).log_probs()[j];
    }
    println!("{}", serde_json::json!({ "loglik": ll, "samples": rows.len() }));
    Ok(())
}
