//! A recorded CommonRoad scene as a SUMO scenario folder (`riskfield scenario import`).
//!
//! The network is written as SUMO plain XML and built by Debian's `netconvert` (the caller runs
//! `netconvert -c <stem>.netccfg`); no converter of another project is needed, and every SUMO lane
//! is one lanelet, so lanelet ids and SUMO lane ids map both ways ([`NetPlan::lane_of`],
//! `<stem>.lanelets.csv`).
//!
//! - **Edges.** Lanelets joined by same-direction `adjacentLeft`/`adjacentRight` links form one
//!   edge (connected components of that relation); its lanes are the lanelets ordered right to
//!   left by their centre's lateral offset (SUMO's lane 0 is the rightmost). Each lane gets the
//!   lanelet's centre line as its `shape` and the lanelet's mean width.
//! - **Nodes.** The end of an edge and the start of an edge holding a successor of one of its
//!   lanelets are the same node (union-find over those ends); a node sits at the mean of the
//!   centre-line end points it joins and gets a custom shape of a 5 cm triangle, so netconvert
//!   does not cut the lanes back to a junction outline: each lane keeps its lanelet's length
//!   (within centimetres; the test checks it).
//! - **Connections.** One `<connection from to fromLane toLane>` per lanelet successor link.
//!   The shapes are simplified to [`SHAPE_TOLERANCE`] (2 cm).
//! - **Speed.** The largest speed limit of the edge's lanelets, else the default given.
//!
//! The routes file holds a vType and a vehicle per recorded vehicle (its recorded size; departs
//! at its first state, on the lane and at the position of its front bumper, with its speed; its
//! route the edges of the lanelets it visits, carried on through successors to the network's
//! end), a vType `ego` and a route `ego` (from the edge where the longest recorded track
//! starts, along its rightmost lane), so
//! `riskfield sumo run` / `sumo compare` run in it like in any other scenario. The recorded
//! states themselves are in `<stem>.replay.csv` in SUMO's frame (front bumper, navigational
//! angle), the data a log replay places each step.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::commonroad::{polyline_length, Scenario};
use crate::error::{Result, ScenarioError};
use crate::real::occupied_lanelets;

/// One edge of the planned network.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanEdge {
    /// Edge id (`e<id of its rightmost lanelet>`).
    pub id: String,
    /// From-node index.
    pub from: usize,
    /// To-node index.
    pub to: usize,
    /// Its lanes' lanelets, right to left.
    pub lanelets: Vec<i64>,
    /// Speed (m/s).
    pub speed: f64,
}

/// The SUMO network planned from a scene's lanelets (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct NetPlan {
    /// Edges.
    pub edges: Vec<PlanEdge>,
    /// Node positions.
    pub nodes: Vec<[f64; 2]>,
    /// Connections: (from edge, from lane, to edge, to lane), indices into `edges`.
    pub connections: Vec<(usize, u32, usize, u32)>,
    lane: HashMap<i64, (usize, u32)>,
    succ: HashMap<i64, Vec<i64>>,
}

fn find(p: &mut [usize], mut a: usize) -> usize {
    while p[a] != a {
        p[a] = p[p[a]];
        a = p[a];
    }
    a
}

