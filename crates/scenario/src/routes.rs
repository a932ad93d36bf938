//! Routes, vehicle types and stopped vehicles (obstacles) from SUMO route and additional
//! files, and the file list of a `.sumocfg`.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::error::{Result, ScenarioError};
use crate::geometry::Point;
use crate::net::Network;
use crate::xml::{resolve, Element, ElementReader, Item};

/// SUMO's default vehicle type (`DEFAULT_VEHTYPE`) is 5 m long and 1.8 m wide.
const DEFAULT_LENGTH: f64 = 5.0;
const DEFAULT_WIDTH: f64 = 1.8;

/// A named route.
#[derive(Debug, Clone, PartialEq)]
pub struct Route {
    /// Route id.
    pub id: String,
    /// Edge ids in driving order.
    pub edges: Vec<String>,
}

/// The first stop of a vehicle on a lane.
#[derive(Debug, Clone, PartialEq)]
pub struct Stop {
    /// Lane id of the stop.
    pub lane: String,
    /// Position of the vehicle's front on the lane (SUMO's `endPos`), if given;
    /// negative values count back from the lane's end.
    pub end_pos: Option<f64>,
    /// Lateral offset from the lane centre, positive to the left (`posLat`).
    pub pos_lat: f64,
    /// Line of the `<stop>` element.
    pub line: usize,
}

/// A vehicle that holds a stop: SUMO treats it as an ordinary (stationary) vehicle, so
/// other vehicles collide with it.
#[derive(Debug, Clone, PartialEq)]
pub struct StoppedVehicle {
    /// Vehicle id.
    pub id: String,
    /// Vehicle length from its type, metres.
    pub length: f64,
    /// Vehicle width from its type, metres.
    pub width: f64,
    /// Its first stop.
    pub stop: Stop,
    /// File it was read from.
    pub file: PathBuf,
}

/// An obstacle located in the plane.
#[derive(Debug, Clone, PartialEq)]
pub struct Obstacle {
    /// Vehicle id.
    pub id: String,
    /// Centre of the obstacle.
    pub position: Point,
    /// Larger of the vehicle's length and width, metres.
    pub diameter: f64,
    /// Lane id it stands on.
    pub lane: String,
}

/// Everything this crate takes from route and additional files.
#[derive(Debug, Clone, Default)]
pub struct RouteSet {
    /// Named routes in file order.
    pub routes: Vec<Route>,
    /// Vehicles with a stop on a lane.
    pub stopped: Vec<StoppedVehicle>,
}

#[derive(Debug, Clone, Copy)]
struct VTypeSize {
    length: f64,
    width: f64,
}

impl RouteSet {
    /// Reads one or more route or additional files (vehicle types may be defined in an
    /// earlier file than the vehicles that use them, as SUMO allows).
    pub fn read(files: &[impl AsRef<Path>]) -> Result<Self> {
        let mut set = RouteSet::default();
        let mut vtypes: HashMap<String, VTypeSize> = HashMap::new();
        for f in files {
            set.read_file(f.as_ref(), &mut vtypes)?;
        }
        Ok(set)
    }

    fn read_file(&mut self, path: &Path, vtypes: &mut HashMap<String, VTypeSize>) -> Result<()> {
        let mut r = ElementReader::open(path)?;
        // The vehicle being read: element, its stop, its type.
        let mut vehicle: Option<(Element, Option<Stop>)> = None;
        while let Some(item) = r.next_item()? {
            let el = match item {
                Item::Open(el) => el,
                Item::Close { depth } => {
                    if depth == 1 {
                        if let Some((v, stop)) = vehicle.take() {
                            self.finish_vehicle(v, stop, vtypes, path)?;
                        }
                    }
                    continue;
                }
            };
            match (el.depth, el.name.as_str()) {
                (1, "vType") => {
                    let size = VTypeSize {
                        length: el.get_f64("length")?.unwrap_or(DEFAULT_LENGTH),
                        width: el.get_f64("width")?.unwrap_or(DEFAULT_WIDTH),
                    };
                    vtypes.insert(el.require("id")?.to_string(), size);
                }
                (1, "route") => {
                    if let Some(id) = el.get("id") {
                        let edges = el
                            .require("edges")?
                            .split_whitespace()
                            .map(str::to_string)
                            .collect();
                        self.routes.push(Route {
                            id: id.to_string(),
                            edges,
                        });
                    }
                }
                (1, "vehicle") => vehicle = Some((el, None)),
                (2, "stop") => {
                    if let Some((_, stop @ None)) = vehicle.as_mut() {
                        let lane = el.get("lane").ok_or_else(|| {
                            el.error(
                                "<stop> without a `lane` attribute: only lane stops \
                                 can be placed as obstacles"
                                    .into(),
                            )
                        })?;
                        *stop = Some(Stop {
                            lane: lane.to_string(),
                            end_pos: el.get_f64("endPos")?,
                            pos_lat: el.get_f64("posLat")?.unwrap_or(0.0),
                            line: el.line(),
                        });
                    }
                }
                _ => {}
            }
        }
        Ok(())
    }

