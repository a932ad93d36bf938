//! Closed-loop log replay in SUMO: one recorded vehicle driven by SUMO's own model among the
//! others replayed as recorded.
//!
//! An [`Episode`] is one tested vehicle: its recorded start (model frame: centre, math
//! heading), its route, and for every step `j = 0..=n` the frame of the *other* recorded
//! vehicles at the recorded time `t0 + j dt` (SUMO's frame: front bumper, navigational angle).
//! [`sumo_rollouts`] drives each episode `rollouts` times in one running simulation, one after
//! another, so a single SUMO process (libsumo is one per process) serves a whole scene:
//!
//! 1. the frame of step 0 is placed ([`TrafficSim::place_replayed`]: `moveToXY` with
//!    `keepRoute=2`, each replayed vehicle added on first sight with its recorded size and
//!    removed when its record ends), and the tested vehicle is added on its route at its
//!    recorded front bumper with its recorded speed held ([`TrafficSim::add_driven`],
//!    `moveToXY` with `keepRoute=1`: SUMO's non-sublane models drive on lane centres);
//! 2. one step; what SUMO reports is the rollout's state 0; the speed is released
//!    ([`TrafficSim::release`]), so from now on SUMO's car-following and lane-change models drive;
//! 3. for `j = 1..=n`: the frame of step `j` is placed, one step, the tested vehicle is read;
//! 4. every vehicle is removed ([`TrafficSim::clear_replay`]) and the next rollout starts at
//!    SUMO's current time, with fresh vehicle ids (`<id>.<episode>.<rollout>`).
//!
//! SUMO's time runs on across episodes; nothing in the replay depends on it. Rollouts differ
//! through SUMO's own randomness (Krauss' `sigma`, the `speedFactor` drawn from `speedDev` per
//! vehicle), seeded once per process (`--seed`): the same seed gives the same rollouts.
//! A tested vehicle that leaves the network (its route ends) ends its rollout early.

use crate::convert::{angle_to_heading, front_to_centre};
use crate::sim::{DrivenStart, ReplayPose, TrafficSim};
use crate::CosimError;
use riskfield_model::State;
use serde::{Deserialize, Serialize};

/// One tested vehicle of a log replay (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// The tested vehicle's id.
    pub id: String,
    /// Its recorded first state (model frame: centre, math heading).
    pub start: State,
    /// Its length (m).
    pub length: f64,
    /// Its width (m).
    pub width: f64,
    /// Its SUMO route (edges).
    pub route: Vec<String>,
    /// `frames[j]`: the other recorded vehicles at step `j` (SUMO's frame).
    pub frames: Vec<Vec<ReplayPose>>,
}

/// One rollout: the tested vehicle's state at steps `0..states.len()` (model frame).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rollout {
    /// `[x, y, psi, v]` of the car centre per step.
    pub states: Vec<[f64; 4]>,
}

/// The vTypes of SUMO's models in a log replay, as an additional file: `rf_krauss` (Krauss,
/// `sigma` 0.5, LC2013), `rf_idm` (IDM, LC2013), `rf_sl2015` (Krauss with the SL2015 sublane
/// lane changer; needs `--lateral-resolution`), each with SUMO's passenger-car `speedDev` 0.1,
/// so every vehicle draws its own speed factor. Lengths and widths are set per vehicle.
pub fn replay_vtypes_xml() -> String {
    let common = r#"minGap="2.5" speedFactor="1" speedDev="0.1" sigma="0.5""#;
    format!(
        "<additional>\n    <vType id=\"rf_krauss\" carFollowModel=\"Krauss\" {common}/>\n    <vType id=\"rf_idm\" carFollowModel=\"IDM\" {common}/>\n    <vType id=\"rf_sl2015\" carFollowModel=\"Krauss\" laneChangeModel=\"SL2015\" latAlignment=\"center\" {common}/>\n</additional>\n"
    )
}

fn suffixed(frame: &[ReplayPose], tag: &str) -> Vec<ReplayPose> {
    frame
        .iter()
        .map(|p| ReplayPose {
            id: format!("{}.{tag}", p.id),
            ..p.clone()
        })
        .collect()
}

fn centre_state(r: &crate::sim::Reported, length: f64) -> [f64; 4] {
    let psi = angle_to_heading(r.angle);
    let (x, y) = front_to_centre(r.x, r.y, psi, length);
    [x, y, psi, r.speed]
}

/// Drives every episode `rollouts` times with SUMO's vType `vtype` in the running simulation
/// `sim` (see the module docs); `out[e][r]` is rollout `r` of episode `e`.
pub fn sumo_rollouts(
    sim: &mut dyn TrafficSim,
    episodes: &[Episode],
    vtype: &str,
    rollouts: usize,
) -> Result<Vec<Vec<Rollout>>, CosimError> {
    let mut out = Vec::with_capacity(episodes.len());
    for (e, ep) in episodes.iter().enumerate() {
        let mut mine = Vec::with_capacity(rollouts);
        for r in 0..rollouts {
            let tag = format!("{e}.{r}");
            let id = format!("{}.{tag}", ep.id);
            let Some(first) = ep.frames.first() else {
                mine.push(Rollout { states: Vec::new() });
                continue;
            };
            sim.place_replayed(&suffixed(first, &tag))?;
            let (fx, fy) =
                crate::convert::centre_to_front(ep.start.x, ep.start.y, ep.start.psi, ep.length);
            let pose = ReplayPose {
                id: id.clone(),
                x: fx,
                y: fy,
                angle: crate::convert::heading_to_angle(ep.start.psi),
                speed: ep.start.v,
                length: ep.length,
                width: ep.width,
            };
            sim.add_driven(&DrivenStart {
                id: id.clone(),
                vtype: vtype.to_string(),
                route: ep.route.clone(),
                pose,
            })?;
            sim.step()?;
            let mut states = Vec::with_capacity(ep.frames.len());
            if let Some(rep) = sim.read_vehicle(&id)? {
                states.push(centre_state(&rep, ep.length));
                sim.release(&id)?;
                for frame in &ep.frames[1..] {
                    sim.place_replayed(&suffixed(frame, &tag))?;
                    sim.step()?;
                    match sim.read_vehicle(&id)? {
                        Some(rep) => states.push(centre_state(&rep, ep.length)),
                        None => break,
                    }
                }
            }
            sim.clear_replay()?;
            mine.push(Rollout { states });
        }
        out.push(mine);
    }
    Ok(out)
}
