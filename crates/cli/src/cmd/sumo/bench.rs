//! `riskfield sumo bench`: the cost per ego-step, split between the decision, the bridge and SUMO.

use super::*;

#[derive(Debug, clap::Args)]
pub(super) struct BenchArgs {
    /// Scenario folder.
    #[arg(long)]
    scenario: PathBuf,
    /// Ego counts to time, one SUMO run each.
    #[arg(long, value_delimiter = ',', default_value = "1,10,100", value_parser = clap::value_parser!(u64).range(1..=10_000).map(|n| n as usize))]
    egos: Vec<usize>,
    /// Simulated seconds per run.
    #[arg(long, default_value_t = 60.0, value_parser = crate::cmd::common::parse_seconds)]
    seconds: f64,
    /// Seconds between departures.
    #[arg(long, default_value_t = 0.5, value_parser = crate::cmd::common::parse_seconds)]
    spacing: f64,
    /// Runs per configuration (riskfield and sl2015 alternate); medians and ranges are
    /// reported (the machine is shared).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..=1_000).map(|n| n as usize))]
    repeat: usize,
    /// Risk model of the timed egos: `paper` (the paper's median weights) or `path` (the
    /// `human` population's median driver, perceiving SUMO's traffic and each other).
    #[arg(long, value_enum, default_value_t = RiskArg::Paper)]
    risk: RiskArg,
    /// Perception modes to time side by side (`bulk`, `context`, or both: `bulk,context`);
    /// their risk-field runs alternate with the SL2015 runs (which use the first mode).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "bulk",
        value_name = "MODE,..."
    )]
    perception: Vec<PerceptionMode>,
    /// SUMO's `--scale`: the scenario's own traffic multiplied by this factor (the egos are
    /// not scaled).
    #[arg(long, value_parser = positive)]
    scale: Option<f64>,
    /// Sublane settings to time side by side (`auto`, `none`, a resolution in m; e.g.
    /// `none,0.3`): each configuration runs under each, so SUMO's own step cost with and
    /// without sublanes is measured in one bench.
    #[arg(long, value_delimiter = ',', default_value = "auto", value_name = "auto|none|X,...", value_parser = parse_lateral)]
    lateral_resolution: Vec<LateralArg>,
    /// Output folder.
    #[arg(long, default_value = "out/bench")]
    out: PathBuf,
}

/// A sublane setting as a bench label.
fn lateral_label(l: LateralArg) -> String {
    match l {
        LateralArg::Auto => "auto".into(),
        LateralArg::None => "no sublane".into(),
        LateralArg::Resolution(r) => format!("sublane {r} m"),
    }
}

/// The costs of one benchmark run per vehicle-step (µs), split the way issue 4's goal is
/// stated: our decision and bridge overhead, and SUMO's own work (inside `moveToXY` /
/// `setSpeed`, inside the subscription reads, and its `simulationStep`).
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct StepCosts {
    /// Vehicle-steps per second of wall clock (start to close).
    pub vehicle_steps_per_sec: f64,
    /// Deciding (features, policy, draw, propagation; wall clock with rayon).
    pub decision: f64,
    /// The bridge's own overhead: Python loops and pyo3 marshalling, everything in the bridge
    /// calls that is not inside a libsumo call.
    pub bridge_own: f64,
    /// Inside libsumo's `moveToXY` + `setSpeed` (SUMO's map matching).
    pub sumo_place: f64,
    /// Inside libsumo's subscription read.
    pub sumo_read: f64,
    /// Inside SUMO's `simulationStep` (and close), per vehicle-step.
    pub sumo_step: f64,
    /// Measuring the egos (metrics, frame conversions, placement checks).
    pub metrics: f64,
}

impl StepCosts {
    /// Per vehicle-step figures of a run's timing.
    pub fn of(t: &RunTiming) -> Self {
        let vs = t.vehicle_steps.max(1) as f64;
        let us = |secs: f64| 1e6 * secs / vs;
        Self {
            vehicle_steps_per_sec: vs / t.total_secs.max(1e-12),
            decision: us(t.decision_secs),
            bridge_own: us((t.bridge_secs - t.sumo_in_bridge_secs).max(0.0)),
            sumo_place: us(t.sumo_in_place_secs),
            sumo_read: us(t.sumo_in_bridge_secs - t.sumo_in_place_secs),
            sumo_step: us(t.sumo_secs),
            metrics: us(t.metrics_secs),
        }
    }

    /// What the vehicle costs SUMO: its step share plus SUMO's work inside the bridge calls.
    pub fn sumo_total(&self) -> f64 {
        self.sumo_step + self.sumo_place + self.sumo_read
    }

    /// Our own cost: decision plus the bridge's overhead.
    pub fn ours(&self) -> f64 {
        self.decision + self.bridge_own
    }
}

