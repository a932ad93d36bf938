//! # riskfield-bridge
//!
//! The only crate that touches Python: [`LibsumoSim`] embeds CPython (Debian's
//! `/usr/bin/python3`, the interpreter Debian's `libsumo` package is built for; `PYO3_PYTHON`
//! in `.cargo/config.toml`) and implements [`riskfield_cosim::TrafficSim`] over `libsumo`.
//!
//! Every trait call is one call into a small embedded Python helper (`helper.py`) that loops
//! over the vehicles on the Python side, so a step costs a constant number of Rust/Python
//! crossings: one bulk read of all subscribed egos, one read of the traffic (every vehicle, or
//! with context subscriptions those near the egos), one bulk placement. Debian's `libsumo`
//! (`/usr/lib/python3/dist-packages`) is preferred; a pip-installed `libsumo` is the fallback.
//!
//! libsumo is one simulation per process and not thread-safe: create one [`LibsumoSim`] per
//! process and run parallel work in separate processes.
//!
//! User guide: `docs/src/sumo.md` in the repository (an mdBook: `mdbook build docs`).
#![deny(missing_docs)]

use pyo3::prelude::*;
use pyo3::types::{PyList, PyModule, PyTuple};
use riskfield_cosim::{
    CollisionEvent, DrivenStart, InsideTimes, Placement, ReplayPose, Reported, SimError,
    TrafficSim, TrafficVehicle, VehicleSpec,
};
use std::ffi::CString;
use std::sync::atomic::{AtomicBool, Ordering};

/// Set once a simulation was started in this process. SUMO 1.15's libsumo does not reset all
/// of its global state on `close()`: a second `start()` after vehicles were moved with
/// `moveToXY` crashes (SIGSEGV in `MSVehicle::Influencer::postProcessRemoteControl`). So the
/// bridge allows one simulation per process, as the batch runner uses it.
static STARTED: AtomicBool = AtomicBool::new(false);

const HELPER: &str = include_str!("helper.py");

/// The install command printed when SUMO or libsumo is missing.
pub const INSTALL_HINT: &str = "apt-get install -y --no-install-recommends sumo sumo-tools (or: /usr/bin/python3 -m pip install libsumo eclipse-sumo)";

/// How the bridge reaches SUMO.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    /// libsumo: SUMO inside this process, no GUI (the default).
    Libsumo,
    /// TraCI: SUMO (or `sumo-gui`, to watch the egos) as a separate process over a socket.
    Traci,
}

/// SUMO through libsumo in this process (or, with [`Backend::Traci`], over TraCI).
pub struct LibsumoSim {
    helper: Py<PyModule>,
    /// The helper functions called every step, looked up once.
    per_step: PerStep,
    started: bool,
    flat: Vec<f64>,
    /// Simulation time returned by the last step (so `time()` after a step costs no call).
    time: Option<f64>,
}

struct PerStep {
    step: Py<PyAny>,
    read: Py<PyAny>,
    place: Py<PyAny>,
    collisions: Py<PyAny>,
    traffic: Py<PyAny>,
}

fn sumo_err(py: Python<'_>, call: &str, e: PyErr) -> SimError {
    let message = e.value(py).to_string();
    SimError::Sumo {
        call: call.to_owned(),
        message: if message.is_empty() {
            e.to_string()
        } else {
            message
        },
    }
}

impl LibsumoSim {
    /// Embeds Python and imports libsumo; a missing libsumo is [`SimError::Missing`] with the
    /// install command.
    pub fn new() -> Result<Self, SimError> {
        Self::with_backend(Backend::Libsumo)
    }