impl NetPlan {
    /// Plans the network of `scn`; lanes without a speed limit get `default_speed` (m/s).
    pub fn of(scn: &Scenario, default_speed: f64) -> Result<NetPlan> {
        let n = scn.lanelets.len();
        if n == 0 {
            return Err(ScenarioError::File {
                path: scn.path.clone(),
                message: "the scenario has no lanelets: no network to build".into(),
            });
        }
        let index: HashMap<i64, usize> = scn
            .lanelets
            .iter()
            .enumerate()
            .map(|(i, l)| (l.id, i))
            .collect();
        // Edges: components of the same-direction adjacency.
        let mut p: Vec<usize> = (0..n).collect();
        for (i, l) in scn.lanelets.iter().enumerate() {
            for (adj, same) in [l.adjacent_left, l.adjacent_right].into_iter().flatten() {
                if let (true, Some(&j)) = (same, index.get(&adj)) {
                    let (a, b) = (find(&mut p, i), find(&mut p, j));
                    p[a] = b;
                }
            }
        }
        let mut groups: Vec<Vec<usize>> = Vec::new();
        let mut group_of_root: HashMap<usize, usize> = HashMap::new();
        for i in 0..n {
            let r = find(&mut p, i);
            let g = *group_of_root.entry(r).or_insert_with(|| {
                groups.push(Vec::new());
                groups.len() - 1
            });
            groups[g].push(i);
        }
        // Right to left: lateral offset of each centre's middle point from the first lanelet's
        // centre line, positive to the left.
        for g in &mut groups {
            let c0 = &scn.lanelets[g[0]].center;
            let m = c0.len() / 2;
            let (a, b) = (
                c0[m.saturating_sub(1).min(c0.len() - 2)],
                c0[m.max(1).min(c0.len() - 1)],
            );
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let len = dx.hypot(dy).max(1e-12);
            let off = |i: usize| {
                let c = &scn.lanelets[i].center;
                let q = c[c.len() / 2];
                ((q[0] - a[0]) * -dy + (q[1] - a[1]) * dx) / len
            };
            g.sort_by(|&i, &j| off(i).total_cmp(&off(j)));
        }
        let mut lane: HashMap<i64, (usize, u32)> = HashMap::new();
        for (e, g) in groups.iter().enumerate() {
            for (k, &i) in g.iter().enumerate() {
                lane.insert(scn.lanelets[i].id, (e, k as u32));
            }
        }
        // Nodes: ends 2e (start of edge e) and 2e + 1 (its end), joined along successor links.
        let mut q: Vec<usize> = (0..2 * groups.len()).collect();
        let mut connections = Vec::new();
        for l in &scn.lanelets {
            let (e, k) = lane[&l.id];
            for s in &l.successors {
                if let Some(&(f, j)) = lane.get(s) {
                    let (a, b) = (find(&mut q, 2 * e + 1), find(&mut q, 2 * f));
                    q[a] = b;
                    connections.push((e, k, f, j));
                }
            }
        }
        let mut node_of_root: HashMap<usize, usize> = HashMap::new();
        let mut sums: Vec<([f64; 2], usize)> = Vec::new();
        let mut ends = vec![0usize; 2 * groups.len()];
        for (e, g) in groups.iter().enumerate() {
            for end in 0..2 {
                let r = find(&mut q, 2 * e + end);
                let node = *node_of_root.entry(r).or_insert_with(|| {
                    sums.push(([0.0; 2], 0));
                    sums.len() - 1
                });
                ends[2 * e + end] = node;
                for &i in g {
                    let c = &scn.lanelets[i].center;
                    let pt = if end == 0 { c[0] } else { c[c.len() - 1] };
                    sums[node].0[0] += pt[0];
                    sums[node].0[1] += pt[1];
                    sums[node].1 += 1;
                }
            }
        }
        let nodes: Vec<[f64; 2]> = sums
            .iter()
            .map(|(s, c)| [s[0] / *c as f64, s[1] / *c as f64])
            .collect();
        let mut edges = Vec::with_capacity(groups.len());
        for (e, g) in groups.iter().enumerate() {
            let (from, to) = (ends[2 * e], ends[2 * e + 1]);
            let ids: Vec<i64> = g.iter().map(|&i| scn.lanelets[i].id).collect();
            if from == to {
                return Err(ScenarioError::File {
                    path: scn.path.clone(),
                    message: format!("lanelets {ids:?} lead back into themselves through successors: SUMO cannot hold an edge that starts and ends at one node"),
                });
            }
            let speed = g
                .iter()
                .filter_map(|&i| scn.lanelets[i].speed_limit)
                .fold(f64::NAN, f64::max);
            edges.push(PlanEdge {
                id: format!("e{}", ids[0]),
                from,
                to,
                lanelets: ids,
                speed: if speed.is_finite() {
                    speed
                } else {
                    default_speed
                },
            });
        }
        let succ = scn
            .lanelets
            .iter()
            .map(|l| {
                (
                    l.id,
                    l.successors
                        .iter()
                        .copied()
                        .filter(|s| lane.contains_key(s))
                        .collect(),
                )
            })
            .collect();
        Ok(NetPlan {
            edges,
            nodes,
            connections,
            lane,
            succ,
        })
    }

