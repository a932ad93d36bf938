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
                    if shape.len() < 2 {
                        // SUMO itself refuses such a network; a course built from it would
                        // splice a spurious vertex into the centre line.
                        return Err(el.error(format!(
                            "lane {} has a shape of {} point; a lane shape needs at least 2",
                            el.get("id").unwrap_or("?"),
                            shape.len()
                        )));
                    }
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
    /// The driver never changes lanes: a backward pass finds, for every edge of the route,
    /// the lanes from which the rest of the route can be driven by connections alone
    /// (lanes may widen or narrow at junctions). At each junction the connection from the
    /// current lane into such a lane of the next edge is taken, preferring the target lane
    /// index closest to `lane`. A start lane that cannot follow the route is an error that
    /// says which lanes can.
    pub fn route_lanes(&self, route: &[impl AsRef<str>], lane: usize) -> Result<Vec<&Lane>> {
        if route.is_empty() {
            return Err(self.route_error("the route holds no edges".into()));
        }
        let mut edges = Vec::with_capacity(route.len());
        for id in route {
            let id = id.as_ref();
            edges.push(
                self.edge(id)
                    .ok_or_else(|| self.route_error(format!("edge {id} is not in the network")))?,
            );
        }
        // Connections from lane `index` of edge `from` to edge `to`.
        let links = |from: &Edge, index: usize, to: &Edge| -> Vec<&Connection> {
            self.outgoing
                .get(&(from.id.clone(), index))
                .into_iter()
                .flatten()
                .map(|&i| &self.connections[i])
                .filter(|c| c.to == to.id)
                .collect()
        };
        // viable[i]: lane indices of edge i from which the rest of the route is drivable.
        let n = edges.len();
        let mut viable: Vec<Vec<usize>> = vec![Vec::new(); n];
        viable[n - 1] = edges[n - 1].lanes.iter().map(|l| l.index).collect();
        for i in (0..n - 1).rev() {
            viable[i] = edges[i]
                .lanes
                .iter()
                .map(|l| l.index)
                .filter(|&k| {
                    links(edges[i], k, edges[i + 1])
                        .iter()
                        .any(|c| viable[i + 1].contains(&c.to_lane))
                })
                .collect();
            if viable[i].is_empty() {
                let (from, to) = (&edges[i].id, &edges[i + 1].id);
                let connected = self
                    .connections
                    .iter()
                    .any(|c| &c.from == from && &c.to == to);
                let message = if connected {
                    format!(
                        "no lane of edge {from} leads on to the end of the route without a lane change"
                    )
                } else {
                    format!("edge {from} does not connect to edge {to}")
                };
                return Err(self.route_error(message));
            }
        }
        let first = edges[0];
        let mut current = first
            .lanes
            .iter()
            .find(|l| l.index == lane)
            .ok_or_else(|| {
                self.route_error(format!(
                    "edge {} has {} lane(s); there is no lane index {lane}",
                    first.id,
                    first.lanes.len()
                ))
            })?;
        if !viable[0].contains(&lane) {
            return Err(self.route_error(format!(
                "lane {} cannot follow the route without a lane change; lane index(es) {:?} can",
                current.id, viable[0]
            )));
        }
        let mut out = vec![current];
        for i in 0..n - 1 {
            let (from, to) = (edges[i], edges[i + 1]);
            let conn = links(from, current.index, to)
                .into_iter()
                .filter(|c| viable[i + 1].contains(&c.to_lane))
                .min_by_key(|c| (c.to_lane.abs_diff(lane), c.to_lane))
                .expect("the backward pass kept only lanes with such a connection");
            // Follow the chain of internal lanes through the junction.
            let mut via = conn.via.clone();
            let mut hops = 0;
            while let Some(v) = via {
                let internal = self.lane(&v).ok_or_else(|| {
                    self.route_error(format!(
                        "connection {}->{} runs via unknown lane {v}",
                        from.id, to.id
                    ))
                })?;
                out.push(internal);
                let (edge_id, _) = v.rsplit_once('_').expect("lane id parsed above");
                via = self
                    .outgoing
                    .get(&(edge_id.to_string(), internal.index))
                    .into_iter()
                    .flatten()
                    .map(|&i| &self.connections[i])
                    .find(|c| c.to == to.id)
                    .and_then(|c| c.via.clone());
                hops += 1;
                if hops > 16 {
                    return Err(self.route_error(format!(
                        "internal lanes between {} and {} form a loop",
                        from.id, to.id
                    )));
                }
            }
            current = to
                .lanes
                .iter()
                .find(|l| l.index == conn.to_lane)
                .ok_or_else(|| {
                    self.route_error(format!(
                        "connection {}->{} names a missing lane {}",
                        from.id, to.id, conn.to_lane
                    ))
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
