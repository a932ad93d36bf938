//! `riskfield sumo compare`: the models side by side (`compare.md`, `compare.csv`, `compare.png`).

use super::*;

#[derive(Debug, clap::Args)]
pub(super) struct CompareArgs {
    #[command(flatten)]
    batch: BatchArgs,
    /// Models: riskfield (with --risk and --obstacle-term), riskfield-paper,
    /// riskfield-footprint, riskfield-path, krauss, idm, sl2015.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "riskfield-paper,riskfield-path,krauss,idm,sl2015"
    )]
    models: Vec<String>,
    /// Drivers per model.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..=1_000_000).map(|n| n as usize))]
    drivers: usize,
    /// Risk-field parameters: by default `paper` (Table 1) for the paper's model and `human`
    /// for `path`; or a CSV / fit JSON file for both.
    #[arg(long)]
    distribution: Option<String>,
}

pub(super) fn compare(mut a: CompareArgs) -> Result<()> {
    // Every model is measured with SUMO's SSM device too.
    a.batch.ssm = true;
    let p = prepare(&a.batch)?;
    let mut table = Vec::new();
    for name in &a.models {
        // Risk-field models carry their risk model and population; built-in drivers take
        // only ids from the rows.
        let (driving, term, risk) = match name.as_str() {
            "riskfield" => (
                Driving::Riskfield,
                term_of(a.batch.obstacle_term),
                a.batch.risk,
            ),
            "riskfield-paper" => (Driving::Riskfield, ObstacleChoice::Paper, RiskArg::Paper),
            "riskfield-footprint" => (
                Driving::Riskfield,
                ObstacleChoice::Footprint,
                RiskArg::Paper,
            ),
            "riskfield-path" => (Driving::Riskfield, ObstacleChoice::Footprint, RiskArg::Path),
            other => {
                let model: BuiltinModel = other.parse().map_err(|e: String| anyhow::anyhow!("--models: {e} (or riskfield, riskfield-paper, riskfield-footprint, riskfield-path)"))?;
                (Driving::builtin(model), ObstacleChoice::Paper, a.batch.risk)
            }
        };
        let dist = match (&a.distribution, risk) {
            (Some(d), _) if d != "paper" && d != "human" => d.clone(),
            (_, RiskArg::Paper) => "paper".into(),
            (_, RiskArg::Path) => "human".into(),
        };
        let rows = sample_population(&dist, a.drivers, a.batch.seed)?;
        if matches!(driving, Driving::Riskfield) {
            check_weight_count(&rows, risk, Some(Path::new(&dist)))?;
        }
        let batch = BatchArgs {
            risk,
            ..a.batch.clone()
        };
        let mut drivers = drivers_from(&rows, a.batch.seed);
        super::with_speed_factors(&mut drivers, &dist, a.batch.seed);
        if let Driving::Builtin { model, .. } = &driving {
            for d in &mut drivers {
                d.id = format!("{}-{}", model.name(), d.id);
            }
        }
        let out = p.out.join(name);
        std::fs::create_dir_all(&out)
            .with_context(|| format!("{}: cannot create", out.display()))?;
        // Driver k of every model in the same traffic world (seed and departure slot).
        let jobs = plan_in_worlds(&batch, &p, driving, term, &drivers);
        let results = execute(&out, &jobs, a.batch.jobs, name)?;
        table.push((name.clone(), batch::aggregate(&results)));
    }
    write_compare(
        &p.out,
        &table,
        p.lateral.in_force(p.config_lateral).is_some(),
    )?;
    print!("{}", traffic_lines(&table));
    println!("comparison in {}", p.out.join("compare.md").display());
    Ok(())
}

const COMPARE_COLUMNS: [&str; 42] = [
    "model",
    "drivers",
    "errors",
    "finished",
    "mean_time_to_finish",
    "mean_driven_time",
    "with_sumo_collision",
    "sumo_collisions",
    "collisions_obstacle",
    "collisions_vehicle",
    "collisions_vehicle_rear_end",
    "collisions_vehicle_front",
    "collisions_vehicle_side",
    "collisions_ego",
    "collisions_caused",
    "collisions_suffered",
    "geometric_collisions",
    "lane_departures",
    "lane_changes",
    "lane_changes_per_km",
    "overtakes",
    "with_overtake",
    "median_sdlp",
    "mean_standstill_time",
    "median_max_follower_decel",
    "max_follower_decel",
    "mean_lane_departure_time",
    "mean_max_lane_excursion",
    "road_departures",
    "mean_min_clearance",
    "mean_rms_lateral_offset",
    "mean_speed_error",
    "median_time_gap",
    "min_p05_time_gap",
    "ttc_below_1_5s",
    "with_ttc_below_1_5s",
    "min_ttc",
    "median_min_ttc",
    "max_drac",
    "emergency_stops",
    "teleports",
    "sumo_lane_change_model",
];

