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

    /// Builds the course a risk-field driver follows: as [`ExportRequest::export`], with the
    /// centre line smoothed through the junctions ([`smooth_junctions`]).
    pub fn export_for_drivers(&self) -> Result<CourseFile> {
        let net = Network::read(&self.net)?;
        export_with(
            &net,
            &self.route,
            self.lane,
            &self.obstacle_files,
            self.target_speed,
            true,
        )
    }

    /// The courses of the route's lanes a driver can follow to the route's end, rightmost
    /// first, each with its lane index: [`ExportRequest::export_for_drivers`] of every lane
    /// of the first edge (without obstacles; a lane that does not lead to the end is left
    /// out). `riskfield sumo run` writes them as `lane-K.json`; lane choice chooses among them.
    pub fn lanes_for_drivers(&self) -> Result<Vec<(usize, CourseFile)>> {
        let net = Network::read(&self.net)?;
        let n = self
            .route
            .first()
            .and_then(|e| net.edge(e))
            .map_or(0, |e| e.lanes.len());
        Ok((0..n)
            .filter_map(|k| {
                export_with(&net, &self.route, k, &[], self.target_speed, true)
                    .ok()
                    .map(|f| (k, f))
            })
            .collect())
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
    export_with(net, route, lane, obstacle_files, target_speed, false)
}

fn export_with(
    net: &Network,
    route: &[String],
    lane: usize,
    obstacle_files: &[PathBuf],
    target_speed: f64,
    smooth: bool,
) -> Result<CourseFile> {
    let lanes = net.route_lanes(route, lane)?;
    let centerline = if smooth {
        smooth_junctions(&lanes)
    } else {
        net.route_centerline(route, lane)?
    };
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
/// runs the course's way (within 35 degrees); the extent at a station is then the widest within
/// [`ROAD_SPAN`] of it (junctions). So the extent grows where a lane is added and shrinks where
/// one ends, instead of keeping the first edge's.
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
    // Inside a junction a point may lie beyond the ends of the lanes on either side and beside
    // none of the internal lanes that bend through it (on the highway's 4-to-3-lane junction
    // the extent fell to 1.3 m for 4 m): the paved road is the widest within ROAD_SPAN.
    let raw = out.clone();
    for (o, r) in out.iter_mut().zip(&raw) {
        for q in raw.iter().filter(|q| (q[0] - r[0]).abs() <= ROAD_SPAN) {
            o[1] = o[1].max(q[1]);
            o[2] = o[2].max(q[2]);
        }
    }
    out
}

/// Half the stretch over which [`road_extents`] takes the widest extent (m).
pub const ROAD_SPAN: f64 = 4.0;

/// Junctions whose incoming and outgoing lanes differ in heading by more than this are turns,
/// which [`smooth_junctions`] leaves as SUMO draws them (degrees).
pub const SMOOTH_MAX_TURN: f64 = 10.0;

/// Junctions whose lanes meet shifted sideways by less than this are left as SUMO draws them
/// (m): the night course's edges meet without a shift, and a blend of two straight lines in a
/// curve would bend its centre line by a few centimetres.
pub const SMOOTH_MIN_SHIFT: f64 = 0.1;

/// Metres of road over which [`smooth_junctions`] spreads each metre of a junction's lateral
/// shift (and at least this long a stretch in all).
pub const SMOOTH_LENGTH_PER_METRE: f64 = 30.0;