/// Median and range of one figure over repeated runs.
fn spread(runs: &[StepCosts], f: impl Fn(&StepCosts) -> f64) -> (f64, f64, f64) {
    let mut v: Vec<f64> = runs.iter().map(f).collect();
    v.sort_by(f64::total_cmp);
    let median = riskfield_fit::report::quantile(&v, 0.5).unwrap_or(f64::NAN);
    (median, v[0], v[v.len() - 1])
}

fn cell(runs: &[StepCosts], f: impl Fn(&StepCosts) -> f64, digits: usize) -> String {
    let (m, lo, hi) = spread(runs, f);
    if runs.len() == 1 {
        format!("{m:.digits$}")
    } else {
        format!("{m:.digits$} ({lo:.digits$}-{hi:.digits$})")
    }
}

/// The timed runs of one ego count: each risk-field perception mode's runs (`riskfield`, or
/// `riskfield <mode>` when several modes are timed), then SL2015's.
pub type BenchRows = Vec<(String, Vec<StepCosts>)>;

/// The report of `sumo bench`: a table per vehicle-step (medians, ranges over the repeats in
/// brackets) and one line per clause of the goal. The last row of each ego count is SL2015's.
pub fn bench_report(results: &[(usize, BenchRows)]) -> String {
    let mut out = String::from(
        "Per vehicle-step, us: median (min-max) over the repeats; riskfield and sl2015 runs alternate.\n\n\
         | vehicles | driver | vehicle-steps/s | wall per vehicle-step | decision | bridge own (Python, pyo3) | SUMO in moveToXY + setSpeed | SUMO in reads | SUMO step | SUMO total | decision + bridge own | metrics |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for (n, rows) in results {
        for (name, runs) in rows {
            out += &format!(
                "| {n} | {name} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
                cell(runs, |c| c.vehicle_steps_per_sec, 0),
                cell(runs, |c| 1e6 / c.vehicle_steps_per_sec.max(1e-12), 2),
                cell(runs, |c| c.decision, 2),
                cell(runs, |c| c.bridge_own, 2),
                cell(runs, |c| c.sumo_place, 2),
                cell(runs, |c| c.sumo_read, 2),
                cell(runs, |c| c.sumo_step, 2),
                cell(runs, StepCosts::sumo_total, 2),
                cell(runs, StepCosts::ours, 2),
                cell(runs, |c| c.metrics, 2),
            );
        }
    }
    out += "\nGoal (issue 4), medians:\n";
    for (n, rows) in results {
        let med = |runs: &[StepCosts], f: fn(&StepCosts) -> f64| spread(runs, f).0;
        let Some(((_, sl), ours_rows)) = rows.split_last() else {
            continue;
        };
        for (name, rf) in ours_rows {
            let who = if ours_rows.len() > 1 {
                format!("{n} egos ({name})")
            } else {
                format!("{n} egos")
            };
            let (ego, veh) = (
                med(rf, StepCosts::sumo_total),
                med(sl, StepCosts::sumo_total),
            );
            let ours = med(rf, StepCosts::ours);
            out += &format!(
                "- {who}: an ego costs SUMO {ego:.1} us per step (step {:.1} + moveToXY/setSpeed {:.1} + reads {:.1}), an SL2015 vehicle {veh:.1} us (step {:.1} + reads {:.1}): {:.2}x, {}\n",
                med(rf, |c| c.sumo_step),
                med(rf, |c| c.sumo_place),
                med(rf, |c| c.sumo_read),
                med(sl, |c| c.sumo_step),
                med(sl, |c| c.sumo_read),
                ego / veh.max(1e-12),
                if ego <= veh { "met" } else { "not met" },
            );
            out += &format!(
                "- {who}: decision + bridge overhead {ours:.1} us per ego-step (decision {:.1} + bridge {:.1}; goal 15 us): {}\n",
                med(rf, |c| c.decision),
                med(rf, |c| c.bridge_own),
                if ours <= 15.0 { "met" } else { "not met" },
            );
        }
    }
    out
}