/// The traffic figures of each model, one line each, for the terminal.
fn traffic_lines(table: &[(String, batch::Aggregate)]) -> String {
    let d = |x: Option<f64>, n: usize| x.map_or("-".to_string(), |x| format!("{x:.n$}"));
    let mut s = String::new();
    for (name, a) in table {
        s += &format!(
            "{name}: finished {}/{}, lane changes {} per km, overtakes {} ({} drivers), SDLP {} m, standstill {} s, collisions caused {} / suffered {} (obstacle {}, vehicle {}, ego {}), follower braking max {} m/s²\n",
            a.finished,
            a.drivers,
            d(a.lane_changes_per_km, 2),
            a.overtakes,
            a.with_overtake,
            d(a.median_sdlp, 3),
            d(a.mean_standstill_time, 1),
            a.collisions_caused,
            a.collisions_suffered,
            a.collisions.obstacle.total(),
            a.collisions.vehicle.total(),
            a.collisions.ego.total(),
            d(a.max_follower_decel, 2),
        );
    }
    s
}

/// SUMO's lane changer of a model's vehicles (the egos' own lane changing is off): under the
/// sublane model every vType drives SL2015, else Krauss and IDM drive SUMO's default LC2013.
fn lane_change_model(name: &str, sublane: bool) -> &'static str {
    match name {
        "krauss" | "idm" | "sl2015" if sublane => "SL2015",
        "krauss" | "idm" => "LC2013",
        "sl2015" => "SL2015",
        _ => "off (egos)",
    }
}

fn compare_row(name: &str, a: &batch::Aggregate, sublane: bool) -> Vec<String> {
    let f = |x: f64| format!("{x:.3}");
    let c = &a.collisions;
    vec![
        name.to_owned(),
        a.drivers.to_string(),
        a.errors.to_string(),
        a.finished.to_string(),
        a.mean_time_to_finish.map(f).unwrap_or_default(),
        a.mean_driven_time.map(f).unwrap_or_default(),
        a.with_sumo_collision.to_string(),
        a.sumo_collisions.to_string(),
        c.obstacle.total().to_string(),
        c.vehicle.total().to_string(),
        c.vehicle.rear_end.to_string(),
        c.vehicle.front.to_string(),
        c.vehicle.side.to_string(),
        c.ego.total().to_string(),
        a.collisions_caused.to_string(),
        a.collisions_suffered.to_string(),
        a.geometric_collisions.to_string(),
        a.lane_departures.to_string(),
        a.lane_changes.to_string(),
        a.lane_changes_per_km.map(f).unwrap_or_default(),
        a.overtakes.to_string(),
        a.with_overtake.to_string(),
        a.median_sdlp.map(f).unwrap_or_default(),
        a.mean_standstill_time.map(f).unwrap_or_default(),
        a.median_max_follower_decel.map(f).unwrap_or_default(),
        a.max_follower_decel.map(f).unwrap_or_default(),
        a.mean_lane_departure_time.map(f).unwrap_or_default(),
        a.mean_max_lane_excursion.map(f).unwrap_or_default(),
        a.road_departures.to_string(),
        // No obstacle on the course: no clearance (empty, as every mean over nobody).
        a.mean_min_clearance.map(f).unwrap_or_default(),
        a.mean_rms_lateral_offset.map(f).unwrap_or_default(),
        a.mean_speed_error.map(f).unwrap_or_default(),
        a.median_time_gap.map(f).unwrap_or_default(),
        a.min_p05_time_gap.map(f).unwrap_or_default(),
        a.ttc_below_1_5s.to_string(),
        a.with_ttc_below_1_5s.to_string(),
        a.min_ttc.map(f).unwrap_or_default(),
        a.median_min_ttc.map(f).unwrap_or_default(),
        a.max_drac.map(f).unwrap_or_default(),
        a.emergency_stops.to_string(),
        a.teleports.to_string(),
        lane_change_model(name, sublane).to_owned(),
    ]
}

/// The events of [`batch::Aggregate::events`], in the order the aggregate lists them.
fn event_names(table: &[(String, batch::Aggregate)]) -> Vec<String> {
    let mut names: Vec<String> = Vec::new();
    for e in table.iter().flat_map(|(_, a)| &a.events) {
        if !names.contains(&e.event) {
            names.push(e.event.clone());
        }
    }
    names
}

