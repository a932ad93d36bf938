"""riskfield.Course and riskfield.Driver: the numpy batch form, the command line's numbers,
bad input."""

import csv
import json

import numpy as np
import pytest

import riskfield
from conftest import NIGHT, PATH_WEIGHTS, ROOT, run_cli

COURSE = ROOT / "crates" / "model" / "benches" / "night-course.json"


@pytest.fixture(scope="module")
def course():
    return riskfield.Course.load(str(COURSE))


def states_near(course, n, seed=0):
    """n states near the centre line (the paper's drivers' typical situations)."""
    rng = np.random.default_rng(seed)
    line = course.centerline
    k = rng.integers(0, len(line) - 1, n)
    d = line[k + 1] - line[k]
    psi = np.arctan2(d[:, 1], d[:, 0]) + rng.normal(0, 0.05, n)
    off = rng.normal(0, 0.5, (n, 2))
    v = rng.uniform(10, 25, n)
    return np.column_stack([line[k, 0] + off[:, 0], line[k, 1] + off[:, 1], v, psi])


def test_batch_forms_equal_one_state_at_a_time(course):
    states = states_near(course, 200)
    d = riskfield.Driver(course, riskfield.PAPER_MEDIAN, seed=5)
    probs = d.policy(states)
    assert probs.shape == (200, len(d.controls)) == (200, 441)
    np.testing.assert_allclose(probs.sum(axis=1), 1.0, rtol=0, atol=1e-12)
    for i in (0, 17, 199):
        assert np.array_equal(probs[i], d.policy(tuple(states[i])))
    # The batch draws row by row from the driver's one stream.
    d.reset()
    batch = d.decide(states)
    d.reset()
    one = np.array([d.decide(list(s)) for s in states])
    assert batch.shape == (200, 2) and np.array_equal(batch, one)
    # Every drawn control is a grid control.
    grid = {tuple(u) for u in d.controls}
    assert all(tuple(u) in grid for u in batch)
    d.reset()
    nxt = d.step(states, 0.1)
    d.reset()
    assert np.array_equal(nxt, np.array([d.step(tuple(s), 0.1) for s in states]))
    # A step moves each car about v * dt along its heading.
    moved = np.hypot(nxt[:, 0] - states[:, 0], nxt[:, 1] - states[:, 1])
    np.testing.assert_allclose(moved, states[:, 2] * 0.1, atol=0.02)


def test_policy_is_the_model_of_riskfield_loglik(course, tmp_path):
    """The policy's log-probabilities of a log's controls sum to what `riskfield loglik` says."""
    log = tmp_path / "log.csv"
    params = ",".join(map(str, riskfield.PAPER_MEDIAN))
    run_cli("simulate", "--course", COURSE, "--params", params, "--steps", 50, "--seed", 4, "--out", log)
    rows = list(csv.DictReader(open(log)))
    d = riskfield.Driver(course, riskfield.PAPER_MEDIAN)
    states = np.array([[float(r[k]) for k in ("x", "y", "v", "psi")] for r in rows])
    probs = d.policy(states)
    ctl = d.controls
    idx = [int(np.argmin(np.hypot(ctl[:, 0] - float(r["u1"]), ctl[:, 1] - float(r["u2"])))) for r in rows]
    ours = float(np.sum(np.log(probs[np.arange(len(rows)), idx])))
    cli = json.loads(run_cli("loglik", "--course", COURSE, "--log", log, "--params", params, "--preview", 1.2).stdout)
    assert cli["samples"] == len(rows)
    assert ours == pytest.approx(cli["loglik"], rel=1e-12)


def test_step_by_step_equals_riskfield_simulate(course, tmp_path):
    """Driver.step from the same start with the same seed is `riskfield simulate`, bit for bit."""
    log = tmp_path / "sim.csv"
    params = ",".join(map(str, riskfield.PAPER_MEDIAN))
    run_cli("simulate", "--course", COURSE, "--params", params, "--steps", 100, "--seed", 11, "--out", log)
    rows = list(csv.DictReader(open(log)))
    d = riskfield.Driver(course, riskfield.PAPER_MEDIAN, seed=11)
    s = tuple(float(rows[0][k]) for k in ("x", "y", "v", "psi"))
    for r in rows[1:]:
        s = d.step(s, 0.1)
        expect = tuple(float(r[k]) for k in ("x", "y", "v", "psi"))
        assert s == pytest.approx(expect, rel=1e-15, abs=1e-12), r["t"]


