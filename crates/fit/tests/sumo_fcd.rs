//! Reads FCD written by a real SUMO run (needs `sumo` and `netconvert` on PATH, as
//! scripts/setup.sh installs them): the converted states must sit on the lane centre with
//! the car centre half a length behind SUMO's front bumper, and the trial must be fittable.

use std::path::Path;
use std::process::Command;
use std::sync::Arc;

use riskfield_fit::driving::{build_dataset, samples_from_rows};
use riskfield_fit::fcd::{read_fcd, track_to_rows, vehicle_length};
use riskfield_fit::{fit, FitOptions};
use riskfield_model::{ControlGrid, Course, CourseFile, ObstacleTerm, RiskField};

fn run(cmd: &mut Command) {
    let out = cmd.output().unwrap_or_else(|e| {
        panic!("cannot run {cmd:?} (is SUMO installed? scripts/setup.sh): {e}")
    });
    assert!(
        out.status.success(),
        "{cmd:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn write(dir: &Path, name: &str, text: &str) {
    std::fs::write(dir.join(name), text).unwrap();
}

#[test]
fn fcd_of_a_real_sumo_run_converts_and_fits() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // A gentle S-bend so that the heading changes.
    write(
        d,
        "n.nod.xml",
        r#"<nodes><node id="a" x="0" y="0"/><node id="b" x="1500" y="0"/></nodes>"#,
    );
    write(
        d,
        "n.edg.xml",
        r#"<edges><edge id="e" from="a" to="b" numLanes="1" speed="30" width="3.2" shape="0,0 300,0 600,40 900,40 1200,0 1500,0"/></edges>"#,
    );
    run(Command::new("netconvert").current_dir(d).args([
        "-n",
        "n.nod.xml",
        "-e",
        "n.edg.xml",
        "-o",
        "n.net.xml",
        "--offset.disable-normalization",
        "--no-turnarounds",
    ]));
    write(
        d,
        "n.rou.xml",
        r#"<routes><vType id="car" length="4.50" width="1.8" sigma="0.5"/><route id="r" edges="e"/><vehicle id="v0" type="car" route="r" depart="0" departSpeed="15"/></routes>"#,
    );
    run(Command::new("sumo").current_dir(d).args([
        "-n",
        "n.net.xml",
        "-r",
        "n.rou.xml",
        "--step-length",
        "0.1",
        "--fcd-output",
        "fcd.xml",
        "--seed",
        "3",
        "--no-step-log",
        "true",
    ]));
    // The lane centre line from the network, as the course.
    let net = std::fs::read_to_string(d.join("n.net.xml")).unwrap();
    let shape = net
        .lines()
        .find(|l| l.contains("<lane id=\"e_0\""))
        .and_then(|l| l.split("shape=\"").nth(1))
        .and_then(|s| s.split('"').next())
        .expect("lane e_0 with a shape");
    let pts: Vec<[f64; 2]> = shape
        .split(' ')
        .map(|p| {
            let v: Vec<f64> = p.split(',').map(|x| x.parse().unwrap()).collect();
            [v[0], v[1]]
        })
        .collect();
    let course = Arc::new(Course::new(CourseFile::new(pts, vec![])).unwrap());

    let track = read_fcd(&d.join("fcd.xml"), "v0").unwrap();
    assert_eq!(track.vtype.as_deref(), Some("car"));
    let len = vehicle_length(d, track.vtype.as_deref(), "v0").unwrap();
    assert_eq!(len, 4.5);
    let rows = track_to_rows(&track, len);
    assert!(rows.len() > 500, "{} records", rows.len());
    let mut offs = Vec::new();
    for (r, rec) in rows.iter().zip(&track.records) {
        // Built-in drivers keep the lane centre with their front; the centre, half a length
        // behind along the heading, cuts the polyline's corners (7.6 degrees here) by at
        // most 2.25 m * sin(7.6 deg) = 0.3 m and is on the line elsewhere.
        let off = course.distance_to_centerline(r.state.x, r.state.y);
        assert!(off < 0.31, "centre {off} m off the lane at t = {}", r.t);
        offs.push(off);
        // Centre = front - L/2 along the heading.
        let (s, c) = r.state.psi.sin_cos();
        assert!(
            (r.state.x + 2.25 * c - rec.x).abs() < 1e-9
                && (r.state.y + 2.25 * s - rec.y).abs() < 1e-9
        );
        // The math heading agrees with the direction of travel.
        let ([_, _], heading) = course.point_at(course.station(r.state.x, r.state.y));
        let dpsi = riskfield_fit::driving::wrap_angle(r.state.psi - heading);
        // At a corner the centre may still be nearest the previous segment: 0.133 rad.
        assert!(
            dpsi.abs() < 0.14 || r.state.v < 0.1,
            "heading off by {dpsi} at t = {}",
            r.t
        );
    }
    offs.sort_by(f64::total_cmp);
    assert!(
        offs[offs.len() / 2] < 1e-3,
        "median offset {}",
        offs[offs.len() / 2]
    );
    // Fit it (no intervals: speed only matters here); the weights come out finite or flagged.
    let grid = ControlGrid::paper_default();
    let smp = samples_from_rows(&rows, &grid, 1, "fcd.xml").unwrap();
    assert!(smp.derived);
    let field = RiskField::new(course, grid, 1.2, ObstacleTerm::Paper).unwrap();
    let data = build_dataset(&field, &smp.samples, true).unwrap();
    let est = fit(
        &data,
        &FitOptions {
            intervals: false,
            ..Default::default()
        },
        &mut (),
    )
    .unwrap();
    assert!(est.loglik.is_finite() && est.loglik < 0.0);
    // No obstacles: the obstacle feature is zero everywhere, which must be reported.
    let b = &est.weights[1];
    assert!(
        b.value.is_none()
            && b.unidentified
                .as_ref()
                .unwrap()
                .message
                .starts_with("B is not identified")
    );
}