    /// The SUMO edge id and lane index of lanelet `id`.
    pub fn lane_of(&self, id: i64) -> Option<(&str, u32)> {
        self.lane
            .get(&id)
            .map(|&(e, k)| (self.edges[e].id.as_str(), k))
    }

    /// The SUMO lane id (`edge_index`) of lanelet `id`.
    pub fn lane_id(&self, id: i64) -> Option<String> {
        self.lane_of(id).map(|(e, k)| format!("{e}_{k}"))
    }

    /// A SUMO route for a vehicle that visits `lanelets` (in order): from the lanelet it starts
    /// on, lanelet by lanelet through successor links (a successor it visits first, else one on
    /// an edge it visits, else the first), to the network's end, as edges. Every edge of the
    /// route is reached from the start lane without a lane change, so SUMO inserts and drives
    /// the vehicle wherever it starts; a recorded lane change onto another lanelet sequence is
    /// SUMO's own choice to make.
    pub fn route(&self, lanelets: &[i64]) -> Vec<String> {
        let Some(mut cur) = lanelets.iter().copied().find(|l| self.lane.contains_key(l)) else {
            return Vec::new();
        };
        let visited_edges: Vec<usize> = lanelets
            .iter()
            .filter_map(|l| self.lane.get(l).map(|x| x.0))
            .collect();
        let mut es = vec![self.lane[&cur].0];
        let mut seen = vec![cur];
        while es.len() < 64 {
            let succ: Vec<i64> = self
                .succ
                .get(&cur)
                .map(|v| v.iter().copied().filter(|s| !seen.contains(s)).collect())
                .unwrap_or_default();
            let pick = succ
                .iter()
                .copied()
                .find(|s| lanelets.contains(s))
                .or_else(|| {
                    succ.iter()
                        .copied()
                        .find(|s| visited_edges.contains(&self.lane[s].0))
                })
                .or_else(|| succ.first().copied());
            let Some(next) = pick else { break };
            seen.push(next);
            let e = self.lane[&next].0;
            if es.last() != Some(&e) {
                es.push(e);
            }
            cur = next;
        }
        es.into_iter().map(|e| self.edges[e].id.clone()).collect()
    }
}

/// Lateral tolerance (m) of the lane shapes written: lanelet centre lines are simplified to it
/// (Douglas-Peucker). NGSIM lanelets carry a point every 1-3 m; SUMO's `moveToXY` scores every
/// shape point of the lanes near a placed vehicle, so fewer points make a replay step cheaper.
pub const SHAPE_TOLERANCE: f64 = 0.02;

/// `p` simplified by Douglas-Peucker to within `tol` m (end points kept).
pub fn simplify(p: &[[f64; 2]], tol: f64) -> Vec<[f64; 2]> {
    fn rec(p: &[[f64; 2]], tol: f64, keep: &mut [bool], lo: usize, hi: usize) {
        if hi <= lo + 1 {
            return;
        }
        let (a, b) = (p[lo], p[hi]);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let l = dx.hypot(dy);
        let mut best = (0.0, lo);
        for (i, q) in p.iter().enumerate().take(hi).skip(lo + 1) {
            let d = if l > 0.0 {
                ((q[0] - a[0]) * dy - (q[1] - a[1]) * dx).abs() / l
            } else {
                (q[0] - a[0]).hypot(q[1] - a[1])
            };
            if d > best.0 {
                best = (d, i);
            }
        }
        if best.0 > tol {
            keep[best.1] = true;
            rec(p, tol, keep, lo, best.1);
            rec(p, tol, keep, best.1, hi);
        }
    }
    if p.len() < 3 {
        return p.to_vec();
    }
    let mut keep = vec![false; p.len()];
    keep[0] = true;
    keep[p.len() - 1] = true;
    rec(p, tol, &mut keep, 0, p.len() - 1);
    p.iter()
        .zip(&keep)
        .filter(|(_, k)| **k)
        .map(|(q, _)| *q)
        .collect()
}

