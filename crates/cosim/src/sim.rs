//! The traffic simulation the egos live in, as a plain Rust trait.
//!
//! The co-simulation loop is written against [`TrafficSim`] only; the pyo3 bridge
//! (`riskfield-bridge`) implements it over SUMO's `libsumo`. Vehicles the loop cares about are
//! *watched*: [`TrafficSim::watch`] fixes a slot order once, and bulk reads
//! ([`TrafficSim::read_states`]) and placements ([`TrafficSim::place`]) use those slots, so no
//! per-step string handling crosses the boundary.
//!
//! Positions here are SUMO's: `(x, y)` is the centre of the **front bumper** and `angle` is
//! navigational (degrees, 0 = north, clockwise). See [`crate::convert`] for the model's frame.

use thiserror::Error;

/// What the simulation reports for one watched vehicle after a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reported {
    /// Front-bumper centre, x (m).
    pub x: f64,
    /// Front-bumper centre, y (m).
    pub y: f64,
    /// Navigational angle (degrees, 0 = north, clockwise).
    pub angle: f64,
    /// Speed (m/s).
    pub speed: f64,
    /// Whether SUMO maps the vehicle onto a lane (its lane id is not `""`).
    pub on_road: bool,
    /// The speed limit (m/s) of the lane SUMO maps the vehicle onto, when it is a normal lane
    /// (`None` off the road, on a junction's internal lane, or when the simulation does not
    /// say).
    pub lane_speed_limit: Option<f64>,
    /// The vehicle's own speed factor, as SUMO drew it from its vType's `speedFactor` and
    /// `speedDev` (`vehicle.getSpeedFactor`), when the simulation says.
    pub speed_factor: Option<f64>,
    /// Its vType's `maxSpeed` (m/s), when the simulation says.
    pub max_speed: Option<f64>,
}

impl Reported {
    /// A vehicle at this pose and speed, without lane limit, speed factor or maximum speed.
    pub fn at(x: f64, y: f64, angle: f64, speed: f64, on_road: bool) -> Self {
        Self {
            x,
            y,
            angle,
            speed,
            on_road,
            lane_speed_limit: None,
            speed_factor: None,
            max_speed: None,
        }
    }
}

/// One vehicle of the whole simulation, as the bulk traffic read reports it (SUMO's frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrafficVehicle {
    /// Stable index of the vehicle's id (see [`TrafficSim::read_traffic`]).
    pub handle: usize,
    /// Front-bumper centre, x (m).
    pub x: f64,
    /// Front-bumper centre, y (m).
    pub y: f64,
    /// Navigational angle (degrees, 0 = north, clockwise).
    pub angle: f64,
    /// Speed (m/s).
    pub speed: f64,
    /// Length (m).
    pub length: f64,
    /// Width (m).
    pub width: f64,
    /// Halted by a stop (parked, or held at a stop): an obstacle rather than a road user.
    pub stopped: bool,
}

impl TrafficVehicle {
    /// Numbers per vehicle in a flat traffic read: `handle, x, y, angle, speed, length, width,
    /// stopped` (stopped: 0 or 1), what the SUMO helper's `read_traffic` (bridge/src/helper.py)
    /// and the Python package's TraCI loop give.
    pub const ROW: usize = 8;

    /// Decodes flat rows of [`TrafficVehicle::ROW`] numbers into `out` (cleared first); a
    /// trailing partial row is ignored (callers check `flat.len() % ROW`).
    pub fn decode_rows(flat: &[f64], out: &mut Vec<TrafficVehicle>) {
        out.clear();
        out.extend(flat.chunks_exact(Self::ROW).map(|c| TrafficVehicle {
            handle: c[0] as usize,
            x: c[1],
            y: c[2],
            angle: c[3],
            speed: c[4],
            length: c[5],
            width: c[6],
            stopped: c[7] != 0.0,
        }));
    }
}

/// A vehicle to add to the simulation.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleSpec {
    /// Vehicle id.
    pub id: String,
    /// Route id (must exist in the loaded scenario).
    pub route: String,
    /// vType id (must exist in the loaded scenario).
    pub vtype: String,
    /// Departure time (s).
    pub depart: f64,
    /// Departure position of the front bumper along the first lane (m).
    pub depart_pos: f64,
    /// Departure speed (m/s).
    pub depart_speed: f64,
    /// Departure lane index.
    pub depart_lane: u32,
    /// Driven from outside: SUMO's speed checks and lane changing are switched off.
    pub external: bool,
}

