//! The night-course scenario and the network reader, checked against real SUMO
//! (Debian's `sumo`, `netconvert`, `sumo-tools` 1.15; `scripts/setup.sh` installs them).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use quick_xml::events::Event;
use riskfield_model::course::Course;
use riskfield_scenario::generate::{write_scenario, ScenarioFiles, BASE, EGO_ROUTE};
use riskfield_scenario::{CourseDesign, ExportRequest, Network, Polyline, RouteSet};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn scenario_dir() -> PathBuf {
    repo().join("sumo-scenarios/night-course")
}

const SUMO_HOME: &str = "/usr/share/sumo";
const GAME: &str = "/usr/share/sumo/tools/game";

/// A SUMO tool, with SUMO_HOME set; a missing tool fails the test with the fix.
fn tool(name: &str) -> Command {
    let found = std::env::var_os("PATH")
        .map(|p| std::env::split_paths(&p).any(|d| d.join(name).is_file()))
        .unwrap_or(false);
    assert!(
        found,
        "{name} not found on PATH: run scripts/setup.sh (apt sumo sumo-tools)"
    );
    let mut c = Command::new(name);
    c.env("SUMO_HOME", SUMO_HOME);
    c
}

fn run(mut c: Command) -> (String, String) {
    let out = c.output().expect("tool starts");
    let (so, se) = (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    );
    assert!(
        out.status.success(),
        "{c:?} failed: {}\n{so}\n{se}",
        out.status
    );
    (so, se)
}

/// Attributes of every element called `name` in an XML output file.
fn elements(path: &Path, name: &str) -> Vec<HashMap<String, String>> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut r = quick_xml::Reader::from_str(&text);
    let mut out = Vec::new();
    loop {
        match r.read_event().expect("SUMO writes well-formed XML") {
            Event::Start(e) | Event::Empty(e) if e.name().as_ref() == name.as_bytes() => {
                out.push(
                    e.attributes()
                        .map(|a| {
                            let a = a.unwrap();
                            (
                                String::from_utf8_lossy(a.key.as_ref()).into_owned(),
                                a.unescape_value().unwrap().into_owned(),
                            )
                        })
                        .collect(),
                );
            }
            Event::Eof => break,
            _ => {}
        }
    }
    out
}

fn num(attrs: &HashMap<String, String>, key: &str) -> f64 {
    attrs[key].parse().unwrap()
}

/// Drops netconvert's leading `<!-- generated on DATE ... -->` comment.
fn without_header(net: &str) -> &str {
    let start = net.find("<!-- generated on").expect("netconvert header");
    let end = start + net[start..].find("-->").expect("header ends") + 3;
    assert!(net[..start].trim().starts_with("<?xml"));
    &net[end..]
}

fn generated(dir: &Path) -> ScenarioFiles {
    write_scenario(&CourseDesign::night_course(), dir).expect("generator writes")
}

#[test]
fn generator_is_deterministic_and_committed_files_are_current() {
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let (fa, fb) = (generated(a.path()), generated(b.path()));
    let committed = ScenarioFiles::in_dir(&scenario_dir());
    let roles = |f: &ScenarioFiles| {
        [
            f.nodes.clone(),
            f.edges.clone(),
            f.netconvert_config.clone(),
            f.routes.clone(),
            f.additional.clone(),
            f.sumocfg.clone(),
        ]
    };
    for ((pa, pb), pc) in roles(&fa).iter().zip(roles(&fb)).zip(roles(&committed)) {
        let (x, y) = (std::fs::read(pa).unwrap(), std::fs::read(&pb).unwrap());
        assert!(x == y, "{} differs between two generations", pa.display());
        let c = std::fs::read(&pc).unwrap_or_else(|e| panic!("{}: {e}", pc.display()));
        assert!(
            x == c,
            "{} is not what the generator writes: run scripts/regen-night-course.sh",
            pc.display()
        );
    }
}