fn write_compare(out: &Path, table: &[(String, batch::Aggregate)], sublane: bool) -> Result<()> {
    let events = event_names(table);
    // Per event: the share of drivers and the rate per vehicle-km, each with its 95 % interval.
    let mut header: Vec<String> = COMPARE_COLUMNS.iter().map(|c| c.to_string()).collect();
    header.push("vehicle_km".into());
    for e in &events {
        for part in [
            "share",
            "share_lo",
            "share_hi",
            "per_vkm",
            "per_vkm_lo",
            "per_vkm_hi",
        ] {
            header.push(format!("{e}_{part}"));
        }
    }
    let mut csv = header.join(",") + "\n";
    let mut md = format!(
        "| {} |\n|{}\n",
        COMPARE_COLUMNS.join(" | "),
        "---|".repeat(COMPARE_COLUMNS.len())
    );
    let g = |x: f64| format!("{x:?}");
    for (name, a) in table {
        let row = compare_row(name, a, sublane);
        md += &format!("| {} |\n", row.join(" | "));
        let mut full = row;
        full.push(g(a.vehicle_km));
        for e in &events {
            let r = a.events.iter().find(|r| &r.event == e);
            let share = r.and_then(|r| r.share);
            let si = r.and_then(|r| r.share_interval);
            let rate = r.and_then(|r| r.per_vehicle_km);
            let ri = r.and_then(|r| r.per_vehicle_km_interval);
            for v in [
                share,
                si.map(|i| i.0),
                si.map(|i| i.1),
                rate,
                ri.map(|i| i.0),
                ri.map(|i| i.1),
            ] {
                full.push(v.map(g).unwrap_or_default());
            }
        }
        csv += &(full.join(",") + "\n");
    }
    // The events side by side: two models differ where their intervals do not overlap.
    md += "\nEvents as a share of drivers and per vehicle-km, with 95 % intervals (Wilson for shares, exact Poisson for rates):\n\n";
    md += &format!(
        "| model | vehicle-km | {} |\n|---|---|{}\n",
        events
            .iter()
            .map(|e| format!("{e}: share | {e}: per veh-km"))
            .collect::<Vec<_>>()
            .join(" | "),
        "---|---|".repeat(events.len())
    );
    for (name, a) in table {
        let mut cells = vec![name.clone(), format!("{:.2}", a.vehicle_km)];
        for e in &events {
            let r = a.events.iter().find(|r| &r.event == e);
            cells.push(r.map(|r| r.share_text()).unwrap_or_default());
            cells.push(r.map(|r| r.rate_text()).unwrap_or_default());
        }
        md += &format!("| {} |\n", cells.join(" | "));
    }
    std::fs::write(out.join("compare.csv"), csv)
        .with_context(|| format!("{}: cannot write", out.display()))?;
    std::fs::write(out.join("compare.md"), md)
        .with_context(|| format!("{}: cannot write", out.display()))?;
    bar_chart(&out.join("compare.png"), table)
}

/// `compare.png`: six of the table's figures, one panel each, a bar per model (drawn by
/// riskfield-plot).
fn bar_chart(path: &Path, table: &[(String, batch::Aggregate)]) -> Result<()> {
    type Panel = (&'static str, fn(&batch::Aggregate) -> f64);
    let panels: [Panel; 6] = [
        ("drivers with a SUMO collision (%)", |a| {
            100.0 * a.with_sumo_collision as f64 / a.drivers.max(1) as f64
        }),
        ("collisions with vehicles per driver", |a| {
            a.collisions.vehicle.total() as f64 / a.drivers.saturating_sub(a.errors).max(1) as f64
        }),
        ("SSM conflicts with TTC < 1.5 s per driver", |a| {
            a.ttc_below_1_5s as f64 / a.drivers.saturating_sub(a.errors).max(1) as f64
        }),
        ("median time gap (s)", |a| a.median_time_gap.unwrap_or(0.0)),
        ("lane departure time per driver (s)", |a| {
            a.mean_lane_departure_time.unwrap_or(0.0)
        }),
        ("mean time to finish (s)", |a| {
            a.mean_time_to_finish.unwrap_or(0.0)
        }),
    ];
    let groups: Vec<String> = table.iter().map(|(n, _)| n.clone()).collect();
    let values: Vec<(String, Vec<f64>)> = panels
        .iter()
        .map(|(title, get)| {
            (
                title.to_string(),
                table.iter().map(|(_, a)| get(a)).collect(),
            )
        })
        .collect();
    riskfield_plot::bar_panels("models side by side", &groups, &values, path, (1800, 900))
        .map_err(|e| anyhow::anyhow!("{e}"))
}