/// Where to put a watched vehicle before the next step (SUMO's frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placement {
    /// Slot index from [`TrafficSim::watch`].
    pub slot: usize,
    /// Front-bumper centre, x (m).
    pub x: f64,
    /// Front-bumper centre, y (m).
    pub y: f64,
    /// Navigational angle (degrees).
    pub angle: f64,
    /// Speed to report (m/s).
    pub speed: f64,
}

/// A recorded vehicle placed for the next step of a log replay (SUMO's frame).
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayPose {
    /// Vehicle id (unique within the simulation).
    pub id: String,
    /// Front-bumper centre, x (m).
    pub x: f64,
    /// Front-bumper centre, y (m).
    pub y: f64,
    /// Navigational angle (degrees).
    pub angle: f64,
    /// Speed (m/s).
    pub speed: f64,
    /// Length (m).
    pub length: f64,
    /// Width (m).
    pub width: f64,
}

/// A vehicle that SUMO's own model drives from a recorded pose (a log replay's tested vehicle).
#[derive(Debug, Clone, PartialEq)]
pub struct DrivenStart {
    /// Vehicle id (unique within the simulation).
    pub id: String,
    /// vType id (must exist in the loaded scenario).
    pub vtype: String,
    /// Its route's edges.
    pub route: Vec<String>,
    /// Where it starts: front bumper, navigational angle, speed; length and width.
    pub pose: ReplayPose,
}

/// One collision record as the simulation reports it for the last step.
#[derive(Debug, Clone, PartialEq)]
pub struct CollisionEvent {
    /// Colliding vehicle id.
    pub collider: String,
    /// Victim vehicle id.
    pub victim: String,
    /// SUMO's collision type (`collision`, `frontal`, `junction`, ...).
    pub kind: String,
    /// Lane id where it happened.
    pub lane: String,
}

/// A failure of the traffic simulation or of reaching it.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum SimError {
    /// The simulator (or its Python package) is not installed; `install` is the fix.
    #[error("{what} is not available: {detail}; install it with `{install}`")]
    Missing {
        /// What is missing (`libsumo`, `sumo`).
        what: String,
        /// Why we think so.
        detail: String,
        /// The command that installs it.
        install: String,
    },
    /// A call into the simulator failed.
    #[error("SUMO error in {call}: {message}")]
    Sumo {
        /// The call that failed.
        call: String,
        /// The simulator's message.
        message: String,
    },
}