#[test]
fn committed_network_equals_generator_plus_netconvert() {
    let dir = tempfile::tempdir().unwrap();
    let files = generated(dir.path());
    let mut c = tool("netconvert");
    c.current_dir(dir.path())
        .arg("-c")
        .arg(&files.netconvert_config);
    run(c);
    let fresh = std::fs::read_to_string(&files.net).unwrap();
    let committed =
        std::fs::read_to_string(scenario_dir().join(format!("{BASE}.net.xml"))).unwrap();
    assert!(
        without_header(&fresh) == without_header(&committed),
        "the committed network is stale: run scripts/regen-night-course.sh"
    );
}

/// Runs the committed scenario with outputs redirected to `out` and extra arguments.
fn sumo_scenario(out: &Path, extra: &[&str]) -> (String, String) {
    let cfg = scenario_dir().join(format!("{BASE}.sumocfg"));
    let mut c = tool("sumo");
    c.arg("-c").arg(&cfg).args(["--no-step-log", "true"]);
    for (opt, file) in [
        ("--collision-output", "collisions.xml"),
        ("--statistic-output", "statistics.xml"),
        ("--fcd-output", "fcd.xml"),
        ("--tripinfo-output", "tripinfo.xml"),
    ] {
        c.arg(opt).arg(out.join(file));
    }
    c.args(extra);
    run(c)
}

fn statistic(out: &Path, element: &str, key: &str) -> f64 {
    num(&elements(&out.join("statistics.xml"), element)[0], key)
}

#[test]
fn scenario_loads_in_sumo_without_errors_and_tires_sit_where_the_export_says() {
    let out = tempfile::tempdir().unwrap();
    let (so, se) = sumo_scenario(out.path(), &["--end", "5"]);
    for text in [&so, &se] {
        assert!(!text.contains("Error"), "sumo reported an error: {text}");
        assert!(!text.contains("Warning"), "sumo warned: {text}");
    }
    assert_eq!(statistic(out.path(), "vehicles", "inserted"), 4.0);
    assert_eq!(statistic(out.path(), "safety", "collisions"), 0.0);

    // SUMO's own placement of the tire vehicles (FCD gives the front bumper) against the
    // exported obstacle centres.
    let course = ExportRequest::from_scenario(&scenario_dir(), 0)
        .unwrap()
        .export()
        .unwrap();
    let last_step: Vec<_> = elements(&out.path().join("fcd.xml"), "vehicle")
        .into_iter()
        .rev()
        .take(4)
        .collect();
    assert_eq!(course.obstacles.len(), 4);
    for v in last_step {
        let i: usize = v["id"].trim_start_matches("tire").parse().unwrap();
        let (x, y, angle) = (num(&v, "x"), num(&v, "y"), num(&v, "angle").to_radians());
        // Navigational angle: 0 = north, clockwise. Centre is 0.15 m behind the front.
        let centre = [x - 0.15 * angle.sin(), y - 0.15 * angle.cos()];
        let o = course.obstacles[i];
        let d = (o[0] - centre[0]).hypot(o[1] - centre[1]);
        eprintln!("tire{i}: SUMO and export {d:.4} m apart");
        assert!(
            d < 0.02,
            "tire{i}: SUMO {centre:?}, export {o:?} ({d:.3} m apart)"
        );
    }
}

