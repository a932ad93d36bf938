//! The course a driver model needs, taken from a SUMO network: the chosen lane's centre
//! line along a route, the obstacles standing on the route, and the lane width, as the
//! model crate's [`CourseFile`].

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use riskfield_model::course::{Course, CourseFile};

use crate::error::{Result, ScenarioError};
use crate::generate::EGO_ROUTE;
use crate::net::{Network, SUMO_DEFAULT_LANE_WIDTH};
use crate::routes::{RouteSet, SumoConfig};

/// The paper's target speed (45 mph).
pub const DEFAULT_TARGET_SPEED: f64 = 20.0;
/// The paper's tire diameter, used when a course has no obstacles.
pub const DEFAULT_OBSTACLE_DIAMETER: f64 = 0.3;

/// What to export.
#[derive(Debug, Clone)]
pub struct ExportRequest {
    /// The network.
    pub net: PathBuf,
    /// Edge ids in driving order.
    pub route: Vec<String>,
    /// Lane index (0 = rightmost).
    pub lane: usize,
    /// Route or additional files holding stopped vehicles (obstacles).
    pub obstacle_files: Vec<PathBuf>,
    /// Target speed written to the course.
    pub target_speed: f64,
}

impl ExportRequest {
    /// The request for a scenario folder or `.sumocfg`: its network, the route with id
    /// `ego` from its route files, and the stopped vehicles of its route and additional
    /// files.
    pub fn from_scenario(path: &Path, lane: usize) -> Result<Self> {
        let cfg = SumoConfig::read(path)?;
        let files = cfg.vehicle_files();
        let set = RouteSet::read(&files)?;
        let route = set.route(EGO_ROUTE).ok_or_else(|| ScenarioError::File {
            path: cfg.path.clone(),
            message: format!(
                "none of its route files defines a route with id {EGO_ROUTE:?} \
                 (use --net/--route to name the edges)"
            ),
        })?;
        Ok(Self {
            net: cfg.net.clone(),
            route: route.edges.clone(),
            lane,
            obstacle_files: files,
            target_speed: DEFAULT_TARGET_SPEED,
        })
    }

    /// Builds the course.
    pub fn export(&self) -> Result<CourseFile> {
        let net = Network::read(&self.net)?;
        export(
            &net,
            &self.route,
            self.lane,
            &self.obstacle_files,
            self.target_speed,
        )
    }
}

/// Builds the course for `route` on lane index `lane` of `net`, with the stopped vehicles
/// of `obstacle_files` that stand on one of the route's lanes (in driving order).
pub fn export(
    net: &Network,
    route: &[String],
    lane: usize,
    obstacle_files: &[PathBuf],
    target_speed: f64,
) -> Result<CourseFile> {
    let lanes = net.route_lanes(route, lane)?;
    let centerline = net.route_centerline(route, lane)?;
    // The driver's lane width: the narrowest of the route's normal lanes.
    let lane_width = lanes
        .iter()
        .filter(|l| !l.id.starts_with(':'))
        .map(|l| l.width)
        .fold(f64::INFINITY, f64::min);

    let set = RouteSet::read(obstacle_files)?;
    let on_route: HashSet<&str> = route.iter().map(String::as_str).collect();
    let mut found = Vec::new();
    for ob in set.obstacles(net)? {
        let edge = ob.lane.rsplit_once('_').map(|(e, _)| e).unwrap_or("");
        if on_route.contains(edge) {
            let station = centerline
                .project(ob.position)
                .map(|p| p.station)
                .unwrap_or(0.0);
            found.push((station, ob));
        }
    }
    found.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut diameter = None::<f64>;
    for (_, ob) in &found {
        match diameter {
            None => diameter = Some(ob.diameter),
            Some(d) if (d - ob.diameter).abs() > 1e-9 => {
                let path = obstacle_files.first().cloned().unwrap_or_default();
                return Err(ScenarioError::File {
                    path,
                    message: format!(
                        "obstacles of different sizes ({d} m and {} m, vehicle {}); \
                         the course file holds one diameter",
                        ob.diameter, ob.id
                    ),
                });
            }
            _ => {}
        }
    }
    let file = CourseFile {
        centerline: centerline.points().to_vec(),
        obstacles: found.iter().map(|(_, o)| o.position).collect(),
        obstacle_diameter: diameter.unwrap_or(DEFAULT_OBSTACLE_DIAMETER),
        target_speed,
        lane_width,
    };
    // The model's own validation, so that an exported file always loads.
    Course::new(file.clone()).map_err(|e| ScenarioError::File {
        path: net.path().to_path_buf(),
        message: format!("the exported course is not valid: {e}"),
    })?;
    Ok(file)
}

