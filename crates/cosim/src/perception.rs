//! What each ego perceives of the live simulation: every vehicle within a radius, as the
//! `path` model's road users (moving) and obstacles (halted by a stop), in the model's frame.
//!
//! One read per step ([`TrafficSim::read_traffic`], one Python crossing however many egos
//! there are) feeds a uniform grid of cells in Rust; each ego then collects the vehicles of the
//! cells its radius touches. What that read holds is the [`PerceptionMode`]: every vehicle in
//! the network (`bulk`: SUMO's variable subscriptions of all vehicles), or only those near a
//! watched vehicle (`context`: SUMO's context subscriptions, one per watched vehicle, whose
//! range covers the radius from centre to centre). Either way the same grid and the same exact
//! distance test decide, so both give every ego the same road users, in the same order.

use crate::convert::{angle_to_heading, front_to_centre};
use crate::sim::{SimError, TrafficSim, TrafficVehicle};
use riskfield_model::{Body, Scene};
use rustc_hash::FxHashMap;
use serde::{Deserialize, Serialize};

/// Side of the grid's cells (m).
const CELL: f64 = 50.0;

/// Where the traffic of a step comes from (see the module's overview).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PerceptionMode {
    /// Every vehicle of the network, read in bulk and searched in Rust.
    #[default]
    Bulk,
    /// Only the vehicles SUMO's context subscriptions find near each watched vehicle (and the
    /// watched vehicles themselves).
    Context,
}

impl PerceptionMode {
    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Bulk => "bulk",
            Self::Context => "context",
        }
    }

    /// Whether this is the default mode (for `skip_serializing_if`).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

impl std::str::FromStr for PerceptionMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "bulk" => Ok(Self::Bulk),
            "context" => Ok(Self::Context),
            _ => Err(format!(
                "unknown perception mode {s:?} (expected bulk or context)"
            )),
        }
    }
}

/// Who an ego sees.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Visibility {
    /// SUMO's vehicles only: every ego drives as if alone with the scenario's traffic.
    Traffic,
    /// SUMO's vehicles and the other egos.
    Everyone,
}

/// The traffic of one step, indexed for neighbour queries.
#[derive(Debug, Default)]
pub struct Perception {
    /// `ids[handle]`: every vehicle id seen so far.
    ids: Vec<String>,
    /// Ego slot of each handle (None for SUMO's own vehicles).
    ego_of: Vec<Option<usize>>,
    raw: Vec<TrafficVehicle>,
    /// Model-frame bodies of `raw`, and whether each is halted.
    bodies: Vec<(Body, bool, usize)>,
    cells: FxHashMap<(i64, i64), Vec<u32>>,
    /// Handle of each ego slot, once seen.
    handle_of_slot: Vec<Option<usize>>,
    /// Reads so far.
    reads: u64,
    /// Per handle: the read it was last in and its speed then.
    last_speed: Vec<(u64, f64)>,
    /// Speed change of each of `bodies` since the previous read (NaN when not in it).
    dv: Vec<f64>,
}

fn cell_of(x: f64, y: f64) -> (i64, i64) {
    ((x / CELL).floor() as i64, (y / CELL).floor() as i64)
}

impl Perception {
    /// Perception for egos whose ids are `ego_ids` (slot order).
    pub fn new(n_egos: usize) -> Self {
        Self {
            handle_of_slot: vec![None; n_egos],
            ..Self::default()
        }
    }

    /// Reads the whole traffic of this step. `slot_of` maps an ego id to its slot.
    pub fn update(
        &mut self,
        sim: &mut dyn TrafficSim,
        slot_of: &dyn Fn(&str) -> Option<usize>,
    ) -> Result<(), SimError> {
        let first_new = self.ids.len();
        sim.read_traffic(&mut self.ids, &mut self.raw)?;
        self.index(first_new, slot_of);
        Ok(())
    }

    /// [`Perception::update`] from a read made elsewhere (the Python package's TraCI loop):
    /// `fresh` are the ids first seen in this read, `raw` every vehicle as
    /// [`TrafficSim::read_traffic`] gives it.
    pub fn ingest(
        &mut self,
        fresh: impl IntoIterator<Item = String>,
        raw: &[TrafficVehicle],
        slot_of: &dyn Fn(&str) -> Option<usize>,
    ) {
        let first_new = self.ids.len();
        self.ids.extend(fresh);
        self.raw.clear();
        self.raw.extend_from_slice(raw);
        self.index(first_new, slot_of);
    }

    /// Declares ego `slot` to be vehicle `id` after construction (the slots grow as needed),
    /// also when that vehicle was already seen as ordinary traffic.
    pub fn set_ego(&mut self, slot: usize, id: &str) {
        if self.handle_of_slot.len() <= slot {
            self.handle_of_slot.resize(slot + 1, None);
        }
        if let Some(h) = self.ids.iter().position(|i| i == id) {
            self.handle_of_slot[slot] = Some(h);
            self.ego_of[h] = Some(slot);
        }
    }

