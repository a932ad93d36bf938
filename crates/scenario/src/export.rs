//! The course a driver model needs, taken from a SUMO network: the chosen lane's centre
//! line along a route, the obstacles standing on the route, and the lane width, as the
//! model crate's [`CourseFile`].

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use riskfield_model::course::{Course, CourseFile};

use crate::error::{Result, ScenarioError};
use crate::generate::EGO_ROUTE;
use crate::net::Network;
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