def test_from_net_is_course_export(tmp_path):
    net = NIGHT / "night-course.net.xml"
    edges = [f"e{i:02d}" for i in range(37)]
    out = tmp_path / "c.json"
    run_cli("course", "export", "--net", net, "--route", ",".join(edges), "--lane", 0,
            "--obstacles", NIGHT / "night-course.rou.xml", "--out", out)
    c = riskfield.Course.from_net(str(net), edges, lane=0, obstacles=str(NIGHT / "night-course.rou.xml"))
    assert c.to_json() == out.read_text()
    assert len(c.obstacles) == 4 and c.length == pytest.approx(4800.46, abs=0.01)


def test_path_driver_brakes_for_a_slow_car_ahead(course):
    x, y = course.centerline[5]
    (x2, y2) = course.centerline[6]
    psi = float(np.arctan2(y2 - y, x2 - x))
    d = riskfield.Driver(course, PATH_WEIGHTS, risk="path", seed=0)
    s = (float(x), float(y), 20.0, psi)
    free = d.policy(s)
    ahead = [[x + 15 * np.cos(psi), y + 15 * np.sin(psi), psi, 5.0, 4.5, 1.8]]
    near = d.policy(s, others=ahead)
    u1 = d.controls[:, 0]
    assert float(near @ u1) < float(free @ u1) - 0.5, "a car 15 m ahead at 5 m/s should make it brake"


def test_sample_is_riskfield_sample(tmp_path):
    rows = riskfield.sample("paper", 5, seed=9)
    assert len(rows) == 5 and all(len(r) == 5 for r in rows)
    assert rows == riskfield.sample("paper", 5, seed=9)
    assert rows != riskfield.sample("paper", 5, seed=10)
    assert riskfield.mix_seed(0, 0) != riskfield.mix_seed(0, 1)


BAD = [
    (lambda c: riskfield.Driver(c, [1, 2, 3]), "3 weights for the paper risk model, which takes 5"),
    (lambda c: riskfield.Driver(c, [1, -2, 3, 4, 5]), "B"),
    (lambda c: riskfield.Driver(c, riskfield.PAPER_MEDIAN, risk="pathh"), "unknown risk model"),
    (lambda c: riskfield.Driver(c, riskfield.PAPER_MEDIAN, preview=0), "preview"),
    (lambda c: riskfield.Driver(c, {"A": 1, "B": None, "C": 0, "D": 1, "E": 1}), "B is null"),
    (lambda c: riskfield.Driver(c, riskfield.PAPER_MEDIAN).decide((0, 0, float("nan"), 0)), "must be finite"),
    (lambda c: riskfield.Driver(c, riskfield.PAPER_MEDIAN).decide((0, 0, -1, 0)), "v >= 0"),
    (lambda c: riskfield.Driver(c, riskfield.PAPER_MEDIAN).decide((0, 0, 1)), "4 numbers"),
    (lambda c: riskfield.Driver(c, riskfield.PAPER_MEDIAN).policy(np.zeros((3, 5))), "(N, 4)"),
    (lambda c: riskfield.Driver(c, riskfield.PAPER_MEDIAN).step((0, 0, 1, 0), dt=-1), "dt"),
    (lambda c: riskfield.Driver(c, PATH_WEIGHTS, risk="path").decide((0, 0, 1, 0), others=[[1, 2, 3]]), "6 numbers"),
    (lambda c: riskfield.Driver(c, PATH_WEIGHTS, risk="path").decide((0, 0, 1, 0), others=[[1, 2, 0, 1, -4, 2]]), "must be > 0 m"),
    (lambda c: riskfield.Driver(c, riskfield.PAPER_MEDIAN).decide((0, 0, 1, 0), others=[[1, 2, 0, 1, 4, 2]]), "path risk model only"),
    (lambda c: riskfield.sample("nonsense", 3), "nonsense"),
    (lambda c: riskfield.Course.from_net(str(NIGHT / "night-course.net.xml"), ["no-such-edge"]), "no-such-edge"),
]


@pytest.mark.parametrize("call,words", BAD)
def test_bad_input_raises_value_error(course, call, words):
    with pytest.raises(ValueError) as e:
        call(course)
    assert words in str(e.value)


@pytest.mark.parametrize("text", ['{"centerline": [[0, 0]]}', '{"centerline": [[0, 0], [1, 1]], "bogus": 1}',
                                  '{"centerline": [[0, 0], [1, 1]],\n "obstacles": [[1, "x"]]}', "{\n\n"])
