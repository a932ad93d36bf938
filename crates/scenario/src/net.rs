//! A streaming reader for SUMO `.net.xml` networks and lane centre lines along routes.
//!
//! SUMO shortens lanes at junctions and joins them by internal lanes, so the centre line
//! a driver follows along a route is the route's lane shapes chained through the internal
//! lanes named by the connections' `via` attributes ([`Network::route_centerline`]).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::error::{Result, ScenarioError};
use crate::geometry::{Point, Polyline};
use crate::xml::{ElementReader, Item};

/// SUMO's default lane width when a lane has no `width` attribute.
pub const SUMO_DEFAULT_LANE_WIDTH: f64 = 3.2;

/// An edge's role in the network.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum EdgeFunction {
    /// An ordinary road edge.
    Normal,
    /// A lane group inside a junction (ids start with `:`).
    Internal,
    /// Any other function SUMO writes (`walkingarea`, `crossing`, ...).
    Other(String),
}

/// One lane.
#[derive(Debug, Clone)]
pub struct Lane {
    /// Lane id, e.g. `e3_0`.
    pub id: String,
    /// Index from the right, 0 = rightmost.
    pub index: usize,
    /// Width in metres.
    pub width: f64,
    /// SUMO's lane length; lane positions run from 0 to this value.
    pub length: f64,
    /// Speed limit in m/s.
    pub speed: f64,
    /// Centre line.
    pub shape: Polyline,
}

impl Lane {
    /// The point at lane position `pos` (SUMO's position along the lane, 0..length).
    ///
    /// SUMO maps a position to the shape in proportion when the lane's length differs
    /// from its shape's geometric length (lanes of a curved edge share one length).
    pub fn point_at(&self, pos: f64) -> Point {
        self.shape.point_at(self.geometric(pos))
    }

    /// Heading at lane position `pos` (radians, counter-clockwise from +x).
    pub fn heading_at(&self, pos: f64) -> f64 {
        self.shape.heading_at(self.geometric(pos))
    }

    fn geometric(&self, pos: f64) -> f64 {
        let geo = self.shape.length();
        if self.length > 0.0 {
            pos * geo / self.length
        } else {
            pos
        }
    }
}

/// One edge with its lanes sorted by index.
#[derive(Debug, Clone)]
pub struct Edge {
    /// Edge id.
    pub id: String,
    /// Role of the edge.
    pub function: EdgeFunction,
    /// From node (absent on internal edges).
    pub from: Option<String>,
    /// To node (absent on internal edges).
    pub to: Option<String>,
    /// Lanes, index 0 first.
    pub lanes: Vec<Lane>,
}

/// A lane-to-lane connection.
#[derive(Debug, Clone)]
pub struct Connection {
    /// Incoming edge id.
    pub from: String,
    /// Outgoing edge id.
    pub to: String,
    /// Incoming lane index.
    pub from_lane: usize,
    /// Outgoing lane index.
    pub to_lane: usize,
    /// Internal lane id the connection runs through, if any.
    pub via: Option<String>,
}

/// A road network read from a `.net.xml` file.
#[derive(Debug, Clone)]
pub struct Network {
    path: PathBuf,
    edges: Vec<Edge>,
    by_id: HashMap<String, usize>,
    connections: Vec<Connection>,
    /// Connections leaving each (edge, lane index).
    outgoing: HashMap<(String, usize), Vec<usize>>,
}

impl Network {
    /// Reads a network file.
    pub fn read(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let mut r = ElementReader::open(path)?;
        let mut edges: Vec<Edge> = Vec::new();
        let mut connections = Vec::new();
        let mut root_checked = false;
        // Depth of the edge being read, if inside one.
        let mut in_edge = false;
        while let Some(item) = r.next_item()? {
            let el = match item {
                Item::Open(el) => el,
                Item::Close { depth } => {
                    if depth == 1 {
                        in_edge = false;
                    }
                    continue;
                }
            };
            if !root_checked {
                if el.name != "net" {
                    return Err(el.error(format!(
                        "root element is <{}>, not <net>: not a SUMO network",
                        el.name
                    )));
                }
                root_checked = true;
                continue;
            }
            match (el.depth, el.name.as_str()) {
                (1, "edge") => {
                    let id = el.require("id")?.to_string();
                    let function = match el.get("function") {
                        None | Some("normal") => EdgeFunction::Normal,
                        Some("internal") => EdgeFunction::Internal,
                        Some(other) => EdgeFunction::Other(other.to_string()),
                    };
                    edges.push(Edge {
                        id,
                        function,
                        from: el.get("from").map(str::to_string),
                        to: el.get("to").map(str::to_string),
                        lanes: Vec::new(),
                    });
                    in_edge = true;
                }
                (2, "lane") if in_edge => {
                    let shape = el.require_shape("shape")?;
                    let lane = Lane {
                        id: el.require("id")?.to_string(),
                        index: el.require_usize("index")?,
                        width: el.get_f64("width")?.unwrap_or(SUMO_DEFAULT_LANE_WIDTH),
                        length: el.require_f64("length")?,
                        speed: el.require_f64("speed")?,
                        shape: Polyline::new(shape),
                    };
                    if lane.width <= 0.0 || lane.length < 0.0 {
                        return Err(el.error(format!(
                            "lane {} has width {} and length {}: both must be positive",
                            lane.id, lane.width, lane.length
                        )));
                    }
                    edges.last_mut().expect("in_edge").lanes.push(lane);
                }
                (1, "connection") => {
                    connections.push(Connection {
                        from: el.require("from")?.to_string(),
                        to: el.require("to")?.to_string(),
                        from_lane: el.require_usize("fromLane")?,
                        to_lane: el.require_usize("toLane")?,
                        via: el.get("via").map(str::to_string),
                    });
                }
                _ => {}
            }
        }
        let mut by_id = HashMap::new();
        for (i, e) in edges.iter_mut().enumerate() {
            e.lanes.sort_by_key(|l| l.index);
            if by_id.insert(e.id.clone(), i).is_some() {
                return Err(ScenarioError::File {
                    path: path.to_path_buf(),
                    message: format!("edge {} is defined twice", e.id),
                });
            }
        }
        let mut outgoing: HashMap<(String, usize), Vec<usize>> = HashMap::new();
        for (i, c) in connections.iter().enumerate() {
            outgoing
                .entry((c.from.clone(), c.from_lane))
                .or_default()
                .push(i);
        }
        Ok(Self {
            path: path.to_path_buf(),
            edges,
            by_id,
            connections,
            outgoing,
        })
    }