    /// SUMO through `backend`: libsumo in this process, or TraCI to a separate `sumo` /
    /// `sumo-gui` process (the binary is the first element of [`TrafficSim::start`]'s
    /// command line). Both run the same helper, so the same reads and placements.
    pub fn with_backend(backend: Backend) -> Result<Self, SimError> {
        let (chooser, what) = match backend {
            Backend::Libsumo => ("use_libsumo", "libsumo (SUMO's Python package)"),
            Backend::Traci => ("use_traci", "traci (SUMO's Python package)"),
        };
        Python::with_gil(|py| {
            let code = CString::new(HELPER).expect("helper has no NUL");
            let import_err = |e: PyErr| {
                let msg = e.value(py).to_string();
                if e.is_instance_of::<pyo3::exceptions::PyImportError>(py) {
                    SimError::Missing {
                        what: what.into(),
                        detail: format!(
                            "python {} says: {msg}",
                            py.version().split_whitespace().next().unwrap_or("?")
                        ),
                        install: INSTALL_HINT.into(),
                    }
                } else {
                    SimError::Sumo {
                        call: format!("import {}", &what[..what.find(' ').unwrap_or(what.len())]),
                        message: msg,
                    }
                }
            };
            let module =
                PyModule::from_code(py, &code, c"riskfield_helper.py", c"riskfield_helper")
                    .map_err(import_err)?;
            module
                .getattr(chooser)
                .and_then(|f| f.call0())
                .map_err(import_err)?;
            let get = |name: &str| {
                module
                    .getattr(name)
                    .map(Bound::unbind)
                    .map_err(|e| sumo_err(py, name, e))
            };
            let per_step = PerStep {
                step: get("step")?,
                read: get("read")?,
                place: get("place")?,
                collisions: get("collisions")?,
                traffic: get("read_traffic")?,
            };
            Ok(Self {
                helper: module.unbind(),
                per_step,
                started: false,
                flat: Vec::new(),
                time: None,
            })
        })
    }

    /// Where the imported libsumo lives (Debian's or pip's).
    pub fn libsumo_origin(&self) -> Result<String, SimError> {
        self.call0("origin")
    }

    fn call0<T: for<'py> FromPyObject<'py>>(&self, name: &str) -> Result<T, SimError> {
        Python::with_gil(|py| {
            self.helper
                .bind(py)
                .getattr(name)
                .and_then(|f| f.call0())
                .and_then(|r| r.extract())
                .map_err(|e| sumo_err(py, name, e))
        })
    }
}

impl LibsumoSim {
    /// Replay: steps to one step before `t`, places the vehicles of one FCD record
    /// `(id, vType, x, y, angle, speed)` (SUMO's frame; vehicles not in it leave), then steps
    /// once, so that the simulation shows the record of time `t`. `egos` get the egos' colour.
    pub fn replay_frame(
        &mut self,
        t: f64,
        frame: &[(String, String, f64, f64, f64, f64)],
        egos: &[String],
    ) -> Result<f64, SimError> {
        Python::with_gil(|py| {
            let ids: Vec<&str> = frame.iter().map(|f| f.0.as_str()).collect();
            let types: Vec<&str> = frame.iter().map(|f| f.1.as_str()).collect();
            let xs: Vec<f64> = frame.iter().map(|f| f.2).collect();
            let ys: Vec<f64> = frame.iter().map(|f| f.3).collect();
            let an: Vec<f64> = frame.iter().map(|f| f.4).collect();
            let sp: Vec<f64> = frame.iter().map(|f| f.5).collect();
            let egos = pyo3::types::PySet::new(py, egos).map_err(|e| sumo_err(py, "replay", e))?;
            self.helper
                .bind(py)
                .getattr("replay_frame")
                .and_then(|f| f.call1((t, ids, types, xs, ys, an, sp, egos)))
                .and_then(|r| r.extract::<f64>())
                .map_err(|e| sumo_err(py, "replay (vehicle.add/moveToXY)", e))
        })
    }

    /// Centres sumo-gui's main view on `(x, y)` (SUMO's frame) at `zoom` (percent).
    pub fn focus(&mut self, x: f64, y: f64, zoom: f64) -> Result<(), SimError> {
        Python::with_gil(|py| {
            self.helper
                .bind(py)
                .getattr("focus")
                .and_then(|f| f.call1((x, y, zoom)))
                .map(|_| ())
                .map_err(|e| sumo_err(py, "gui.setOffset/setZoom", e))
        })
    }