    fn index(&mut self, first_new: usize, slot_of: &dyn Fn(&str) -> Option<usize>) {
        for h in first_new..self.ids.len() {
            let slot = slot_of(&self.ids[h]);
            if let Some(s) = slot {
                self.handle_of_slot[s] = Some(h);
            }
            self.ego_of.push(slot);
        }
        self.bodies.clear();
        self.dv.clear();
        self.reads += 1;
        if self.last_speed.len() < self.ids.len() {
            self.last_speed.resize(self.ids.len(), (0, f64::NAN));
        }
        for c in self.cells.values_mut() {
            c.clear();
        }
        for v in &self.raw {
            // SUMO's acceleration of a vehicle is its speed change over the step.
            let dv = match self.last_speed.get_mut(v.handle) {
                Some(last) => {
                    let dv = if last.0 + 1 == self.reads {
                        v.speed - last.1
                    } else {
                        f64::NAN
                    };
                    *last = (self.reads, v.speed);
                    dv
                }
                None => f64::NAN,
            };
            let psi = angle_to_heading(v.angle);
            let (cx, cy) = front_to_centre(v.x, v.y, psi, v.length);
            let body = Body::new(
                cx,
                cy,
                psi,
                v.speed.max(0.0),
                v.length.max(0.01),
                v.width.max(0.01),
            );
            if !(cx.is_finite() && cy.is_finite()) {
                continue;
            }
            self.cells
                .entry(cell_of(cx, cy))
                .or_default()
                .push(self.bodies.len() as u32);
            self.bodies.push((body, v.stopped, v.handle));
            self.dv.push(dv);
        }
    }

    /// The id of a handle.
    pub fn id(&self, handle: usize) -> &str {
        &self.ids[handle]
    }

    /// The model-frame body of vehicle `id` in this step, if it is in the network.
    pub fn body_of(&self, id: &str) -> Option<Body> {
        self.bodies
            .iter()
            .find(|b| self.ids[b.2] == id)
            .map(|b| b.0)
    }

    /// Whether vehicle `id` is halted by a stop in this step (an obstacle).
    pub fn is_stopped(&self, id: &str) -> bool {
        self.bodies.iter().any(|b| b.1 && self.ids[b.2] == id)
    }

    /// Calls `f` with the index into `bodies` of every vehicle ego `slot` at `(x, y)`
    /// perceives within `radius` m: itself never, other egos only with [`Visibility::Everyone`].
    fn for_each_near(
        &self,
        slot: usize,
        x: f64,
        y: f64,
        radius: f64,
        vis: Visibility,
        mut f: impl FnMut(usize),
    ) {
        let me = self.handle_of_slot.get(slot).copied().flatten();
        let (c0, c1) = (
            cell_of(x - radius, y - radius),
            cell_of(x + radius, y + radius),
        );
        let r2 = radius * radius;
        for cx in c0.0..=c1.0 {
            for cy in c0.1..=c1.1 {
                let Some(list) = self.cells.get(&(cx, cy)) else {
                    continue;
                };
                for &k in list {
                    let (b, _, h) = self.bodies[k as usize];
                    if Some(h) == me || (vis == Visibility::Traffic && self.ego_of[h].is_some()) {
                        continue;
                    }
                    if (b.x - x).powi(2) + (b.y - y).powi(2) > r2 {
                        continue;
                    }
                    f(k as usize);
                }
            }
        }
    }

    /// Fills `scene` with what ego `slot` at `(x, y)` perceives within `radius` m: moving
    /// vehicles as road users, halted ones as obstacles; itself never, other egos only with
    /// [`Visibility::Everyone`].
    pub fn scene_for(
        &self,
        slot: usize,
        x: f64,
        y: f64,
        radius: f64,
        vis: Visibility,
        scene: &mut Scene,
    ) {
        scene.clear();
        self.for_each_near(slot, x, y, radius, vis, |k| {
            let (b, stopped, _) = self.bodies[k];
            // Bodies were checked finite and positive when built.
            let _ = if stopped {
                scene.push_obstacle(b)
            } else {
                scene.push_user(b)
            };
        });
    }

    /// Fills `out` with SUMO's moving vehicles (no ego, none halted by a stop) within `radius`
    /// m of ego `slot` at `(x, y)`, with their handles and speed changes since the previous
    /// read: what the overtaking and follower measures need.
    pub fn traffic_near(
        &self,
        slot: usize,
        x: f64,
        y: f64,
        radius: f64,
        out: &mut Vec<crate::metrics::Neighbour>,
    ) {
        out.clear();
        self.for_each_near(slot, x, y, radius, Visibility::Traffic, |k| {
            let (body, stopped, handle) = self.bodies[k];
            if !stopped {
                out.push(crate::metrics::Neighbour {
                    handle,
                    body,
                    dv: self.dv[k],
                });
            }
        });
    }
}
