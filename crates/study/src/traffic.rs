//! The study's traffic section: per model, what its drivers did among SUMO's traffic, from
//! the aggregate of their summaries ([`riskfield_cosim::batch::Aggregate`]).
//!
//! Two tables. The first, one row per model: finishers, lane changes per vehicle-km, overtakes
//! (drivers that overtook, and all overtakes), the median SDLP, the mean standstill time, the
//! collisions by what was hit (obstacles, SUMO's vehicles split into rear-end / front / side,
//! other egos) and by who caused them, the hardest braking forced on a follower (median over
//! drivers and the largest), the median time gap, the smallest TTC of SUMO's SSM device, lane
//! and road departures and the speed error. The second gives the caused and suffered
//! collisions as a share of drivers and per vehicle-km with their 95 % intervals (Wilson,
//! exact Poisson), so that two models can be told apart or not.

use riskfield_cosim::batch::Aggregate;

/// A figure to `digits` decimals, or `-` when there is none.
fn dash(x: Option<f64>, digits: usize) -> String {
    x.map_or("-".to_string(), |x| format!("{x:.digits$}"))
}

/// The two markdown tables of the traffic section, one row per `(model, aggregate)`.
pub fn traffic_tables(models: &[(String, Aggregate)]) -> String {
    let mut md = String::from(
        "| model | drivers | finished | lane changes per km | overtaking drivers (overtakes) | median SDLP (m) | mean standstill (s) | collisions: obstacle | vehicle: rear-end / front / side | with egos | caused | suffered | forced follower braking, median / max (m/s²) | median time gap (s) | min TTC (s) | lane departures | road departures | mean speed error (m/s) |\n|:--|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|\n",
    );
    for (name, g) in models {
        let c = &g.collisions;
        md.push_str(&format!(
            "| {name} | {} | {} | {} | {} ({}) | {} | {} | {} | {} / {} / {} | {} | {} | {} | {} / {} | {} | {} | {} | {} | {} |\n",
            g.drivers,
            g.finished,
            dash(g.lane_changes_per_km, 2),
            g.with_overtake,
            g.overtakes,
            dash(g.median_sdlp, 3),
            dash(g.mean_standstill_time, 1),
            c.obstacle.total(),
            c.vehicle.rear_end,
            c.vehicle.front,
            c.vehicle.side,
            c.ego.total(),
            g.collisions_caused,
            g.collisions_suffered,
            dash(g.median_max_follower_decel, 2),
            dash(g.max_follower_decel, 2),
            dash(g.median_time_gap, 2),
            dash(g.min_ttc, 2),
            g.lane_departures,
            g.road_departures,
            dash(g.mean_speed_error, 2),
        ));
    }
    md.push_str("\nCollisions by who caused them, as a share of drivers and per vehicle-km, with 95 % intervals (Wilson, exact Poisson):\n\n| model | vehicle-km | caused: share | caused: per veh-km | suffered: share | suffered: per veh-km |\n|:--|--:|--:|--:|--:|--:|\n");
    for (name, g) in models {
        let ev = |e: &str| g.events.iter().find(|r| r.event == e);
        let cell = |e: &str, share: bool| {
            ev(e).map_or("-".to_string(), |r| {
                if share {
                    r.share_text()
                } else {
                    r.rate_text()
                }
            })
        };
        md.push_str(&format!(
            "| {name} | {:.2} | {} | {} | {} | {} |\n",
            g.vehicle_km,
            cell("collisions_caused", true),
            cell("collisions_caused", false),
            cell("collisions_suffered", true),
            cell("collisions_suffered", false),
        ));
    }
    md.push_str(TRAFFIC_NOTES);
    md
}

/// What the traffic tables' columns mean.
pub const TRAFFIC_NOTES: &str = "\nLane changes: episodes of footprint corners outside the lane that ended in another lane, per vehicle-km driven. Overtakes: SUMO vehicles (not egos, not halted ones) seen wholly ahead and then wholly behind the driver, passed while it was faster, each once. SDLP: standard deviation of the lateral position on straights while keeping the lane (median over the drivers that had 10 s of it). Standstill: seconds below 0.5 m/s without a stopped vehicle or obstacle within 20 m ahead in the lane. Caused: contacts with obstacles, and with SUMO's vehicles where the driver was SUMO's collider (ran into it) or moved across towards the other (a side-swipe, a corner outside its lane, a lane change ended under 3 s before: a cut-in); suffered: hit from behind while keeping its lane, or by a vehicle moving across into it (ego-ego contacts are in *with egos* only). Forced follower braking: the hardest deceleration SUMO gave the vehicle directly behind the driver (in its lateral band or its target lane, within 60 m); SUMO's Krauss drivers dawdle (sigma 0.5), which alone gives up to about 1.3 m/s². Time gaps: median over the drivers of each driver's median gap to the leader in its lane. Min TTC: the smallest over the drivers (SUMO's SSM device).\n";

#[cfg(test)]
mod tests {
    use super::*;
    use riskfield_cosim::intervals::EventRate;

    #[test]
    fn a_row_per_model_with_the_traffic_figures_and_the_intervals() {
        let mut a = Aggregate {
            drivers: 6,
            finished: 5,
            overtakes: 7,
            with_overtake: 4,
            collisions_caused: 2,
            collisions_suffered: 1,
            lane_changes_per_km: Some(1.25),
            median_sdlp: Some(0.1234),
            max_follower_decel: Some(2.5),
            vehicle_km: 12.0,
            ..Aggregate::default()
        };
        a.events
            .push(EventRate::new("collisions_caused", 2, 6, 2, 12.0));
        let md = traffic_tables(&[
            ("riskfield-path".into(), a),
            ("krauss".into(), Aggregate::default()),
        ]);
        let row = md
            .lines()
            .find(|l| l.starts_with("| riskfield-path | 6 |"))
            .unwrap();
        assert!(row.contains("| 5 | 1.25 | 4 (7) | 0.123 |"), "{row}");
        assert!(row.contains("| 2 | 1 | - / 2.50 |"), "{row}");
        let ev = md
            .lines()
            .find(|l| l.starts_with("| riskfield-path | 12.00 |"))
            .unwrap();
        assert!(ev.contains("33.3 % ["), "{ev}");
        // A model without figures shows dashes, not zeros it never measured.
        let k = md
            .lines()
            .find(|l| l.starts_with("| krauss | 0 |"))
            .unwrap();
        assert!(k.contains("| - | 0 (0) | - |"), "{k}");
    }
}
