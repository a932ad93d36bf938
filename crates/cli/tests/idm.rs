//! `riskfield idm` with SUMO for real: an IDM car (tau 1.0 and 1.5 s) behind the slow leader
//! of night-course-traffic, a `path` driver fitted to its FCD, and that driver behind the same
//! leader. Tolerances come from measurements (docs/src/fitting.md, "IDM as a second data source").

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

fn scenario(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../sumo-scenarios")
        .join(name)
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

#[test]
fn path_drivers_fitted_to_idm_keep_its_gaps_and_never_touch_the_leader() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("idm");
    let o = Command::new(env!("CARGO_BIN_EXE_riskfield"))
        .args(["idm", "--scenario"])
        .arg(scenario("night-course-traffic"))
        .args([
            "--idm-tau",
            "1.0,1.5",
            "--seeds",
            "3",
            "--replicates",
            "2",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let v: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("idm.json")).unwrap()).unwrap();
    let cs = v.as_array().unwrap();
    assert_eq!(cs.len(), 2);
    let mut fitted_medians = Vec::new();
    for c in cs {
        let tau = f(&c["idm_tau"]);
        // IDM's steady state behind a leader at v = 10 m/s with v0 = 20 m/s, s0 = 2 m:
        // s = (s0 + v tau) / sqrt(1 - (v / v0)^4); SUMO really got this tau.
        let theory = (2.0 + 10.0 * tau) / (1.0f64 - 1.0 / 16.0).sqrt() / 10.0;
        let idm = f(&c["idm"]["median"]);
        assert!(
            (idm / theory - 1.0).abs() < 0.1,
            "IDM tau {tau}: median gap {idm} s, steady state {theory} s"
        );
        assert_eq!(
            c["idm"]["vehicle_collisions"], 0,
            "IDM tau {tau} touched a vehicle"
        );
        // The fit converges, and its time gap is an interior maximum of the 0.3..8 s search.
        let fit = &c["fit"];
        assert_eq!(fit["status"], "converged", "tau {tau}: {fit}");
        assert!(f(&fit["kkt_residual"]) < 1e-5, "tau {tau}: {fit}");
        assert!(f(&fit["samples"]) >= 1000.0, "tau {tau}: {fit}");
        let tg = f(&fit["time_gap"]);
        assert!(
            tg > 0.35 && tg < 7.9,
            "tau {tau}: fitted time gap {tg} s at the end of the search"
        );
        // The fitted driver never touches the leader (or anything), and keeps IDM's median
        // gap within 20 % (measured: 0.93..0.99 of IDM's per run) and a 5th percentile above 0.5 s.
        let runs = c["fitted"].as_array().unwrap();
        assert_eq!(runs.len(), 2);
        let mut medians = Vec::new();
        for r in runs {
            assert_eq!(
                r["vehicle_collisions"], 0,
                "tau {tau}: fitted driver touched a vehicle: {r}"
            );
            assert!(
                f(&r["following_steps"]) > 1000.0,
                "tau {tau}: the fitted driver hardly followed: {r}"
            );
            let m = f(&r["median"]);
            assert!(
                (0.8..1.25).contains(&(m / idm)),
                "tau {tau}: fitted median gap {m} s against IDM's {idm} s"
            );
            assert!(f(&r["p05"]) > 0.5, "tau {tau}: {r}");
            medians.push(m);
        }
        fitted_medians.push(medians.iter().sum::<f64>() / medians.len() as f64);
    }
    // A longer IDM headway gives a fitted driver that keeps a longer gap.
    assert!(
        fitted_medians[1] > fitted_medians[0] + 0.2,
        "{fitted_medians:?}"
    );
    let md = std::fs::read_to_string(out.join("idm.md")).unwrap();
    assert!(md.contains("| 1.5 | 3 |"), "{md}");
}

#[test]
fn a_scenario_without_a_leader_is_one_line_and_exit_2() {
    let d = tempfile::tempdir().unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_riskfield"))
        .args(["idm", "--scenario"])
        .arg(scenario("night-course"))
        .args(["--idm-tau", "1", "--max-time", "40", "--out"])
        .arg(d.path().join("x"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("no moving vehicle 'leader'"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(!err.contains("panicked"), "{err}");
}