    /// A screenshot of sumo-gui's main view to `path` (PNG), written during one more step.
    pub fn screenshot(&mut self, path: &std::path::Path) -> Result<(), SimError> {
        let p = path.to_string_lossy().into_owned();
        Python::with_gil(|py| {
            self.helper
                .bind(py)
                .getattr("screenshot")
                .and_then(|f| f.call1((p,)))
                .map(|_| ())
                .map_err(|e| sumo_err(py, "gui.screenshot", e))
        })
    }
}

impl TrafficSim for LibsumoSim {
    fn start(&mut self, args: &[String]) -> Result<(), SimError> {
        if STARTED.swap(true, Ordering::SeqCst) {
            return Err(SimError::Sumo {
                call: "start".into(),
                message: "libsumo runs one simulation per process (a second start crashes SUMO 1.15); run each simulation in its own process".into(),
            });
        }
        Python::with_gil(|py| {
            let list = PyList::new(py, args).map_err(|e| sumo_err(py, "start", e))?;
            self.helper
                .bind(py)
                .getattr("start")
                .and_then(|f| f.call1((list,)))
                .map(|_| ())
                .map_err(|e| sumo_err(py, "start", e))
        })?;
        self.started = true;
        self.time = None;
        Ok(())
    }

    fn time(&mut self) -> Result<f64, SimError> {
        match self.time {
            Some(t) => Ok(t),
            None => self.call0("time"),
        }
    }

    fn step(&mut self) -> Result<(), SimError> {
        self.time = None;
        let t = Python::with_gil(|py| {
            self.per_step
                .step
                .bind(py)
                .call0()
                .and_then(|r| r.extract::<f64>())
                .map_err(|e| sumo_err(py, "simulationStep", e))
        })?;
        self.time = Some(t);
        Ok(())
    }

    fn add_vehicle(&mut self, s: &VehicleSpec) -> Result<(), SimError> {
        Python::with_gil(|py| {
            let args = (
                s.id.as_str(),
                s.route.as_str(),
                s.vtype.as_str(),
                s.depart,
                s.depart_pos,
                s.depart_speed,
                s.depart_lane,
                s.external,
            );
            self.helper
                .bind(py)
                .getattr("add")
                .and_then(|f| f.call1(args))
                .map(|_| ())
                .map_err(|e| sumo_err(py, &format!("vehicle.add({})", s.id), e))
        })
    }

    fn watch(&mut self, ids: &[String]) -> Result<(), SimError> {
        Python::with_gil(|py| {
            let list = PyList::new(py, ids).map_err(|e| sumo_err(py, "watch", e))?;
            self.helper
                .bind(py)
                .getattr("watch")
                .and_then(|f| f.call1((list,)))
                .map(|_| ())
                .map_err(|e| sumo_err(py, "vehicle.subscribe", e))
        })
    }

    fn read_states(&mut self, out: &mut Vec<Option<Reported>>) -> Result<(), SimError> {
        let flat = &mut self.flat;
        Python::with_gil(|py| -> Result<(), SimError> {
            let r = self
                .per_step
                .read
                .bind(py)
                .call0()
                .map_err(|e| sumo_err(py, "read subscriptions", e))?;
            let list = r.downcast::<PyList>().map_err(|e| SimError::Sumo {
                call: "read subscriptions".into(),
                message: e.to_string(),
            })?;
            flat.clear();
            for item in list.iter() {
                flat.push(
                    item.extract::<f64>()
                        .map_err(|e| sumo_err(py, "read subscriptions", e))?,
                );
            }
            Ok(())
        })?;
        out.clear();
        // present, x, y, angle, speed, on_road, lane limit, speed factor, max speed (the
        // last three 0 when unknown; helper.py `read`).
        let known = |v: f64| (v > 0.0).then_some(v);
        out.extend(self.flat.chunks_exact(9).map(|c| {
            (c[0] != 0.0).then_some(Reported {
                lane_speed_limit: known(c[6]),
                speed_factor: known(c[7]),
                max_speed: known(c[8]),
                ..Reported::at(c[1], c[2], c[3], c[4], c[5] != 0.0)
            })
        }));
        Ok(())
    }

