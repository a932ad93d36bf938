//! A tiny SUMO scenario generated in a temp folder: a straight 300 m edge then a curved one,
//! two 3 m lanes, tires halted by stops in the right lane. Built with Debian's netconvert.
#![allow(dead_code)]

use riskfield_model::{Course, CourseFile};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;

/// libsumo holds one simulation per process: tests in one binary take turns.
pub static SUMO: Mutex<()> = Mutex::new(());

pub fn lock() -> std::sync::MutexGuard<'static, ()> {
    SUMO.lock().unwrap_or_else(|e| e.into_inner())
}

pub struct Tiny {
    pub dir: tempfile::TempDir,
    pub cfg: PathBuf,
    pub course: PathBuf,
    pub obstacles: Vec<[f64; 2]>,
}

/// Lane shape points of `lane_id` in a .net.xml (test helper; the scenario crate has the real reader).
fn lane_shape(net: &str, lane_id: &str) -> Vec<[f64; 2]> {
    let key = format!("<lane id=\"{lane_id}\"");
    let start = net
        .find(&key)
        .unwrap_or_else(|| panic!("lane {lane_id} not in net"));
    let rest = &net[start..];
    let s = rest.find("shape=\"").unwrap() + 7;
    let e = rest[s..].find('"').unwrap() + s;
    rest[s..e]
        .split(' ')
        .map(|p| {
            let mut it = p.split(',').map(|v| v.parse::<f64>().unwrap());
            [it.next().unwrap(), it.next().unwrap()]
        })
        .collect()
}

/// Tires at the given stop positions (m along e1_0, the right lane of the straight edge).
pub fn tiny(tire_positions: &[f64]) -> Tiny {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(
        d.join("n.nod.xml"),
        r#"<nodes>
  <node id="a" x="0" y="0"/>
  <node id="b" x="300" y="0"/>
  <node id="c" x="480" y="120"/>
</nodes>
"#,
    )
    .unwrap();
    std::fs::write(d.join("n.edg.xml"), r#"<edges>
  <edge id="e1" from="a" to="b" numLanes="2" width="3" speed="30" shape="0,0 300,0"/>
  <edge id="e2" from="b" to="c" numLanes="2" width="3" speed="30" shape="300,0 340,2 380,10 420,30 450,60 480,120"/>
</edges>
"#).unwrap();
    let st = Command::new("netconvert")
        .args([
            "--node-files",
            "n.nod.xml",
            "--edge-files",
            "n.edg.xml",
            "--offset.disable-normalization",
            "true",
            "--no-warnings",
            "true",
            "-o",
            "n.net.xml",
        ])
        .current_dir(d)
        .env("SUMO_HOME", "/usr/share/sumo")
        .output()
        .expect("netconvert (apt-get install sumo) must be installed");
    assert!(
        st.status.success(),
        "netconvert: {}",
        String::from_utf8_lossy(&st.stderr)
    );
    let mut rou = String::from(
        r#"<routes>
  <vType id="ego" length="4.5" width="1.8" minGap="0" accel="5" decel="9" sigma="0"/>
  <vType id="tire" length="0.3" width="0.3" minGap="0"/>
  <route id="ego" edges="e1 e2"/>
"#,
    );
    let mut obstacles = Vec::new();
    for (i, p) in tire_positions.iter().enumerate() {
        rou.push_str(&format!(
            "  <vehicle id=\"tire{i}\" type=\"tire\" route=\"ego\" depart=\"0\" departPos=\"{p}\" departSpeed=\"0\" departLane=\"0\">\n    <stop lane=\"e1_0\" endPos=\"{p}\" duration=\"100000\"/>\n  </vehicle>\n"
        ));
        // A stopped vehicle's front is at endPos; the tire's centre is half its length behind.
        obstacles.push([p - 0.15, -4.5]);
    }
    rou.push_str("</routes>\n");
    std::fs::write(d.join("r.rou.xml"), rou).unwrap();
    std::fs::write(
        d.join("s.sumocfg"),
        r#"<configuration>
  <input><net-file value="n.net.xml"/><route-files value="r.rou.xml"/></input>
</configuration>
"#,
    )
    .unwrap();
    let net = std::fs::read_to_string(d.join("n.net.xml")).unwrap();
    let mut centre: Vec<[f64; 2]> = Vec::new();
    for lane in ["e1_0", ":b_0_0", "e2_0"] {
        for p in lane_shape(&net, lane) {
            if centre
                .last()
                .is_none_or(|q| (q[0] - p[0]).hypot(q[1] - p[1]) > 1e-6)
            {
                centre.push(p);
            }
        }
    }
    let course = d.join("course.json");
    Course::new(CourseFile::new(centre, obstacles.clone()))
        .unwrap()
        .save(&course)
        .unwrap();
    Tiny {
        cfg: d.join("s.sumocfg"),
        course,
        obstacles,
        dir,
    }
}

pub fn write_course(path: &Path, centre: Vec<[f64; 2]>, obstacles: Vec<[f64; 2]>) {
    Course::new(CourseFile::new(centre, obstacles))
        .unwrap()
        .save(path)
        .unwrap();
}

/// Runs `body` in a child process of this test binary (libsumo allows one simulation per
/// process). The parent re-runs the exact test with `RF_SUMO_CHILD=1` and checks it passed.
pub fn isolated(name: &str, body: impl FnOnce()) {
    if std::env::var_os("RF_SUMO_CHILD").is_some() {
        body();
        return;
    }
    let exe = std::env::current_exe().unwrap();
    let out = Command::new(exe)
        .args(["--exact", name, "--test-threads=1", "--nocapture"])
        .env("RF_SUMO_CHILD", "1")
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.status.success() && text.contains("1 passed"),
        "child test {name} failed ({}):\n{text}",
        out.status
    );
}

/// Runs the test `name` of this binary in a child process with extra environment variables
/// (for example to compare two settings of the bridge, each in its own process) and checks
/// that it passed.
pub fn child(name: &str, envs: &[(&str, &str)]) {
    let exe = std::env::current_exe().unwrap();
    let out = Command::new(exe)
        .args(["--exact", name, "--test-threads=1", "--nocapture"])
        .env("RF_SUMO_CHILD", "1")
        .envs(envs.iter().copied())
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.status.success() && text.contains("1 passed"),
        "child test {name} {envs:?} failed ({}):\n{text}",
        out.status
    );
}

/// SUMO's XML output without its header comment (which names the files and the date), one
/// trimmed line per entry.
pub fn records(path: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let body = &text[text.find("-->").map_or(0, |i| i + 3)..];
    body.lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(str::to_owned)
        .collect()
}