/// Where a point lies along polyline `p`: (arc length of its foot point, lateral offset, positive
/// to the left).
pub fn station(p: &[[f64; 2]], x: f64, y: f64) -> (f64, f64) {
    let mut best = (f64::INFINITY, 0.0, 0.0);
    let mut acc = 0.0;
    for w in p.windows(2) {
        let (dx, dy) = (w[1][0] - w[0][0], w[1][1] - w[0][1]);
        let l = dx.hypot(dy);
        if l <= 0.0 {
            continue;
        }
        let s = (((x - w[0][0]) * dx + (y - w[0][1]) * dy) / l).clamp(0.0, l);
        let (px, py) = (w[0][0] + s * dx / l, w[0][1] + s * dy / l);
        let d = (x - px).hypot(y - py);
        if d < best.0 {
            let side = (dx * (y - w[0][1]) - dy * (x - w[0][0])).signum();
            best = (d, acc + s, side * d);
        }
        acc += l;
    }
    (best.1, best.2)
}

/// The files of an imported scene.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportFiles {
    /// Plain-XML nodes.
    pub nodes: PathBuf,
    /// Plain-XML edges.
    pub edges: PathBuf,
    /// Plain-XML connections.
    pub connections: PathBuf,
    /// netconvert configuration (`netconvert -c`).
    pub netconvert_config: PathBuf,
    /// The network netconvert writes.
    pub net: PathBuf,
    /// Routes: vTypes, the recorded vehicles, route and vType `ego`.
    pub routes: PathBuf,
    /// The recorded states in SUMO's frame (`t,id,x,y,angle,speed,length,width`).
    pub replay: PathBuf,
    /// `lanelet,edge,lane` of every lanelet.
    pub lanelets: PathBuf,
    /// The SUMO configuration.
    pub sumocfg: PathBuf,
}

impl ImportFiles {
    /// The files named `<stem>.*` in `dir`.
    pub fn in_dir(dir: &Path, stem: &str) -> Self {
        let f = |ext: &str| dir.join(format!("{stem}.{ext}"));
        ImportFiles {
            nodes: f("nod.xml"),
            edges: f("edg.xml"),
            connections: f("con.xml"),
            netconvert_config: f("netccfg"),
            net: f("net.xml"),
            routes: f("rou.xml"),
            replay: f("replay.csv"),
            lanelets: f("lanelets.csv"),
            sumocfg: f("sumocfg"),
        }
    }
}

/// What [`write_scenario`] wrote, for the caller's message.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportSummary {
    /// The files.
    pub files: ImportFiles,
    /// The planned network.
    pub plan: NetPlan,
    /// Recorded vehicles written as SUMO vehicles.
    pub vehicles: usize,
    /// Recorded vehicles left out (no state on a lanelet SUMO can place them on), with why.
    pub skipped: Vec<(String, String)>,
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn save(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).map_err(|e| ScenarioError::io(path, e))
}

/// Navigational angle (degrees, 0 = north, clockwise) of math heading `psi` (rad).
pub fn nav_angle(psi: f64) -> f64 {
    (90.0 - psi.to_degrees()).rem_euclid(360.0)
}

