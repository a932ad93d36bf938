//! The paved road beside an exported course where the number of lanes changes, on a network
//! built by Debian's `netconvert` (1.15): an on-ramp whose acceleration lane is added on the
//! right and drops again, and a 3-to-2-lane junction whose lanes are centred on the edge
//! (`spreadType="center"`), so that the lanes meet shifted by half a lane.

use std::path::Path;
use std::process::Command;

use riskfield_scenario::export::{road_extents, smooth_junctions};
use riskfield_scenario::{ExportRequest, Network};

fn netconvert(dir: &Path, nodes: &str, edges: &str, connections: &str) -> std::path::PathBuf {
    std::fs::write(dir.join("n.nod.xml"), format!("<nodes>\n{nodes}</nodes>\n")).unwrap();
    std::fs::write(dir.join("e.edg.xml"), format!("<edges>\n{edges}</edges>\n")).unwrap();
    std::fs::write(
        dir.join("c.con.xml"),
        format!("<connections>\n{connections}</connections>\n"),
    )
    .unwrap();
    let net = dir.join("r.net.xml");
    let o = Command::new("netconvert")
        .env("SUMO_HOME", "/usr/share/sumo")
        .arg("-n")
        .arg(dir.join("n.nod.xml"))
        .arg("-e")
        .arg(dir.join("e.edg.xml"))
        .arg("-x")
        .arg(dir.join("c.con.xml"))
        .args(["--offset.disable-normalization", "--no-turnarounds", "-o"])
        .arg(&net)
        .output()
        .expect("netconvert (apt-get install sumo) starts");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    net
}

fn route(ids: &[&str]) -> Vec<String> {
    ids.iter().map(|s| s.to_string()).collect()
}

/// The extent (left, right) of the sample nearest station `s`.
fn at(samples: &[[f64; 3]], s: f64) -> (f64, f64) {
    let x = samples
        .iter()
        .min_by(|a, b| (a[0] - s).abs().total_cmp(&(b[0] - s).abs()))
        .unwrap();
    (x[1], x[2])
}

#[test]
fn the_road_widens_beside_an_acceleration_lane_and_narrows_where_it_drops() {
    let d = tempfile::tempdir().unwrap();
    let net = netconvert(
        d.path(),
        r#"<node id="A" x="0" y="0"/><node id="B" x="300" y="0"/><node id="C" x="500" y="0"/>
<node id="D" x="800" y="0"/><node id="R" x="0" y="-60"/>
"#,
        r#"<edge id="AB" from="A" to="B" numLanes="2" speed="30"/>
<edge id="RB" from="R" to="B" numLanes="1" speed="30" shape="0,-60 200,-20 300,-8"/>
<edge id="BC" from="B" to="C" numLanes="3" speed="30"/>
<edge id="CD" from="C" to="D" numLanes="2" speed="30"/>
"#,
        r#"<connection from="AB" to="BC" fromLane="0" toLane="1"/>
<connection from="AB" to="BC" fromLane="1" toLane="2"/>
<connection from="RB" to="BC" fromLane="0" toLane="0"/>
<connection from="BC" to="CD" fromLane="0" toLane="0"/>
<connection from="BC" to="CD" fromLane="1" toLane="0"/>
<connection from="BC" to="CD" fromLane="2" toLane="1"/>
"#,
    );
    let network = Network::read(&net).unwrap();
    let r = route(&["AB", "BC", "CD"]);
    let ids: Vec<String> = network
        .route_lanes(&r, 0)
        .unwrap()
        .iter()
        .map(|l| l.id.clone())
        .collect();
    // Lane 0 keeps to the lanes that continue: AB_0, then BC_1 beside the acceleration lane.
    assert!(
        ids.contains(&"BC_1".to_string()) && ids.contains(&"CD_0".to_string()),
        "{ids:?}"
    );
    let file = ExportRequest {
        net: net.clone(),
        route: r.clone(),
        lane: 0,
        obstacle_files: vec![],
        target_speed: 30.0,
    }
    .export_for_drivers()
    .unwrap();
    let samples = road_extents(&network, &r, &file.centerline);
    let near = |a: f64, b: f64| (a - b).abs() < 0.05;
    // SUMO's default lane width 3.2 m: lane 0 of a two-lane road has 1.6 m to its right.
    let (l, rt) = at(&samples, 150.0);
    assert!(near(l, 4.8) && near(rt, 1.6), "on AB: {l} / {rt}");
    // Beside the acceleration lane BC_0 the paved road reaches a lane further right (the
    // first edge's constant extent said 1.6 m: a car there was "off the road").
    let (l, rt) = at(&samples, 420.0);
    assert!(
        near(l, 4.8) && near(rt, 4.8),
        "beside the acceleration lane: {l} / {rt}"
    );
    // Past the end of the acceleration lane it is back to two lanes.
    let (l, rt) = at(&samples, 700.0);
    assert!(near(l, 4.8) && near(rt, 1.6), "on CD: {l} / {rt}");
}

#[test]
fn a_half_lane_shift_at_a_lane_drop_is_spread_over_the_road_not_the_junction() {
    let d = tempfile::tempdir().unwrap();
    let net = netconvert(
        d.path(),
        r#"<node id="A" x="0" y="0"/><node id="B" x="400" y="0"/><node id="C" x="800" y="0"/>
"#,
        r#"<edge id="AB" from="A" to="B" numLanes="3" speed="30" spreadType="center"/>
<edge id="BC" from="B" to="C" numLanes="2" speed="30" spreadType="center"/>
"#,
        r#"<connection from="AB" to="BC" fromLane="0" toLane="0"/>
<connection from="AB" to="BC" fromLane="1" toLane="1"/>
"#,
    );
    let network = Network::read(&net).unwrap();
    let r = route(&["AB", "BC"]);
    let lanes = network.route_lanes(&r, 0).unwrap();
    let raw = network.route_centerline(&r, 0).unwrap();
    let smooth = smooth_junctions(&lanes);
    // The lanes meet shifted: AB_0 at y = -3.2, BC_0 at y = -1.6 (centred edges).
    let (a, b) = (raw.point_at(100.0), raw.point_at(700.0));
    assert!((a[1] - b[1]).abs() > 1.5, "{a:?} {b:?}");
    // The largest heading change per metre: SUMO's internal lane does the shift in a few
    // metres; the smoothed line spreads it over 48 m.
    let steepest = |p: &riskfield_scenario::Polyline| {
        let n = p.length() as usize;
        (1..n)
            .map(|s| {
                let d = p.heading_at(s as f64) - p.heading_at(s as f64 - 1.0);
                d.sin().atan2(d.cos()).abs().to_degrees()
            })
            .fold(0.0, f64::max)
    };
    let (before, after) = (steepest(&raw), steepest(&smooth));
    eprintln!(
        "steepest heading change per metre: SUMO's lanes {before:.2} deg, smoothed {after:.2} deg"
    );
    assert!(before > 5.0, "{before}");
    assert!(after < 0.5, "{after}");
    // Away from the junction the smoothed line is SUMO's lane.
    for s in [50.0, 300.0] {
        let (p, q) = (raw.point_at(s), smooth.point_at(s));
        assert!((p[0] - q[0]).hypot(p[1] - q[1]) < 1e-6, "{s}: {p:?} {q:?}");
    }
    let end = smooth.point_at(smooth.length());
    assert!((end[1] - b[1]).abs() < 1e-6, "{end:?}");
}