    fn read_traffic(
        &mut self,
        ids: &mut Vec<String>,
        out: &mut Vec<TrafficVehicle>,
    ) -> Result<(), SimError> {
        let flat = &mut self.flat;
        let err = |e: String| SimError::Sumo {
            call: "read traffic".into(),
            message: e,
        };
        Python::with_gil(|py| -> Result<(), SimError> {
            let r = self
                .per_step
                .traffic
                .bind(py)
                .call0()
                .map_err(|e| sumo_err(py, "read traffic", e))?;
            let (fresh, list): (Bound<'_, PyList>, Bound<'_, PyList>) =
                r.extract().map_err(|e| sumo_err(py, "read traffic", e))?;
            for id in fresh.iter() {
                ids.push(
                    id.extract::<String>()
                        .map_err(|e| sumo_err(py, "read traffic", e))?,
                );
            }
            flat.clear();
            for item in list.iter() {
                flat.push(item.extract::<f64>().map_err(|e| err(e.to_string()))?);
            }
            Ok(())
        })?;
        TrafficVehicle::decode_rows(&self.flat, out);
        Ok(())
    }

    fn perceive_near_watched(&mut self, radius: f64) -> Result<(), SimError> {
        Python::with_gil(|py| {
            self.helper
                .bind(py)
                .getattr("perceive_near")
                .and_then(|f| f.call1((radius,)))
                .map(|_| ())
                .map_err(|e| sumo_err(py, "vehicle.subscribeContext", e))
        })
    }

    fn place(&mut self, p: &[Placement]) -> Result<(), SimError> {
        if p.is_empty() {
            return Ok(());
        }
        Python::with_gil(|py| {
            let slots: Vec<usize> = p.iter().map(|q| q.slot).collect();
            let xs: Vec<f64> = p.iter().map(|q| q.x).collect();
            let ys: Vec<f64> = p.iter().map(|q| q.y).collect();
            let an: Vec<f64> = p.iter().map(|q| q.angle).collect();
            let sp: Vec<f64> = p.iter().map(|q| q.speed).collect();
            self.per_step
                .place
                .bind(py)
                .call1((slots, xs, ys, an, sp))
                .map(|_| ())
                .map_err(|e| sumo_err(py, "vehicle.moveToXY/setSpeed", e))
        })
    }

    fn remove(&mut self, slot: usize) -> Result<(), SimError> {
        Python::with_gil(|py| {
            self.helper
                .bind(py)
                .getattr("remove")
                .and_then(|f| f.call1((slot,)))
                .map(|_| ())
                .map_err(|e| sumo_err(py, "vehicle.remove", e))
        })
    }

    fn hand_back(&mut self, slot: usize) -> Result<(), SimError> {
        Python::with_gil(|py| {
            self.helper
                .bind(py)
                .getattr("hand_back")
                .and_then(|f| f.call1((slot,)))
                .map(|_| ())
                .map_err(|e| sumo_err(py, "hand_back (vehicle.setSpeedMode/setSpeed)", e))
        })
    }

    fn take_over(&mut self, slot: usize) -> Result<(), SimError> {
        Python::with_gil(|py| {
            self.helper
                .bind(py)
                .getattr("take_over")
                .and_then(|f| f.call1((slot,)))
                .map(|_| ())
                .map_err(|e| sumo_err(py, "take_over", e))
        })
    }