/// Writes the SUMO scenario of `scn` into `dir` as `<stem>.*` (see the module docs); lanes
/// without a speed limit get `default_speed` (m/s). Run `netconvert -c` on
/// [`ImportFiles::netconvert_config`] afterwards.
pub fn write_scenario(
    scn: &Scenario,
    dir: &Path,
    stem: &str,
    default_speed: f64,
) -> Result<ImportSummary> {
    let plan = NetPlan::of(scn, default_speed)?;
    std::fs::create_dir_all(dir).map_err(|e| ScenarioError::io(dir, e))?;
    let files = ImportFiles::in_dir(dir, stem);
    let mut s = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<!-- written by riskfield scenario import -->\n<nodes>\n");
    for (i, p) in plan.nodes.iter().enumerate() {
        let (x, y) = (p[0], p[1]);
        // A 5 cm triangle: netconvert then keeps the lanes at their full length.
        let _ = writeln!(s, "    <node id=\"n{i}\" x=\"{x:.3}\" y=\"{y:.3}\" shape=\"{:.3},{:.3} {:.3},{:.3} {:.3},{:.3}\"/>", x - 0.05, y - 0.05, x + 0.05, y - 0.05, x, y + 0.05);
    }
    s.push_str("</nodes>\n");
    save(&files.nodes, &s)?;
    let mut s = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<!-- written by riskfield scenario import: one lane per lanelet, right to left -->\n<edges>\n");
    for e in &plan.edges {
        let _ = writeln!(
            s,
            "    <edge id=\"{}\" from=\"n{}\" to=\"n{}\" numLanes=\"{}\" speed=\"{:.3}\">",
            e.id,
            e.from,
            e.to,
            e.lanelets.len(),
            e.speed
        );
        for (k, id) in e.lanelets.iter().enumerate() {
            let l = scn.lanelet(*id).expect("planned from the scenario");
            let shape: Vec<String> = simplify(&l.center, SHAPE_TOLERANCE)
                .iter()
                .map(|p| format!("{:.3},{:.3}", p[0], p[1]))
                .collect();
            let _ = writeln!(
                s,
                "        <lane index=\"{k}\" width=\"{:.3}\" shape=\"{}\"/> <!-- lanelet {id} -->",
                l.width,
                shape.join(" ")
            );
        }
        s.push_str("    </edge>\n");
    }
    s.push_str("</edges>\n");
    save(&files.edges, &s)?;
    let mut s = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<connections>\n");
    for &(a, i, b, j) in &plan.connections {
        let _ = writeln!(
            s,
            "    <connection from=\"{}\" to=\"{}\" fromLane=\"{i}\" toLane=\"{j}\"/>",
            plan.edges[a].id, plan.edges[b].id
        );
    }
    s.push_str("</connections>\n");
    save(&files.connections, &s)?;
    let name = |p: &Path| {
        p.file_name()
            .map(|f| f.to_string_lossy().into_owned())
            .unwrap_or_default()
    };
    let netccfg = format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<configuration>\n    <input>\n        <node-files value=\"{}\"/>\n        <edge-files value=\"{}\"/>\n        <connection-files value=\"{}\"/>\n    </input>\n    <output>\n        <output-file value=\"{}\"/>\n    </output>\n    <processing>\n        <offset.disable-normalization value=\"true\"/>\n        <no-turnarounds value=\"true\"/>\n    </processing>\n    <report>\n        <no-warnings value=\"true\"/>\n    </report>\n</configuration>\n",
        name(&files.nodes), name(&files.edges), name(&files.connections), name(&files.net)
    );
    save(&files.netconvert_config, &netccfg)?;
    let mut s = String::from("lanelet,edge,lane\n");
    for e in &plan.edges {
        for (k, id) in e.lanelets.iter().enumerate() {
            let _ = writeln!(s, "{id},{},{k}", e.id);
        }
    }
    save(&files.lanelets, &s)?;

    // Routes and the replay file.
    let mut routes = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<!-- written by riskfield scenario import: the recorded vehicles, departing at their first state -->\n<routes>\n    <vType id=\"ego\" length=\"4.5\" width=\"1.8\" minGap=\"0\"/>\n");
    let mut replay = String::from("t,id,x,y,angle,speed,length,width\n");
    let mut vehicles = Vec::new();
    let mut skipped = Vec::new();
    let mut longest: Option<(usize, Vec<String>)> = None;
    for o in scn.vehicles() {
        let states: Vec<(f64, f64, f64)> = o.states.iter().map(|st| (st.x, st.y, st.psi)).collect();
        let lanes = occupied_lanelets(scn, &states);
        let route = plan.route(&lanes);
        let first = o.states[0];
        let Some((edge, lane)) = plan.lane_of(lanes[0]) else {
            skipped.push((o.id.clone(), "its first state is on no lanelet".into()));
            continue;
        };
        let l = scn
            .lanelet(lanes[0])
            .expect("occupied lanelets come from the scenario");
        let (st, _) = station(&l.center, first.x, first.y);
        let pos = (st + 0.5 * o.length).clamp(0.1, (polyline_length(&l.center) - 0.1).max(0.1));
        let vt = xml_escape(&format!("v{}", o.id));
        let _ = writeln!(
            routes,
            "    <vType id=\"{vt}\" length=\"{:.3}\" width=\"{:.3}\" minGap=\"0\"/>",
            o.length, o.width
        );
        vehicles.push((first.step as f64 * scn.dt, format!(
            "    <vehicle id=\"{}\" type=\"{vt}\" depart=\"{:.2}\" departLane=\"{lane}\" departPos=\"{pos:.2}\" departSpeed=\"{:.2}\">\n        <route edges=\"{}\"/>\n    </vehicle>\n",
            xml_escape(&o.id), first.step as f64 * scn.dt, first.v, route.join(" ")
        )));
        let _ = edge;
        if longest.as_ref().is_none_or(|(n, _)| o.states.len() > *n) {
            longest = Some((o.states.len(), route.clone()));
        }
        for st in &o.states {
            let (fx, fy) = (
                st.x + 0.5 * o.length * st.psi.cos(),
                st.y + 0.5 * o.length * st.psi.sin(),
            );
            let _ = writeln!(
                replay,
                "{:.3},{},{fx:.3},{fy:.3},{:.3},{:.3},{:.3},{:.3}",
                st.step as f64 * scn.dt,
                o.id,
                nav_angle(st.psi),
                st.v,
                o.length,
                o.width
            );
        }
    }
    // The route `ego` starts where the longest track starts and follows its rightmost lane
    // (lane 0, where `sumo run` departs by default).
    let first_edge = longest
        .as_ref()
        .and_then(|l| l.1.first())
        .and_then(|e| plan.edges.iter().find(|x| &x.id == e))
        .unwrap_or(&plan.edges[0]);
    let ego_route = plan.route(&[first_edge.lanelets[0]]);
    let _ = writeln!(
        routes,
        "    <route id=\"ego\" edges=\"{}\"/>",
        ego_route.join(" ")
    );
    vehicles.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (_, v) in &vehicles {
        routes.push_str(v);
    }
    routes.push_str("</routes>\n");
    save(&files.routes, &routes)?;
    save(&files.replay, &replay)?;
    let cfg = format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<!-- {} ({}), imported by riskfield scenario import -->\n<configuration>\n    <input>\n        <net-file value=\"{}\"/>\n        <route-files value=\"{}\"/>\n    </input>\n    <time>\n        <step-length value=\"{}\"/>\n    </time>\n    <processing>\n        <collision.action value=\"warn\"/>\n        <collision.mingap-factor value=\"0\"/>\n    </processing>\n</configuration>\n",
        xml_escape(&scn.benchmark_id), xml_escape(&scn.path.display().to_string()), name(&files.net), name(&files.routes), scn.dt
    );
    save(&files.sumocfg, &cfg)?;
    Ok(ImportSummary {
        files,
        plan,
        vehicles: vehicles.len(),
        skipped,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn station_and_angle() {
        let p = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]];
        let (s, d) = station(&p, 4.0, 1.0);
        assert!((s - 4.0).abs() < 1e-12 && (d - 1.0).abs() < 1e-12);
        let (s, d) = station(&p, 11.0, 5.0);
        assert!((s - 15.0).abs() < 1e-12 && (d + 1.0).abs() < 1e-12);
        assert!(
            (nav_angle(0.0) - 90.0).abs() < 1e-12
                && (nav_angle(std::f64::consts::FRAC_PI_2)).abs() < 1e-12
        );
    }
}