def test_bad_course_file_is_the_command_lines_message(tmp_path, text):
    bad = tmp_path / "bad.json"
    bad.write_text(text)
    with pytest.raises(ValueError) as e:
        riskfield.Course.load(str(bad))
    p = run_cli("simulate", "--course", bad, "--params", "1,1,1,1,1", "--steps", 1, "--out", tmp_path / "o.csv", check=False)
    assert p.returncode == 2
    assert p.stderr.strip() == f"error: {e.value}", "the same one line as the command line"
    assert str(bad) in str(e.value)


def test_fit_is_riskfield_fits_json(tmp_path):
    log = tmp_path / "log.csv"
    run_cli("simulate", "--course", COURSE, "--params", "0.544,16.349,0.01,1.416,40.782", "--steps", 300, "--seed", 2, "--out", log)
    out = tmp_path / "fit.json"
    run_cli("fit", "--course", COURSE, "--log", log, "--preview", 1.2, "--out", out)
    ours = riskfield.fit(str(COURSE), str(log), preview=1.2)
    assert ours == json.loads(out.read_text())
    assert ours["A"] > 0 and ours["solver_status"] == "converged"
    grid = riskfield.fit(str(COURSE), str(log), preview=[1.0, 1.2], intervals=False)
    assert [p["value"] for p in grid["preview_profile"]["points"]] == [1.0, 1.2]
    with pytest.raises(FileNotFoundError):
        riskfield.fit(str(COURSE), str(tmp_path / "missing.csv"))


def _cli_fit(tmp_path, name, *args):
    out = tmp_path / f"{name}.json"
    run_cli("fit", *args, "--out", out)
    return json.loads(out.read_text())


def test_fit_of_fcd_among_road_users_is_riskfield_fits_json(tmp_path):
    """riskfield.fit with FCD input, risk path (road users: the FCD's other vehicles), a
    time-gap grid: the command line's fit.json."""
    traffic = NIGHT.parent / "night-course-traffic"
    run = tmp_path / "run"
    run_cli("sumo", "run", "--scenario", traffic, "--params", ",".join(map(str, PATH_WEIGHTS)), "--seed", 1,
            "--max-time", 20, "--fcd-all", "--out", run)
    fcd = run / "runs" / "run-00000" / "fcd.xml"
    args = ["--fcd", fcd, "--vehicle", "d00000", "--course", run / "course.json", "--scenario", traffic, "--risk", "path",
            "--preview", 1.2, "--time-gap-grid", "0.8,1.5", "--no-intervals"]
    want = _cli_fit(tmp_path, "fcd", *args)
    got = riskfield.fit(fcd=str(fcd), vehicle="d00000", course=str(run / "course.json"), scenario=str(traffic), risk="path",
                        preview=1.2, time_gap=[0.8, 1.5], intervals=False)
    assert got == want
    assert got["source"]["road_users"], "the FCD's other vehicles are road users"
    with pytest.raises(ValueError, match="time_gap"):
        riskfield.fit(str(COURSE), str(tmp_path / "x.csv"), time_gap=1.0)


def test_fit_segments_search_and_bootstrap_are_riskfield_fits_json(tmp_path):
    log = tmp_path / "log.csv"
    run_cli("simulate", "--course", COURSE, "--params", "0.544,16.349,0.01,1.416,40.782", "--steps", 600, "--seed", 4, "--out", log)
    want = _cli_fit(tmp_path, "seg", "--course", COURSE, "--log", log, "--preview-search", "0.8:1.4", "--search-tol", 0.05,
                    "--segments", "obstacles", "--no-intervals")
    got = riskfield.fit(str(COURSE), str(log), preview_search=(0.8, 1.4), search_tol=0.05, segments="obstacles", intervals=False)
    assert got == want and len(got["segments"]) >= 2
    want = _cli_fit(tmp_path, "boot", "--course", COURSE, "--log", log, "--preview", 1.2, "--bootstrap", 3, "--bootstrap-seed", 5)
    got = riskfield.fit(str(COURSE), str(log), preview=1.2, bootstrap=3, bootstrap_seed=5)
    assert got == want
    with pytest.raises(ValueError, match="not both"):
        riskfield.fit(str(COURSE), str(log), preview=1.0, preview_search=(0.8, 1.4))