    fn collisions(&mut self, out: &mut Vec<CollisionEvent>) -> Result<(), SimError> {
        out.clear();
        Python::with_gil(|py| {
            let r = self
                .per_step
                .collisions
                .bind(py)
                .call0()
                .map_err(|e| sumo_err(py, "simulation.getCollisions", e))?;
            let list = r.downcast::<PyList>().map_err(|e| SimError::Sumo {
                call: "simulation.getCollisions".into(),
                message: e.to_string(),
            })?;
            for item in list.iter() {
                let t = item.downcast::<PyTuple>().map_err(|e| SimError::Sumo {
                    call: "simulation.getCollisions".into(),
                    message: e.to_string(),
                })?;
                let (collider, victim, kind, lane): (String, String, String, String) = t
                    .extract()
                    .map_err(|e| sumo_err(py, "simulation.getCollisions", e))?;
                out.push(CollisionEvent {
                    collider,
                    victim,
                    kind,
                    lane,
                });
            }
            Ok(())
        })
    }

    fn place_replayed(&mut self, f: &[ReplayPose]) -> Result<(), SimError> {
        Python::with_gil(|py| {
            let ids: Vec<&str> = f.iter().map(|p| p.id.as_str()).collect();
            let col = |g: fn(&ReplayPose) -> f64| f.iter().map(g).collect::<Vec<f64>>();
            let args = (
                ids,
                col(|p| p.x),
                col(|p| p.y),
                col(|p| p.angle),
                col(|p| p.speed),
                col(|p| p.length),
                col(|p| p.width),
            );
            self.helper
                .bind(py)
                .getattr("place_replayed")
                .and_then(|h| h.call1(args))
                .map(|_| ())
                .map_err(|e| sumo_err(py, "replay (vehicle.add/moveToXY)", e))
        })
    }

    fn add_driven(&mut self, s: &DrivenStart) -> Result<(), SimError> {
        Python::with_gil(|py| {
            let p = &s.pose;
            let args = (
                s.id.as_str(),
                s.vtype.as_str(),
                s.route.clone(),
                p.x,
                p.y,
                p.angle,
                p.speed,
                p.length,
                p.width,
            );
            self.helper
                .bind(py)
                .getattr("add_driven")
                .and_then(|h| h.call1(args))
                .map(|_| ())
                .map_err(|e| sumo_err(py, &format!("vehicle.add/moveToXY({})", s.id), e))
        })
    }

    fn release(&mut self, id: &str) -> Result<(), SimError> {
        Python::with_gil(|py| {
            self.helper
                .bind(py)
                .getattr("release")
                .and_then(|h| h.call1((id,)))
                .map(|_| ())
                .map_err(|e| sumo_err(py, &format!("vehicle.setSpeed({id}, -1)"), e))
        })
    }

    fn read_vehicle(&mut self, id: &str) -> Result<Option<Reported>, SimError> {
        Python::with_gil(|py| {
            let r: (f64, f64, f64, f64, f64, f64) = self
                .helper
                .bind(py)
                .getattr("read_vehicle")
                .and_then(|h| h.call1((id,)))
                .and_then(|r| r.extract())
                .map_err(|e| sumo_err(py, &format!("read {id}"), e))?;
            Ok((r.0 != 0.0).then_some(Reported::at(r.1, r.2, r.3, r.4, r.5 != 0.0)))
        })
    }

    fn clear_replay(&mut self) -> Result<(), SimError> {
        Python::with_gil(|py| {
            self.helper
                .bind(py)
                .getattr("clear_vehicles")
                .and_then(|h| h.call0())
                .map(|_| ())
                .map_err(|e| sumo_err(py, "vehicle.remove", e))
        })
    }

    fn take_inside(&mut self) -> InsideTimes {
        let (read, place): (f64, f64) = self.call0("take_inside").unwrap_or((0.0, 0.0));
        InsideTimes { read, place }
    }

    fn close(&mut self) -> Result<(), SimError> {
        if !self.started {
            return Ok(());
        }
        self.started = false;
        self.time = None;
        Python::with_gil(|py| {
            self.helper
                .bind(py)
                .getattr("close")
                .and_then(|f| f.call0())
                .map(|_| ())
                .map_err(|e| sumo_err(py, "close", e))
        })
    }
}

impl Drop for LibsumoSim {
    fn drop(&mut self) {
        if self.started {
            let _ = self.close();
        }
    }
}