/// The centre line of `lanes` (a route's lanes with the internal lanes between them, in
/// driving order, as [`Network::route_lanes`] gives them), smoothed through the junctions that
/// are not turns.
///
/// SUMO joins a lane to the next edge's through internal lanes whose shapes may bend sharply:
/// on Debian sumo-tools' `highway` network the four lanes of edge 189604289 meet the three of
/// 191842213 shifted by half a lane (1.6 m), and the internal lane does that in 8 m, its
/// segments turning 32 -> 39 -> 51 -> 38 -> 32 degrees (a zig-zag of +-13 degrees over 2 m).
/// A driver following that line overshoots it. Where the incoming lane's last segment and the
/// outgoing lane's first run within [`SMOOTH_MAX_TURN`] of each other and the lanes meet
/// shifted sideways by at least [`SMOOTH_MIN_SHIFT`], the line from
/// `L/2` before the junction to `L/2` after it blends the incoming lane (continued straight
/// beyond its end) into the outgoing one (continued straight back from its start), with the
/// weight `3 t^2 - 2 t^3`, sampled every metre; `L` is [`SMOOTH_LENGTH_PER_METRE`] times the
/// lateral shift (at least that many metres), at most the internal lanes' length plus 45 % of
/// each adjacent lane. Turns keep SUMO's internal lanes.
pub fn smooth_junctions(lanes: &[&crate::net::Lane]) -> crate::geometry::Polyline {
    use crate::geometry::Polyline;
    let mut raw = Polyline::new([]);
    // Station ranges of each normal lane in the chained line.
    let mut spans: Vec<(usize, f64, f64)> = Vec::new();
    for (i, l) in lanes.iter().enumerate() {
        let start = raw.length();
        raw.extend(l.shape.points().iter().copied());
        if !l.id.starts_with(':') {
            spans.push((i, start, raw.length()));
        }
    }
    let unit = |h: f64| [h.cos(), h.sin()];
    // Blend windows: (s0, s1, a, ua, sa, b, ub, sb).
    let mut windows = Vec::new();
    for pair in spans.windows(2) {
        let ((ia, a0, sa), (ib, sb, b1)) = (pair[0], pair[1]);
        let (la, lb) = (lanes[ia], lanes[ib]);
        let pa = la.shape.points();
        let pb = lb.shape.points();
        if pa.len() < 2 || pb.len() < 2 {
            continue;
        }
        let (a, b) = (pa[pa.len() - 1], pb[0]);
        let ha = (a[1] - pa[pa.len() - 2][1]).atan2(a[0] - pa[pa.len() - 2][0]);
        let hb = (pb[1][1] - b[1]).atan2(pb[1][0] - b[0]);
        let turn = (hb - ha).sin().atan2((hb - ha).cos()).abs();
        if turn > SMOOTH_MAX_TURN.to_radians() {
            continue;
        }
        let (ua, ub) = (unit(ha), unit(hb));
        let shift = (ua[0] * (b[1] - a[1]) - ua[1] * (b[0] - a[0])).abs();
        if shift < SMOOTH_MIN_SHIFT {
            continue;
        }
        let want = SMOOTH_LENGTH_PER_METRE * shift.max(1.0);
        let extra = (want - (sb - sa)).max(0.0) / 2.0;
        let s0 = sa - extra.min(0.45 * (sa - a0));
        let s1 = sb + extra.min(0.45 * (b1 - sb));
        windows.push((s0, s1, a, ua, sa, b, ub, sb));
    }
    let mut out = Polyline::new([]);
    let (pts, st) = (raw.points(), raw.stations());
    let mut k = 0;
    for &(s0, s1, a, ua, sa, b, ub, sb) in &windows {
        while k < pts.len() && st[k] < s0 {
            out.extend([pts[k]]);
            k += 1;
        }
        let n = ((s1 - s0) / 1.0).ceil().max(1.0) as usize;
        for j in 0..=n {
            let s = s0 + (s1 - s0) * j as f64 / n as f64;
            let p_a = if s <= sa {
                raw.point_at(s)
            } else {
                [a[0] + (s - sa) * ua[0], a[1] + (s - sa) * ua[1]]
            };
            let p_b = if s >= sb {
                raw.point_at(s)
            } else {
                [b[0] - (sb - s) * ub[0], b[1] - (sb - s) * ub[1]]
            };
            let t = (s - s0) / (s1 - s0);
            let w = t * t * (3.0 - 2.0 * t);
            out.extend([[
                p_a[0] + w * (p_b[0] - p_a[0]),
                p_a[1] + w * (p_b[1] - p_a[1]),
            ]]);
        }
        while k < pts.len() && st[k] <= s1 {
            k += 1;
        }
    }
    out.extend(pts[k..].iter().copied());
    out
}