/// Stations between two samples of [`road_extents`] (m).
pub const ROAD_SAMPLE: f64 = 2.0;

/// The paved road beside `centerline` (a course along `route` of `net`), station by station:
/// `[station, left, right]` every [`ROAD_SAMPLE`] m (and at the end), `left` / `right` the
/// distance (m) from the centre line to the outer edge of the leftmost / rightmost lane there.
///
/// The lanes counted are every lane of the route's edges (lanes that end or begin on them,
/// such as an on-ramp's acceleration lane or a lane that drops, included) and the internal
/// lanes of the junctions leading into or out of them (a merging ramp's too); a lane counts at
/// a station when the station's point lies beside it (not beyond either of its ends) and it
/// runs the course's way (within 35 degrees). So the extent grows where a lane is added and
/// shrinks where one ends, instead of keeping the first edge's.
pub fn road_extents(net: &Network, route: &[String], centerline: &[[f64; 2]]) -> Vec<[f64; 3]> {
    use crate::geometry::Polyline;
    let line = Polyline::new(centerline.iter().copied());
    let on_route: HashSet<&str> = route.iter().map(String::as_str).collect();
    let mut lanes: Vec<&crate::net::Lane> = route
        .iter()
        .filter_map(|e| net.edge(e))
        .flat_map(|e| e.lanes.iter())
        .collect();
    let mut seen: HashSet<&str> = lanes.iter().map(|l| l.id.as_str()).collect();
    for c in net.connections() {
        let from_internal = c.from.starts_with(':');
        let internal = if from_internal && on_route.contains(c.to.as_str()) {
            net.edge(&c.from)
                .and_then(|e| e.lanes.iter().find(|l| l.index == c.from_lane))
        } else if !from_internal
            && (on_route.contains(c.from.as_str()) || on_route.contains(c.to.as_str()))
        {
            c.via.as_deref().and_then(|v| net.lane(v))
        } else {
            None
        };
        if let Some(l) = internal {
            if seen.insert(l.id.as_str()) {
                lanes.push(l);
            }
        }
    }
    let length = line.length();
    let n = (length / ROAD_SAMPLE).ceil().max(1.0) as usize;
    let mut out: Vec<[f64; 3]> = Vec::with_capacity(n + 1);
    for i in 0..=n {
        let s = (i as f64 * ROAD_SAMPLE).min(length);
        if out.last().is_some_and(|l| s <= l[0]) {
            continue;
        }
        let p = line.point_at(s);
        let h = line.heading_at(s);
        let (mut left, mut right) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
        for l in &lanes {
            let Some(q) = l.shape.project(p) else {
                continue;
            };
            // Beside the lane, not beyond one of its ends.
            let along = (q.distance * q.distance - q.offset * q.offset)
                .max(0.0)
                .sqrt();
            if along > 0.5 || q.offset.abs() > 25.0 {
                continue;
            }
            let dh = (l.shape.heading_at(q.station) - h).sin_cos();
            if dh.1 < 35f64.to_radians().cos() {
                continue;
            }
            // The lane's centre lies `-q.offset` to the left of the course's point.
            left = left.max(-q.offset + 0.5 * l.width);
            right = right.max(q.offset + 0.5 * l.width);
        }
        if !(left.is_finite() && right.is_finite()) {
            // No lane beside this point (a gap in the network): the last extent goes on.
            match out.last() {
                Some(l) => (left, right) = (l[1], l[2]),
                None => continue,
            }
        }
        out.push([s, left, right]);
    }
    if out.is_empty() {
        out.push([
            0.0,
            0.5 * SUMO_DEFAULT_LANE_WIDTH,
            0.5 * SUMO_DEFAULT_LANE_WIDTH,
        ]);
    }
    out
}
