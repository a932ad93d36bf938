//! `riskfield sumo run`: risk-field egos through a scenario (and `--ego-share`, `--gui`).

use super::*;

#[derive(Debug, clap::Args)]
pub(super) struct RunArgs {
    #[command(flatten)]
    batch: BatchArgs,
    /// One driver's weights: A,B,C,D,E,F under --risk path, A,B,C,D,E under --risk paper.
    #[arg(
        long,
        value_name = "A,B,C,D,E[,F]",
        conflicts_with = "drivers",
        required_unless_present = "drivers"
    )]
    params: Option<String>,
    /// Drivers: CSV with columns A,B,C,D,E (optional id) or a fit JSON.
    #[arg(long, value_name = "FILE")]
    drivers: Option<PathBuf>,
    /// Do not keep SUMO's FCD output (kept by default for `sumo run`).
    #[arg(long, conflicts_with = "fcd")]
    no_fcd: bool,
    /// Egos do not perceive each other (the same as --blind-egos).
    #[arg(long)]
    independent: bool,
    /// Share (0..1) of the vehicles of the --vtype's flows on the ego route that become egos,
    /// picked from a stream seeded by --seed and taken over as SUMO inserts them; they take
    /// --params, or the --drivers rows in turn. All of them drive in one SUMO run.
    #[arg(long, value_name = "P", value_parser = share)]
    ego_share: Option<f64>,
    /// With --ego-share: only vehicles the flows insert before this time (s) can be picked.
    #[arg(long, value_name = "SECONDS", requires = "ego_share", value_parser = positive)]
    share_until: Option<f64>,
    /// Watch the run: `sumo-gui` (through TraCI) instead of libsumo, egos in magenta, the
    /// scenario's drawings shown. Every result is the same as without it. Needs a display
    /// (`xvfb-run -a riskfield ...` on a machine without one).
    #[arg(long)]
    gui: bool,
}

fn share(s: &str) -> Result<f64, String> {
    let v = non_negative(s)?;
    if v > 1.0 {
        return Err(format!("{s} must be between 0 and 1"));
    }
    Ok(v)
}

/// Fails with one line when `sumo-gui` cannot open a window.
pub(super) fn check_gui() -> Result<()> {
    if std::env::var_os("DISPLAY").is_none() && std::env::var_os("WAYLAND_DISPLAY").is_none() {
        bail!("--gui: no display (DISPLAY is not set); on a machine without one run it under a virtual X server: xvfb-run -a riskfield sumo run --gui ...");
    }
    which("sumo-gui")
        .map(|_| ())
        .context("--gui: sumo-gui is not on PATH (apt-get install -y --no-install-recommends sumo)")
}

fn which(name: &str) -> Option<PathBuf> {
    std::env::var_os("PATH").and_then(|paths| {
        std::env::split_paths(&paths)
            .map(|d| d.join(name))
            .find(|p| p.is_file())
    })
}

pub(super) fn run_cmd(a: RunArgs) -> Result<()> {
    if a.gui {
        check_gui()?;
    }
    let p = prepare(&a.batch)?;
    let names = a.batch.risk.kind().weight_names();
    let rows = match (&a.params, &a.drivers) {
        (Some(params), _) => {
            let w = Weights::parse(params, names).map_err(|e| {
                anyhow::anyhow!(
                    "--params: {e} (--risk {} takes {})",
                    a.batch.risk.kind().name(),
                    names.join(",")
                )
            })?;
            vec![(Some("d00000".to_string()), w.as_slice().to_vec())]
        }
        (None, Some(file)) => read_param_rows(file)?,
        (None, None) => bail!("give --params {} or --drivers FILE", names.join(",")),
    };
    check_weight_count(&rows, a.batch.risk, a.drivers.as_deref())?;
    let term = term_of(a.batch.obstacle_term);
    let mut b = a.batch.clone();
    b.fcd = !a.no_fcd;
    b.blind_egos |= a.independent;
    if let Some(p_share) = a.ego_share {
        // Vehicles of the scenario's flows become the egos.
        let route = &b.route_ids()[0];
        let all = riskfield_cosim::share::flow_vehicles(
            &p.cfg,
            &b.vtype,
            route,
            a.share_until.unwrap_or(f64::INFINITY),
        )?;
        if all.is_empty() {
            bail!("--ego-share: no flow of vType '{}' on route '{route}' in {} (give the flows' vType with --vtype)", b.vtype, p.cfg.display());
        }
        let picked = riskfield_cosim::share::pick(&all, p_share, b.seed);
        if picked.is_empty() {
            bail!("--ego-share {p_share}: none of the {} vehicles of vType '{}' was picked with --seed {}", all.len(), b.vtype, b.seed);
        }
        eprintln!(
            "--ego-share {p_share}: {} of {} '{}' vehicles become egos",
            picked.len(),
            all.len(),
            b.vtype
        );
        let drivers: Vec<DriverSpec> = picked
            .iter()
            .enumerate()
            .map(|(k, v)| DriverSpec {
                id: v.id.clone(),
                params: rows[k % rows.len()].1.clone(),
                seed: mix_seed(b.seed, k as u64),
                speed_factor: None,
            })
            .collect();
        check_ids(&drivers)?;
        b.egos_per_run = Some(drivers.len() as u64);
        let mut jobs = plan(&b, &p, Driving::Riskfield, term, &drivers);
        for j in &mut jobs {
            j.ego.depart.taken_over = picked.iter().map(|v| v.depart).collect();
            j.sumo.gui = a.gui;
        }
        execute(&p.out, &jobs, a.batch.jobs, "sumo run")?;
        return Ok(());
    }
    let drivers = drivers_from(&rows, a.batch.seed);
    check_ids(&drivers)?;
    // Each driver in its own traffic world, as in `population` (one driver: slot 0, seed
    // mix(seed, 0), as ever). The --ego-share run above is one world by itself: its egos
    // depart as SUMO inserts the vehicles they take over.
    let mut jobs = plan_in_worlds(&b, &p, Driving::Riskfield, term, &drivers);
    for j in &mut jobs {
        j.sumo.gui = a.gui;
    }
    execute(&p.out, &jobs, a.batch.jobs, "sumo run")?;
    Ok(())
}

fn check_ids(drivers: &[DriverSpec]) -> Result<()> {
    let mut seen = std::collections::HashSet::new();
    for d in drivers {
        if let Err(m) = riskfield_cosim::population::check_driver_id(&d.id) {
            bail!("{m}");
        }
        if !seen.insert(&d.id) {
            bail!("driver id {:?} appears twice", d.id);
        }
    }
    Ok(())
}