/// A traffic simulation the egos live in (SUMO through libsumo in production).
///
/// Implementations are single-threaded and one per process (libsumo holds global state).
pub trait TrafficSim {
    /// Starts the simulation with a SUMO-style command line (first element: the binary).
    fn start(&mut self, args: &[String]) -> Result<(), SimError>;
    /// Simulation time (s) after the last step.
    fn time(&mut self) -> Result<f64, SimError>;
    /// Advances one step.
    fn step(&mut self) -> Result<(), SimError>;
    /// Adds a vehicle; it departs at `spec.depart`.
    fn add_vehicle(&mut self, spec: &VehicleSpec) -> Result<(), SimError>;
    /// Declares the watched vehicles; slot `i` is `ids[i]`. Replaces any earlier list.
    fn watch(&mut self, ids: &[String]) -> Result<(), SimError>;
    /// Reads every watched vehicle in bulk: `out[slot]` is `None` while the vehicle is not in
    /// the network (not departed yet, arrived or removed).
    fn read_states(&mut self, out: &mut Vec<Option<Reported>>) -> Result<(), SimError>;
    /// Places watched vehicles exactly (position, heading, speed) for the next step.
    fn place(&mut self, placements: &[Placement]) -> Result<(), SimError>;
    /// Removes a watched vehicle from the network.
    fn remove(&mut self, slot: usize) -> Result<(), SimError>;
    /// Hands watched vehicle `slot` back to the simulator at the end of its route: its own
    /// model drives it from now on (speed checks on, no lane changes), so that it arrives
    /// there as any of its vehicles does (SUMO: an arrival in tripinfo, not a vaporisation).
    /// The default removes it.
    fn hand_back(&mut self, slot: usize) -> Result<(), SimError> {
        self.remove(slot)
    }
    /// Takes over watched vehicle `slot`, which SUMO inserted itself (e.g. from a flow): its
    /// speed checks and lane changing are switched off, and it is placed from now on.
    fn take_over(&mut self, slot: usize) -> Result<(), SimError> {
        Err(SimError::Sumo {
            call: "take_over".into(),
            message: format!("slot {slot}: this simulation cannot hand its vehicles over"),
        })
    }
    /// Reads every vehicle in the network in bulk (SUMO's own traffic, egos and obstacles).
    /// Each vehicle has a stable handle: `ids[handle]` is its id, and `ids` grows by the
    /// vehicles first seen in this read. The default reads nothing (a simulation without
    /// traffic of its own).
    fn read_traffic(
        &mut self,
        ids: &mut Vec<String>,
        out: &mut Vec<TrafficVehicle>,
    ) -> Result<(), SimError> {
        let _ = ids;
        out.clear();
        Ok(())
    }
    /// From now on [`TrafficSim::read_traffic`] holds only the vehicles that may be within
    /// `radius` m, centre to centre, of a watched vehicle (found by the simulator itself: SUMO's
    /// context subscriptions), plus the watched vehicles, instead of every vehicle in the
    /// network. Call it before [`TrafficSim::watch`]. The default cannot, and says so.
    fn perceive_near_watched(&mut self, radius: f64) -> Result<(), SimError> {
        Err(SimError::Sumo { call: "perceive_near_watched".into(), message: format!("this simulation cannot limit its traffic read to {radius} m around the watched vehicles") })
    }
    /// Log replay: places the recorded vehicles of one frame for the next step; a vehicle not
    /// seen before is added (driven from outside, with its recorded size), one placed before
    /// but missing from `frame` is removed. The default cannot, and says so.
    fn place_replayed(&mut self, frame: &[ReplayPose]) -> Result<(), SimError> {
        Err(SimError::Sumo {
            call: "place_replayed".into(),
            message: format!(
                "this simulation cannot replay recorded vehicles ({} given)",
                frame.len()
            ),
        })
    }
    /// Log replay: adds a vehicle that SUMO's own model drives, placed at `start.pose` (on its
    /// route) with that speed held for the next step; [`TrafficSim::release`] hands it over.
    fn add_driven(&mut self, start: &DrivenStart) -> Result<(), SimError> {
        Err(SimError::Sumo {
            call: "add_driven".into(),
            message: format!("this simulation cannot drive {} itself", start.id),
        })
    }
    /// Log replay: SUMO's model controls vehicle `id`'s speed from now on.
    fn release(&mut self, id: &str) -> Result<(), SimError> {
        Err(SimError::Sumo {
            call: "release".into(),
            message: format!("this simulation cannot release {id}"),
        })
    }
    /// Log replay: where vehicle `id` is (`None` when it is not in the network).
    fn read_vehicle(&mut self, id: &str) -> Result<Option<Reported>, SimError> {
        Err(SimError::Sumo {
            call: "read_vehicle".into(),
            message: format!("this simulation cannot read {id}"),
        })
    }
    /// Log replay: removes every replayed and driven vehicle (the end of an episode).
    fn clear_replay(&mut self) -> Result<(), SimError> {
        Ok(())
    }
    /// Collisions detected in the last step.
    fn collisions(&mut self, out: &mut Vec<CollisionEvent>) -> Result<(), SimError>;
    /// Ends the simulation and flushes SUMO's outputs.
    fn close(&mut self) -> Result<(), SimError>;
    /// Seconds spent inside the simulator during bulk reads and placements since the last
    /// call (for example SUMO's map matching in `moveToXY`); zero if not measured.
    fn take_inside(&mut self) -> InsideTimes {
        InsideTimes::default()
    }
}

/// Seconds spent inside the simulator's own calls during the bridge's bulk calls: what the
/// simulator itself costs there, as opposed to the bridge's marshalling.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct InsideTimes {
    /// Inside the bulk read ([`TrafficSim::read_states`]: SUMO's subscription results).
    pub read: f64,
    /// Inside the placements ([`TrafficSim::place`]: SUMO's `moveToXY` and `setSpeed`).
    pub place: f64,
}

#[cfg(test)]
mod tests {
    use super::TrafficVehicle;

    #[test]
    fn traffic_rows_decode_field_by_field() {
        let flat = [
            3.0, 1.5, -2.0, 90.0, 12.5, 4.5, 1.8, 1.0, 7.0, 0.0, 0.0, 0.0, 0.0, 12.0, 2.5, 0.0,
            99.0,
        ];
        let mut out = vec![TrafficVehicle {
            handle: 9,
            x: 0.0,
            y: 0.0,
            angle: 0.0,
            speed: 0.0,
            length: 1.0,
            width: 1.0,
            stopped: false,
        }];
        TrafficVehicle::decode_rows(&flat, &mut out);
        assert_eq!(
            out.len(),
            2,
            "the partial row is ignored and the old content cleared"
        );
        assert_eq!(
            out[0],
            TrafficVehicle {
                handle: 3,
                x: 1.5,
                y: -2.0,
                angle: 90.0,
                speed: 12.5,
                length: 4.5,
                width: 1.8,
                stopped: true
            }
        );
        assert_eq!(
            (out[1].handle, out[1].length, out[1].width, out[1].stopped),
            (7, 12.0, 2.5, false)
        );
    }
}