#[test]
fn krauss_car_drives_the_whole_course_past_the_tires() {
    let out = tempfile::tempdir().unwrap();
    let car = out.path().join("krauss.rou.xml");
    std::fs::write(
        &car,
        format!(
            "<routes>\n    <vehicle id=\"krauss\" type=\"ego\" route=\"{EGO_ROUTE}\" depart=\"1\" \
             departLane=\"0\" departSpeed=\"max\"/>\n</routes>\n"
        ),
    )
    .unwrap();
    let routes = format!(
        "{},{}",
        scenario_dir().join(format!("{BASE}.rou.xml")).display(),
        car.display()
    );
    sumo_scenario(
        out.path(),
        &["-r", &routes, "--device.fcd.explicit", "krauss"],
    );
    assert_eq!(statistic(out.path(), "teleports", "total"), 0.0);
    assert_eq!(statistic(out.path(), "safety", "collisions"), 0.0);
    let trips = elements(&out.path().join("tripinfo.xml"), "tripinfo");
    let trip = trips
        .iter()
        .find(|t| t["id"] == "krauss")
        .expect("krauss arrived");
    let length = num(trip, "routeLength");
    assert!((length - 4800.0).abs() < 48.0, "route length {length}");

    // It passed every tire: the FCD holds it on each tire's lane beyond the tire.
    let set = RouteSet::read(&[scenario_dir().join(format!("{BASE}.rou.xml"))]).unwrap();
    let fcd = elements(&out.path().join("fcd.xml"), "vehicle");
    // The ego type has no random speed factor: it never exceeds the 25 m/s limit.
    let vmax = fcd.iter().map(|v| num(v, "speed")).fold(0.0, f64::max);
    assert!((24.0..=25.0).contains(&vmax), "top speed {vmax}");
    for tire in &set.stopped {
        let end = tire.stop.end_pos.unwrap();
        let passed = fcd
            .iter()
            .any(|v| v["lane"] == tire.stop.lane && num(v, "pos") > end + 4.5 + 1.0);
        assert!(
            passed,
            "krauss never got past {} on {}",
            tire.id, tire.stop.lane
        );
    }
}

#[test]
fn car_held_on_the_lane_centre_hits_the_first_tire_exactly_once() {
    let out = tempfile::tempdir().unwrap();
    let set = RouteSet::read(&[scenario_dir().join(format!("{BASE}.rou.xml"))]).unwrap();
    let route = set.route(EGO_ROUTE).unwrap();
    let first = &set.stopped[0];
    let (tire_edge, _) = first.stop.lane.rsplit_once('_').unwrap();
    let k = route.edges.iter().position(|e| e == tire_edge).unwrap();
    // Stop two edges later: well past the first tire, before the second.
    let stop_edge = &route.edges[k + 2];
    assert!(set.stopped[1..].iter().all(|t| {
        let (e, _) = t.stop.lane.rsplit_once('_').unwrap();
        route.edges.iter().position(|x| x == e).unwrap() > k + 2
    }));

    let (c, s, f) = (
        out.path().join("collisions.xml"),
        out.path().join("statistics.xml"),
        out.path().join("fcd.xml"),
    );
    let mut py = Command::new("/usr/bin/python3");
    py.env("SUMO_HOME", SUMO_HOME)
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/held_car.py"))
        .arg(scenario_dir().join(format!("{BASE}.sumocfg")))
        .args([&c, &s, &f])
        .arg(stop_edge);
    let _ = tool("sumo");
    let (stdout, _) = run(py);

    // SUMO counts one collision ...
    assert_eq!(statistic(out.path(), "safety", "collisions"), 1.0);
    // ... and every record it writes is that one contact: the held car and the first
    // tire, in consecutive steps.
    let records = elements(&c, "collision");
    eprintln!("collision records: {records:?}\nAPI: {stdout}");
    assert!(!records.is_empty(), "no collision recorded");
    let mut last_t: Option<f64> = None;
    for r in &records {
        let pair = [r["collider"].as_str(), r["victim"].as_str()];
        assert!(
            pair.contains(&"held") && pair.contains(&first.id.as_str()),
            "{r:?}"
        );
        let t = num(r, "time");
        if let Some(p) = last_t {
            assert!(
                (t - p - 0.1).abs() < 1e-6,
                "a second contact episode at {t}"
            );
        }
        last_t = Some(t);
    }
    assert!(!stdout.trim().is_empty(), "the API saw no collision");
    // The held car stayed on the lane centre.
    for v in elements(&f, "vehicle") {
        assert!(num(&v, "posLat").abs() < 1e-6, "{v:?}");
    }
}

