//! The `path` speed term's leader-dependent target (`PathRisk::speed_horizon`).

use std::sync::Arc;

use riskfield_model::{
    Body, ControlGrid, Course, CourseFile, Model, PathRisk, RiskField, Scene, State, Weights,
    Workspace,
};

fn straight(v_des: f64) -> Arc<Course> {
    let mut f = CourseFile::new(vec![[0.0, 0.0], [500.0, 0.0]], Vec::new());
    f.target_speed = v_des;
    f.lane_width = 3.6;
    Arc::new(Course::new(f).unwrap())
}

fn field(h: Option<f64>) -> RiskField {
    RiskField::path(
        straight(15.0),
        ControlGrid::path_default(),
        1.0,
        PathRisk {
            speed_horizon: h,
            ..PathRisk::default()
        },
    )
    .unwrap()
}

fn scene(bodies: &[Body]) -> Scene {
    let mut s = Scene::new();
    for b in bodies {
        s.push_user(*b).unwrap();
    }
    s
}

#[test]
fn the_target_is_the_speed_the_leader_lets_the_car_reach() {
    let car = State::new(100.0, 0.0, 3.0, 0.0);
    // Leader 20 m ahead (centres), 4.5 m long: bumper gap 15.5 m; at 6 m/s.
    let lead = Body::new(120.0, 0.2, 0.0, 6.0, 4.5, 1.8);
    let f = field(Some(5.0));
    let want = 6.0 + (15.5 - 2.0 - 6.0) / 5.0;
    assert!((f.speed_target(&car, &scene(&[lead])) - want).abs() < 1e-9);
    // A car in the next lane, or one behind, is no leader: no wish to speed up.
    let beside = Body::new(120.0, 3.6, 0.0, 6.0, 4.5, 1.8);
    let behind = Body::new(80.0, 0.0, 0.0, 6.0, 4.5, 1.8);
    assert_eq!(f.speed_target(&car, &scene(&[beside, behind])), 3.0);
    // Far ahead the target speed caps it; a stopped leader close by holds it at 0.
    let far = Body::new(400.0, 0.0, 0.0, 6.0, 4.5, 1.8);
    assert_eq!(f.speed_target(&car, &scene(&[far])), 15.0);
    let stopped = Body::new(106.0, 0.0, 0.0, 0.0, 4.5, 1.8);
    assert_eq!(f.speed_target(&car, &scene(&[stopped])), 0.0);
    // The paper's target without a horizon.
    assert_eq!(field(None).speed_target(&car, &scene(&[lead])), 15.0);
}

#[test]
fn a_queued_car_pulls_away_when_its_leader_does() {
    // At 1 m/s, 9 m (bumper to bumper) behind a leader: at rest, the target is 1.4 m/s;
    // once the leader has pulled away at 8 m/s, 8 + (9 - 2 - 8) / 5 = 7.8 m/s.
    let w = Weights::new(vec![0.5, 0.0, 0.3, 0.5, 30.0, 0.3]).unwrap();
    let car = State::new(100.0, 0.0, 1.0, 0.0);
    let mean_u1 = |h: Option<f64>, v_lead: f64| {
        let m = Model::from_field(field(h), w.clone()).unwrap();
        let sc = scene(&[Body::new(113.5, 0.0, 0.0, v_lead, 4.5, 1.8)]);
        let mut ws = Workspace::default();
        let p = m.decide_in(&car, &sc, &mut ws).probs().to_vec();
        let grid = m.field().grid().controls();
        p.iter().zip(grid).map(|(p, u)| p * u.u1).sum::<f64>()
    };
    let (rest, away) = (mean_u1(Some(5.0), 0.0), mean_u1(Some(5.0), 8.0));
    assert!(away > 1.0 && away > rest + 1.0, "rest {rest}, away {away}");
}
