//! `--ego-share P`: a share of the vehicles of one vType in a scenario's flows become egos.
//!
//! The flows are read before the run (`<flow>` with `vehsPerHour`, `period` or `number`; SUMO
//! names their vehicles `<flow>.<i>` and inserts vehicle `i` at `begin + i * period`), and each
//! vehicle of the vType on the egos' route is picked with probability `P` from a stream seeded
//! by `--seed` alone: the same seed picks the same vehicles. In the run, SUMO inserts them as
//! usual and the loop takes each over as it departs (speed mode 0, lane-change mode 0) and
//! drives it from then on ([`crate::sim::TrafficSim::take_over`]); the rest of the flow, and
//! every other vehicle, stays SUMO's.

use crate::setup::{config_files, mix_seed};
use crate::CosimError;
use quick_xml::events::Event;
use quick_xml::Reader;
use std::path::Path;

/// A vehicle a flow will insert.
#[derive(Debug, Clone, PartialEq)]
pub struct FlowVehicle {
    /// SUMO's id, `<flow>.<i>`.
    pub id: String,
    /// Departure time (s).
    pub depart: f64,
}

/// Every vehicle that the flows of `vtype` on `route` in the config's route files insert
/// before `until` (s), in flow order, then by index.
pub fn flow_vehicles(
    config: &Path,
    vtype: &str,
    route: &str,
    until: f64,
) -> Result<Vec<FlowVehicle>, CosimError> {
    let mut out = Vec::new();
    for file in config_files(config, "route-files")? {
        let text = std::fs::read_to_string(&file).map_err(|e| crate::io_err(&file, e))?;
        let mut reader = Reader::from_str(&text);
        loop {
            match reader.read_event() {
                Err(e) => {
                    return Err(CosimError::Parse {
                        path: file.clone(),
                        line: 0,
                        message: format!("malformed XML: {e}"),
                    })
                }
                Ok(Event::Eof) => break,
                Ok(Event::Start(e)) | Ok(Event::Empty(e)) if e.name().as_ref() == b"flow" => {
                    let mut get = std::collections::HashMap::new();
                    for a in e.attributes().flatten() {
                        get.insert(
                            String::from_utf8_lossy(a.key.as_ref()).into_owned(),
                            String::from_utf8_lossy(&a.value).into_owned(),
                        );
                    }
                    if get.get("type").map(String::as_str) != Some(vtype)
                        || get.get("route").map(String::as_str) != Some(route)
                    {
                        continue;
                    }
                    let id = get.get("id").cloned().unwrap_or_default();
                    let num = |k: &str| -> Result<Option<f64>, CosimError> {
                        get.get(k)
                            .map(|v| {
                                v.trim().parse::<f64>().map_err(|_| {
                                    CosimError::Invalid(format!(
                                        "{}: flow {id}: {k}={v:?} is not a number",
                                        file.display()
                                    ))
                                })
                            })
                            .transpose()
                    };
                    let begin = num("begin")?.unwrap_or(0.0);
                    let end = num("end")?.unwrap_or(86_400.0);
                    let period = match (num("vehsPerHour")?, num("period")?, num("number")?) {
                        (Some(v), _, _) if v > 0.0 => 3600.0 / v,
                        (_, Some(p), _) if p > 0.0 => p,
                        (_, _, Some(n)) if n > 0.0 => (end - begin) / n,
                        _ => return Err(CosimError::Invalid(format!("{}: flow {id}: --ego-share needs vehsPerHour, period or number (random flows are not supported)", file.display()))),
                    };
                    let mut i = 0u64;
                    loop {
                        let depart = begin + i as f64 * period;
                        if depart >= end.min(until) {
                            break;
                        }
                        out.push(FlowVehicle {
                            id: format!("{id}.{i}"),
                            depart,
                        });
                        i += 1;
                    }
                }
                Ok(_) => {}
            }
        }
    }
    Ok(out)
}

/// The vehicles picked with probability `share` from a stream seeded by `seed` (vehicle `k`
/// of the list by draw `k`): deterministic for a seed and a scenario.
pub fn pick(vehicles: &[FlowVehicle], share: f64, seed: u64) -> Vec<FlowVehicle> {
    let stream = mix_seed(seed, 0x0053_4841_5245);
    vehicles
        .iter()
        .enumerate()
        .filter(|(k, _)| ((mix_seed(stream, *k as u64) >> 11) as f64 / (1u64 << 53) as f64) < share)
        .map(|(_, v)| v.clone())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flows_expand_into_sumo_ids_and_times_and_picks_are_seeded() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join("r.rou.xml"),
            r#"<routes><flow id="left" type="car" route="ego" begin="0" end="60" vehsPerHour="600"/>
<flow id="t" type="truck" route="ego" begin="0" end="60" period="5"/>
<flow id="n" type="car" route="ego" begin="10" end="30" number="4"/>
<flow id="other" type="car" route="elsewhere" begin="0" end="60" period="1"/></routes>"#,
        )
        .unwrap();
        let cfg = dir.path().join("s.sumocfg");
        std::fs::write(
            &cfg,
            r#"<configuration><input><route-files value="r.rou.xml"/></input></configuration>"#,
        )
        .unwrap();
        let v = flow_vehicles(&cfg, "car", "ego", 1e9).unwrap();
        let ids: Vec<&str> = v.iter().map(|x| x.id.as_str()).collect();
        assert_eq!(
            ids,
            [
                "left.0", "left.1", "left.2", "left.3", "left.4", "left.5", "left.6", "left.7",
                "left.8", "left.9", "n.0", "n.1", "n.2", "n.3"
            ]
        );
        assert_eq!((v[3].depart, v[11].depart), (18.0, 15.0));
        assert_eq!(
            flow_vehicles(&cfg, "car", "ego", 30.0).unwrap().len(),
            5 + 4
        );
        assert_eq!(pick(&v, 0.0, 1), []);
        assert_eq!(pick(&v, 1.0, 1), v);
        let (a, b) = (pick(&v, 0.5, 7), pick(&v, 0.5, 7));
        assert_eq!(a, b, "same seed, same picks");
        let many: Vec<usize> = (0..20).map(|s| pick(&v, 0.5, s).len()).collect();
        let mean = many.iter().sum::<usize>() as f64 / 20.0;
        assert!((4.0..10.0).contains(&mean), "{many:?}");
        assert!(
            (0..20).any(|s| pick(&v, 0.5, s) != a),
            "the seed changes the picks"
        );
    }
}