/// Curves of a polyline found from its curvature alone: (start, end, radius) by station.
///
/// Curvature is the heading change between the chords [s - L, s] and [s, s + L] over L,
/// a symmetric window, so it crosses half its plateau value exactly where a curve ends.
fn curves(line: &Polyline) -> Vec<(f64, f64, f64)> {
    const L: f64 = 10.0;
    const DS: f64 = 0.5;
    let chord = |a: f64, b: f64| {
        let (p, q) = (line.point_at(a), line.point_at(b));
        (q[1] - p[1]).atan2(q[0] - p[0])
    };
    let wrap = |a: f64| {
        (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
    };
    let n = ((line.length() - 2.0 * L) / DS) as usize;
    let ks: Vec<(f64, f64)> = (0..n)
        .map(|i| {
            let s = L + i as f64 * DS;
            (s, wrap(chord(s, s + L) - chord(s - L, s)) / L)
        })
        .collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < ks.len() {
        if ks[i].1.abs() < 5e-4 {
            i += 1;
            continue;
        }
        let sign = ks[i].1.signum();
        let j = (i..ks.len())
            .find(|&j| ks[j].1 * sign < 5e-4)
            .unwrap_or(ks.len());
        let mut run: Vec<f64> = ks[i..j].iter().map(|k| k.1.abs()).collect();
        run.sort_by(f64::total_cmp);
        let plateau = run[run.len() / 2];
        let half = |k: &(f64, f64)| k.1 * sign >= plateau / 2.0;
        let start = ks[i..j].iter().find(|k| half(k)).unwrap().0;
        let end = ks[i..j].iter().rev().find(|k| half(k)).unwrap().0;
        out.push((start, end, 1.0 / plateau));
        i = j;
    }
    out
}

#[test]
fn exported_course_is_4800_m_with_tires_on_the_lane_centre_after_curves() {
    let file = ExportRequest::from_scenario(&scenario_dir(), 0)
        .unwrap()
        .export()
        .unwrap();
    assert_eq!(file.lane_width, 3.0);
    assert_eq!(file.obstacle_diameter, 0.3);
    let course = Course::new(file.clone()).unwrap();
    let length = course.length();
    assert!((length - 4800.0).abs() <= 48.0, "length {length}");
    eprintln!(
        "right-lane centre line: {length:.2} m, {} points",
        file.centerline.len()
    );

    let line = Polyline::new(file.centerline.iter().copied());
    let found = curves(&line);
    assert!(found.len() >= 6, "{found:?}");
    for (a, b, r) in &found {
        eprintln!("curve {a:7.1} .. {b:7.1} m, radius {r:6.1} m");
    }
    for (_, _, r) in &found {
        assert!((100.0..=400.0).contains(r), "radius {r} in {found:?}");
    }
    assert_eq!(file.obstacles.len(), 4);
    for (i, o) in file.obstacles.iter().enumerate() {
        let near = course.nearest(o[0], o[1]);
        assert!(
            near.distance < 0.05,
            "obstacle {i} is {} m off the centre line",
            near.distance
        );
        let (_, end, _) = *found
            .iter()
            .rev()
            .find(|c| c.1 < near.station)
            .expect("a curve before the obstacle");
        let gap = near.station - end;
        eprintln!(
            "obstacle {i}: station {:.2} m, {:.4} m off the centre line, {gap:.2} m after a curve",
            near.station, near.distance
        );
        assert!(
            (30.0..=80.0).contains(&gap),
            "obstacle {i}: {gap} m after a curve"
        );
    }
}

/// Chains `route` on lane 0 of a network from Debian's sumo-tools, and lets SUMO drive a
/// car along it: the car's front bumper (FCD) must stay on the exported centre line,
/// inside the junctions too. Returns the ids of the chained lanes.
fn game_route_matches_sumo(net_path: &Path, route: &[&str], speed: f64) -> Vec<String> {
    let route: Vec<String> = route.iter().map(|s| s.to_string()).collect();
    let net = Network::read(net_path).unwrap();
    let lanes = net.route_lanes(&route, 0).unwrap();
    let ids: Vec<String> = lanes.iter().map(|l| l.id.clone()).collect();
    let internal = lanes.iter().filter(|l| l.id.starts_with(':')).count();
    assert!(internal >= route.len() - 1, "{ids:?}");
    // Consecutive lanes meet: the chain has no gap at any joint.
    for pair in lanes.windows(2) {
        let (a, b) = (
            *pair[0].shape.points().last().unwrap(),
            pair[1].shape.points()[0],
        );
        assert!(
            (a[0] - b[0]).hypot(a[1] - b[1]) < 0.05,
            "{} -> {}",
            pair[0].id,
            pair[1].id
        );
    }
    let req = ExportRequest {
        net: net_path.to_path_buf(),
        route: route.clone(),
        lane: 0,
        obstacle_files: vec![],
        target_speed: speed,
    };
    let course = Course::new(req.export().unwrap()).unwrap();

    let out = tempfile::tempdir().unwrap();
    let rou = out.path().join("r.rou.xml");
    let vehicle = format!(
        "<routes>\n    <vehicle id=\"probe\" depart=\"0\" departLane=\"0\">\n        \
         <route edges=\"{}\"/>\n    </vehicle>\n</routes>\n",
        route.join(" ")
    );
    std::fs::write(&rou, vehicle).unwrap();
    let fcd = out.path().join("fcd.xml");
    let mut c = tool("sumo");
    c.arg("-n")
        .arg(net_path)
        .arg("-r")
        .arg(&rou)
        .arg("--fcd-output")
        .arg(&fcd);
    c.args([
        "--no-step-log",
        "true",
        "--end",
        "600",
        "--step-length",
        "0.1",
    ]);
    run(c);
    let rows = elements(&fcd, "vehicle");
    assert!(rows.len() > 50, "{} FCD rows", rows.len());
    let mut worst: f64 = 0.0;
    let mut edges_seen = Vec::<String>::new();
    let mut on_internal = 0;
    for v in &rows {
        let d = course.nearest(num(v, "x"), num(v, "y")).distance;
        worst = worst.max(d);
        let edge = v["lane"].rsplit_once('_').unwrap().0.to_string();
        if edge.starts_with(':') {
            on_internal += 1;
        } else if edges_seen.last() != Some(&edge) {
            edges_seen.push(edge);
        }
    }
    assert_eq!(edges_seen, route, "SUMO drove a different route");
    assert!(
        on_internal >= 10,
        "only {on_internal} FCD rows inside junctions"
    );
    eprintln!(
        "{}: {} FCD rows ({on_internal} in junctions), worst distance to the exported \
         centre line {worst:.4} m; lanes {ids:?}",
        net_path.display(),
        rows.len()
    );
    assert!(
        worst < 0.05,
        "SUMO's car was {worst} m off the exported centre line"
    );
    ids
}

#[test]
fn reader_chains_a_debian_game_network_route_through_junctions() {
    // grid6: traffic-light junctions, a right turn, and an edge whose lane length (80 m)
    // differs from its shape's geometric length; lanes without a width (SUMO's 3.2 m).
    let net = Path::new(GAME).join("grid6/grid6.net.xml");
    let route = [
        "left0to0/0",
        "0/0to1/0",
        "1/0tobottom1",
        "gneE29",
        "bottom_out",
    ];
    game_route_matches_sumo(&net, &route, 13.9);
    let file = ExportRequest {
        net,
        route: route.map(String::from).to_vec(),
        lane: 0,
        obstacle_files: vec![],
        target_speed: 13.9,
    }
    .export()
    .unwrap();
    assert_eq!(
        file.lane_width, 3.2,
        "SUMO's default width for lanes without one"
    );
}

#[test]
fn reader_follows_lane_widening_and_internal_junctions() {
    // cross: the one-lane 2fi widens to three lanes on 2si; the left turn into 3o leaves
    // from lane 2 and runs through two internal lanes (an internal junction), so lane 0
    // at the start must become lane 2 at the widening.
    let net = Path::new(GAME).join("cross/cross.net.xml");
    let ids = game_route_matches_sumo(&net, &["2fi", "2si", "3o", "3fo"], 13.9);
    assert!(ids.contains(&"2si_2".to_string()), "{ids:?}");
    let chain: Vec<&String> = ids.iter().filter(|i| i.starts_with(":0_")).collect();
    assert_eq!(chain.len(), 2, "{ids:?}");
}

#[test]
fn reader_parses_every_network_debian_ships_in_tools_game() {
    let mut nets = Vec::new();
    for dir in std::fs::read_dir(GAME).expect("sumo-tools is installed") {
        let dir = dir.unwrap().path();
        if dir.is_dir() {
            for f in std::fs::read_dir(&dir).unwrap() {
                let f = f.unwrap().path();
                if f.to_string_lossy().ends_with(".net.xml") {
                    nets.push(f);
                }
            }
        }
    }
    nets.sort();
    assert!(nets.len() >= 10, "{nets:?}");
    for p in &nets {
        let net = Network::read(p).unwrap_or_else(|e| panic!("{e}"));
        let normal = net.edges().iter().filter(|e| !e.id.starts_with(':'));
        assert!(normal.clone().count() > 0, "{}", p.display());
        for e in normal {
            for l in &e.lanes {
                assert!(l.shape.points().len() >= 2 && l.length > 0.0, "{}", l.id);
            }
        }
    }
}

#[test]
fn malformed_and_truncated_xml_name_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let net = std::fs::read_to_string(scenario_dir().join(format!("{BASE}.net.xml"))).unwrap();
    let lines: Vec<&str> = net.lines().collect();

    // Truncated in the middle of an element.
    let cut = lines.len() / 2;
    let truncated = dir.path().join("truncated.net.xml");
    let mut text = lines[..cut].join("\n");
    text.push_str("\n    <lane id=\"x\" sha");
    std::fs::write(&truncated, &text).unwrap();
    let e = Network::read(&truncated).unwrap_err().to_string();
    assert!(!e.contains('\n'), "{e}");
    assert!(
        e.starts_with(&format!("{}:{}:", truncated.display(), cut + 1)),
        "{e}"
    );

    // Truncated between elements: the open root is named.
    let short = dir.path().join("short.net.xml");
    std::fs::write(&short, lines[..cut].join("\n")).unwrap();
    let e = Network::read(&short).unwrap_err().to_string();
    assert!(
        e.contains(&short.display().to_string()) && e.contains("file ends inside <net>"),
        "{e}"
    );

    // A broken attribute on a known line.
    let (k, _) = lines
        .iter()
        .enumerate()
        .find(|(_, l)| l.contains("<lane "))
        .unwrap();
    let mut broken: Vec<String> = lines.iter().map(|s| s.to_string()).collect();
    broken[k] = broken[k].replacen("index=\"", "index=", 1);
    let bad = dir.path().join("bad.net.xml");
    std::fs::write(&bad, broken.join("\n")).unwrap();
    let e = Network::read(&bad).unwrap_err().to_string();
    assert!(
        e.starts_with(&format!("{}:{}: malformed XML", bad.display(), k + 1)),
        "{e}"
    );

    // A bad number in a route file.
    let rou = dir.path().join("bad.rou.xml");
    std::fs::write(
        &rou,
        "<routes>\n  <vType id=\"t\" length=\"short\"/>\n</routes>\n",
    )
    .unwrap();
    let e = RouteSet::read(&[&rou]).unwrap_err().to_string();
    assert_eq!(
        e,
        format!(
            "{}:2: <vType> attribute `length` = \"short\" is not a finite number",
            rou.display()
        )
    );
}

#[test]
fn a_lane_shape_of_one_point_is_refused_with_file_and_line() {
    // It was exported, a spurious vertex spliced into the course; SUMO refuses such a network.
    let dir = tempfile::tempdir().unwrap();
    let net = dir.path().join("one.net.xml");
    std::fs::write(
        &net,
        "<net>\n  <edge id=\"e\">\n    <lane id=\"e_0\" index=\"0\" speed=\"13.9\" length=\"10\" shape=\"5.0,1.0\"/>\n  </edge>\n</net>\n",
    )
    .unwrap();
    let e = Network::read(&net).unwrap_err().to_string();
    assert_eq!(
        e,
        format!(
            "{}:3: lane e_0 has a shape of 1 point; a lane shape needs at least 2",
            net.display()
        )
    );
}