pub(super) fn bench(a: BenchArgs) -> Result<()> {
    let modes = if a.perception.is_empty() {
        vec![PerceptionMode::default()]
    } else {
        a.perception.clone()
    };
    let b = BatchArgs {
        scenario: a.scenario.clone(),
        preview: 1.2,
        obstacle_term: ObstacleTermArg::Paper,
        risk: a.risk,
        time_gap: 1.0,
        lane_choice: Switch::On,
        emergency_braking: Switch::On,
        blind_egos: a.risk != RiskArg::Path,
        seed: 1,
        jobs: 1,
        egos_per_run: None,
        spacing: a.spacing,
        max_time: a.seconds,
        fcd: false,
        ssm: false,
        fcd_all: false,
        car_length: None,
        car_width: None,
        load_state: None,
        routes: Vec::new(),
        vtype: "ego".into(),
        depart: 0.0,
        depart_lane: 0,
        depart_pos: 5.0,
        target_speed: None,
        perception: modes[0],
        lateral_resolution: LateralArg::Auto,
        collision_action: CollisionArg::Auto,
        no_sumo_warnings: true,
        out: a.out.clone(),
    };
    let p = prepare(&b)?;
    let median = match a.risk {
        RiskArg::Paper => riskfield_model::RiskParams::paper_median()
            .as_array()
            .to_vec(),
        RiskArg::Path => riskfield_cosim::population::human_median().to_vec(),
    };
    // The timed drivers: risk-field egos under each perception mode, then SL2015 vehicles.
    let mut drivers_of: Vec<(String, &str, Driving, PerceptionMode)> = modes
        .iter()
        .map(|&m| {
            let label = if modes.len() > 1 {
                format!("riskfield {}", m.name())
            } else {
                "riskfield".to_owned()
            };
            (label, "riskfield", Driving::Riskfield, m)
        })
        .collect();
    drivers_of.push((
        "sl2015".into(),
        "sl2015",
        Driving::builtin(BuiltinModel::Sl2015),
        modes[0],
    ));
    // Each configuration under each sublane setting.
    let lats = if a.lateral_resolution.is_empty() {
        vec![LateralArg::Auto]
    } else {
        a.lateral_resolution.clone()
    };
    let mut slots: Vec<(String, &str, Driving, PerceptionMode, Lateral)> = Vec::new();
    for &l in &lats {
        let (lat, _) = resolve_lateral(l, p.config_lateral, p.obstacles);
        for (label, name, d, m) in &drivers_of {
            let label = if lats.len() > 1 {
                format!("{label}, {}", lateral_label(l))
            } else {
                label.clone()
            };
            slots.push((label, *name, d.clone(), *m, lat));
        }
    }
    let drivers_of = slots;
    let mut results = Vec::new();
    let mut all = Vec::new();
    for &n in &a.egos {
        let mut per: Vec<Vec<StepCosts>> = vec![Vec::new(); drivers_of.len()];
        // Alternate the drivers run by run, so that all of them see the same machine load.
        for k in 0..a.repeat.max(1) {
            for (slot, (label, name, driving, mode, lat)) in drivers_of.iter().enumerate() {
                let rows: Vec<ParamRow> = (0..n)
                    .map(|i| (Some(format!("{name}-{n}-{i}")), median.clone()))
                    .collect();
                let drivers = drivers_from(&rows, 1);
                let bb = BatchArgs {
                    egos_per_run: Some(n.max(1) as u64),
                    perception: *mode,
                    ..b.clone()
                };
                let mut jobs = plan(&bb, &p, driving.clone(), ObstacleChoice::Paper, &drivers);
                for j in &mut jobs {
                    j.sumo.scale = a.scale;
                    j.sumo.lateral_resolution = *lat;
                }
                let slug: String = label
                    .chars()
                    .map(|c| {
                        if c.is_ascii_alphanumeric() || c == '.' {
                            c
                        } else {
                            '-'
                        }
                    })
                    .collect();
                let out = p.out.join(format!("{slug}-{n}-{k}"));
                let _ = std::fs::remove_dir_all(&out);
                execute_quiet(&out, &jobs)?;
                let t: RunTiming = serde_json::from_str(&std::fs::read_to_string(
                    out.join("runs").join(&jobs[0].run).join("timing.json"),
                )?)?;
                let c = StepCosts::of(&t);
                all.push(serde_json::json!({ "vehicles": n, "driver": name, "perception": mode.name(), "lateral_resolution": lat, "repeat": k, "timing": t, "per_vehicle_step_us": c }));
                per[slot].push(c);
            }
        }
        results.push((
            n,
            drivers_of
                .iter()
                .map(|d| d.0.clone())
                .zip(per)
                .collect::<BenchRows>(),
        ));
    }
    let report = bench_report(&results);
    print!("{report}");
    std::fs::write(p.out.join("bench.md"), &report)
        .with_context(|| format!("{}: cannot write", p.out.display()))?;
    let json = serde_json::to_string_pretty(&all).context("serialising the bench runs")? + "\n";
    std::fs::write(p.out.join("bench.json"), json)
        .with_context(|| format!("{}: cannot write", p.out.display()))?;
    Ok(())
}

fn execute_quiet(out: &Path, jobs: &[Job]) -> Result<Vec<DriverResult>> {
    let worker = WorkerCommand {
        exe: std::env::current_exe().context("finding the riskfield executable")?,
        args: vec!["sumo".into(), "worker".into()],
        env: vec![],
    };
    let r = batch::run_batch(out, jobs, &worker, 1, |_| {})?;
    if let Some(e) = r.iter().find_map(|r| r.error.clone()) {
        bail!("benchmark run failed: {e}");
    }
    Ok(r)
}