    fn finish_vehicle(
        &mut self,
        v: Element,
        stop: Option<Stop>,
        vtypes: &HashMap<String, VTypeSize>,
        path: &Path,
    ) -> Result<()> {
        let Some(stop) = stop else {
            return Ok(());
        };
        let size = match v.get("type") {
            None => VTypeSize {
                length: DEFAULT_LENGTH,
                width: DEFAULT_WIDTH,
            },
            Some(t) => *vtypes.get(t).ok_or_else(|| {
                v.error(format!(
                    "vehicle uses vType {t:?}, which no file defines before it"
                ))
            })?,
        };
        self.stopped.push(StoppedVehicle {
            id: v.require("id")?.to_string(),
            length: size.length,
            width: size.width,
            stop,
            file: path.to_path_buf(),
        });
        Ok(())
    }

    /// The route with this id.
    pub fn route(&self, id: &str) -> Option<&Route> {
        self.routes.iter().find(|r| r.id == id)
    }

    /// The stopped vehicles located in the plane on `net`, in file order.
    pub fn obstacles(&self, net: &Network) -> Result<Vec<Obstacle>> {
        self.stopped
            .iter()
            .map(|v| {
                let err = |message: String| ScenarioError::Content {
                    path: v.file.clone(),
                    line: v.stop.line,
                    message,
                };
                let lane = net.lane(&v.stop.lane).ok_or_else(|| {
                    err(format!(
                        "vehicle {} stops on lane {}, which {} does not hold",
                        v.id,
                        v.stop.lane,
                        net.path().display()
                    ))
                })?;
                let end = match v.stop.end_pos {
                    None => lane.length,
                    Some(p) if p < 0.0 => lane.length + p,
                    Some(p) => p,
                };
                if !(0.0..=lane.length + 1e-6).contains(&end) {
                    return Err(err(format!(
                        "vehicle {} stops at endPos {end} outside lane {} (length {})",
                        v.id, lane.id, lane.length
                    )));
                }
                // endPos is the front; the obstacle's centre is half a length behind.
                let centre = (end - v.length / 2.0).max(0.0);
                let p = lane.point_at(centre);
                let psi = lane.heading_at(centre);
                let position = [
                    p[0] - v.stop.pos_lat * psi.sin(),
                    p[1] + v.stop.pos_lat * psi.cos(),
                ];
                Ok(Obstacle {
                    id: v.id.clone(),
                    position,
                    diameter: v.length.max(v.width),
                    lane: lane.id.clone(),
                })
            })
            .collect()
    }
}

/// The files named by a `.sumocfg`, resolved against the config's folder.
#[derive(Debug, Clone)]
pub struct SumoConfig {
    /// The config file.
    pub path: PathBuf,
    /// `net-file`.
    pub net: PathBuf,
    /// `route-files`.
    pub routes: Vec<PathBuf>,
    /// `additional-files`.
    pub additionals: Vec<PathBuf>,
}

impl SumoConfig {
    /// Reads a config file, or the only `*.sumocfg` in a folder.
    pub fn read(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let path = if path.is_dir() {
            find_config(path)?
        } else {
            path.to_path_buf()
        };
        let mut r = ElementReader::open(&path)?;
        let (mut net, mut routes, mut additionals) = (None, Vec::new(), Vec::new());
        let list = |v: &str| -> Vec<PathBuf> {
            v.split([',', ' '])
                .filter(|s| !s.is_empty())
                .map(|s| resolve(&path, s))
                .collect()
        };
        while let Some(item) = r.next_item()? {
            if let Item::Open(el) = item {
                match el.name.as_str() {
                    "net-file" => net = Some(resolve(&path, el.require("value")?)),
                    "route-files" => routes = list(el.require("value")?),
                    "additional-files" => additionals = list(el.require("value")?),
                    _ => {}
                }
            }
        }
        let net = net.ok_or_else(|| ScenarioError::File {
            path: path.clone(),
            message: "the config names no net-file".into(),
        })?;
        Ok(Self {
            path,
            net,
            routes,
            additionals,
        })
    }

    /// Route files then additional files, the order SUMO loads vehicle types in.
    pub fn vehicle_files(&self) -> Vec<PathBuf> {
        self.additionals
            .iter()
            .chain(&self.routes)
            .cloned()
            .collect()
    }
}

fn find_config(dir: &Path) -> Result<PathBuf> {
    let entries = std::fs::read_dir(dir).map_err(|e| ScenarioError::io(dir, e))?;
    let mut found: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "sumocfg"))
        .collect();
    found.sort();
    match found.len() {
        1 => Ok(found.remove(0)),
        0 => Err(ScenarioError::File {
            path: dir.to_path_buf(),
            message: "no .sumocfg file in this folder".into(),
        }),
        _ => Err(ScenarioError::File {
            path: dir.to_path_buf(),
            message: format!(
                "{} .sumocfg files in this folder; name one of them",
                found.len()
            ),
        }),
    }
}