    /// The file the network was read from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// All edges, internal ones included, in file order.
    pub fn edges(&self) -> &[Edge] {
        &self.edges
    }

    /// All connections in file order.
    pub fn connections(&self) -> &[Connection] {
        &self.connections
    }

    /// The edge with this id.
    pub fn edge(&self, id: &str) -> Option<&Edge> {
        self.by_id.get(id).map(|&i| &self.edges[i])
    }

    /// The lane with this id (`EDGE_INDEX`; edge ids may themselves hold `_`).
    pub fn lane(&self, lane_id: &str) -> Option<&Lane> {
        let (edge, index) = lane_id.rsplit_once('_')?;
        let index: usize = index.parse().ok()?;
        self.edge(edge)?.lanes.iter().find(|l| l.index == index)
    }

    fn route_error(&self, message: String) -> ScenarioError {
        ScenarioError::Route {
            path: self.path.clone(),
            message,
        }
    }

    /// The lanes a driver follows along `route` starting on lane index `lane`, with the
    /// internal lanes between them, in driving order.
    ///
    /// At each junction the connection from the current lane to the next edge whose
    /// target lane index is closest to `lane` is taken; a route that needs a lane change
    /// (no connection from the current lane to the next edge) is an error that says which
    /// lanes do connect.
    pub fn route_lanes(&self, route: &[impl AsRef<str>], lane: usize) -> Result<Vec<&Lane>> {
        let Some(first) = route.first() else {
            return Err(self.route_error("the route holds no edges".into()));
        };
        let first = first.as_ref();
        let edge = self
            .edge(first)
            .ok_or_else(|| self.route_error(format!("edge {first} is not in the network")))?;
        let mut current = edge.lanes.iter().find(|l| l.index == lane).ok_or_else(|| {
            self.route_error(format!(
                "edge {first} has {} lane(s); there is no lane index {lane}",
                edge.lanes.len()
            ))
        })?;
        let mut out = vec![current];
        for pair in route.windows(2) {
            let (from, to) = (pair[0].as_ref(), pair[1].as_ref());
            if self.edge(to).is_none() {
                return Err(self.route_error(format!("edge {to} is not in the network")));
            }
            let from_index = current.index;
            let candidates: Vec<&Connection> = self
                .outgoing
                .get(&(from.to_string(), from_index))
                .into_iter()
                .flatten()
                .map(|&i| &self.connections[i])
                .filter(|c| c.to == to)
                .collect();
            let Some(conn) = candidates
                .iter()
                .min_by_key(|c| (c.to_lane.abs_diff(lane), c.to_lane))
            else {
                let mut lanes: Vec<usize> = self
                    .connections
                    .iter()
                    .filter(|c| c.from == from && c.to == to)
                    .map(|c| c.from_lane)
                    .collect();
                lanes.sort_unstable();
                lanes.dedup();
                let message = if lanes.is_empty() {
                    format!("edge {from} does not connect to edge {to}")
                } else {
                    format!(
                        "lane {from}_{from_index} does not connect to edge {to}; \
                         lane(s) {lanes:?} of {from} do (choose another lane index)"
                    )
                };
                return Err(self.route_error(message));
            };
            // Follow the chain of internal lanes through the junction.
            let mut via = conn.via.clone();
            let mut hops = 0;
            while let Some(v) = via {
                let internal = self.lane(&v).ok_or_else(|| {
                    self.route_error(format!("connection {from}->{to} runs via unknown lane {v}"))
                })?;
                out.push(internal);
                let (edge_id, _) = v.rsplit_once('_').expect("lane id parsed above");
                via = self
                    .outgoing
                    .get(&(edge_id.to_string(), internal.index))
                    .into_iter()
                    .flatten()
                    .map(|&i| &self.connections[i])
                    .find(|c| c.to == to || c.to.starts_with(':'))
                    .and_then(|c| c.via.clone());
                hops += 1;
                if hops > 16 {
                    return Err(self.route_error(format!(
                        "internal lanes between {from} and {to} form a loop"
                    )));
                }
            }
            current = self
                .edge(to)
                .expect("checked above")
                .lanes
                .iter()
                .find(|l| l.index == conn.to_lane)
                .ok_or_else(|| {
                    self.route_error(format!("connection {from}->{to} names a missing lane"))
                })?;
            out.push(current);
        }
        Ok(out)
    }

    /// The centre line of lane index `lane` along `route`, chained through the junctions.
    pub fn route_centerline(&self, route: &[impl AsRef<str>], lane: usize) -> Result<Polyline> {
        let lanes = self.route_lanes(route, lane)?;
        let mut line = Polyline::new([]);
        for l in lanes {
            line.extend(l.shape.points().iter().copied());
        }
        if line.points().len() < 2 {
            return Err(
                self.route_error("the route's centre line has fewer than two points".into())
            );
        }
        Ok(line)
    }
}
