"""The package's Python conventions: named layouts, NumPy conversion, vectorised queries,
pickling, version, standard exceptions, docstrings and stubs."""

import ast
import math
import multiprocessing
import pathlib
import pickle
import re

import numpy as np
import pytest

import riskfield
from conftest import NIGHT, PATH_WEIGHTS, ROOT

PYI = ROOT / "python" / "riskfield" / "_riskfield.pyi"


@pytest.fixture(scope="module")
def course():
    return riskfield.Course.from_scenario(str(NIGHT))


def test_named_layouts(course):
    d = riskfield.Driver(course, riskfield.PAPER_MEDIAN, seed=3)
    s = d.step(riskfield.State(x=10.0, y=-1.5, v=20.0, psi=0.0))
    assert isinstance(s, riskfield.State) and s._fields == ("x", "y", "v", "psi")
    assert s.x > 10.0 and s.v == pytest.approx(20.0, abs=0.2)
    u = d.decide(s)
    assert isinstance(u, riskfield.Control) and u._fields == ("u1", "u2")
    assert riskfield.RoadUser._fields == ("x", "y", "psi", "v", "length", "width")
    # A road user given by name, and the same row swapped into the state's order (v, psi).
    p = riskfield.Driver(course, PATH_WEIGHTS, risk="path", seed=1)
    ahead = riskfield.RoadUser(x=40.0, y=-1.5, psi=0.0, v=5.0, length=4.5, width=1.8)
    assert p.policy(s, others=[ahead]).shape == (len(p.controls),)
    with pytest.raises(ValueError, match=r"speed v = -0.1 is negative .*\(x, y, psi, v, length, width\)"):
        p.decide(s, others=[(40.0, -1.5, 5.0, -0.1, 4.5, 1.8)])


def test_sumo_frame_conversions():
    # East-bound (compass 90 deg = math heading 0), front bumper 2.25 m ahead of the centre.
    cx, cy, psi = riskfield.from_sumo(12.25, 3.0, 90.0, 4.5)
    assert (cx, cy) == pytest.approx((10.0, 3.0)) and psi == pytest.approx(0.0, abs=1e-12)
    x, y, angle = riskfield.to_sumo(10.0, 3.0, math.pi / 2, 4.5)     # north-bound
    assert (x, y, angle) == pytest.approx((10.0, 5.25, 0.0), abs=1e-9)
    for a in (0.0, 33.0, 181.0, 359.0):
        back = riskfield.to_sumo(*riskfield.from_sumo(1.0, 2.0, a, 4.5), 4.5)
        assert back[:2] == pytest.approx((1.0, 2.0)) and back[2] % 360 == pytest.approx(a)
    r = riskfield.road_user_from_sumo(12.25, 3.0, 90.0, 7.0, 4.5, 1.8)
    assert isinstance(r, riskfield.RoadUser) and (r.x, r.v, r.length) == pytest.approx((10.0, 7.0, 4.5))


def test_numpy_dtypes_and_lists_of_rows(course):
    d = riskfield.Driver(course, riskfield.PAPER_MEDIAN)
    rows = [[10.0, -1.5, 20.0, 0.0], [30.0, -1.0, 18.0, 0.01]]
    want = d.policy(np.array(rows))
    for given in (np.array(rows, dtype=np.float32).astype(np.float64), rows, np.array(rows, dtype=np.float32)):
        got = d.policy(given)
        assert got.shape == want.shape
    np.testing.assert_array_equal(d.policy(rows), want)
    f32 = np.array(rows, dtype=np.float32)
    np.testing.assert_array_equal(d.policy(f32), d.policy(f32.astype(np.float64)))
    ints = np.array([[10, -1, 20, 0], [30, -1, 18, 0]])
    np.testing.assert_array_equal(d.policy(ints), d.policy(ints.astype(np.float64)))
    np.testing.assert_array_equal(d.policy(np.array(rows[0], dtype=np.float32)), d.policy(tuple(np.float32(v) for v in rows[0])))
    p = riskfield.Driver(course, PATH_WEIGHTS, risk="path")
    users = np.array([[40, -1, 0, 5, 4, 2]], dtype=np.int32)
    np.testing.assert_array_equal(p.policy(rows[0], others=users), p.policy(rows[0], others=users.astype(float).tolist()))


def test_vectorised_station_and_distance(course):
    xs = np.linspace(0.0, 300.0, 12).reshape(3, 4)
    ys = np.full_like(xs, -1.0)
    st, di = course.station(xs, ys), course.distance(xs, ys)
    assert st.shape == di.shape == (3, 4)
    for i in range(3):
        for j in range(4):
            assert st[i, j] == course.station(xs[i, j], ys[i, j])
            assert di[i, j] == course.distance(xs[i, j], ys[i, j])
    assert course.station([0.0, 10.0], -1.0).shape == (2,), "broadcasts a scalar"
    assert isinstance(course.station(5.0, -1.0), float)
    with pytest.raises(ValueError, match="element 1"):
        course.distance([0.0, float("nan")], [0.0, 0.0])


def _draws(driver):
    return [tuple(driver.decide((10.0 + k, -1.5, 20.0, 0.0))) for k in range(5)]


def test_pickling(course):
    c2 = pickle.loads(pickle.dumps(course))
    assert c2.to_json() == course.to_json()
    d = riskfield.Driver(course, PATH_WEIGHTS, risk="path", preview=1.0, seed=11, time_gap=1.5, length=4.0)
    d.decide((10.0, -1.5, 20.0, 0.0))                    # somewhere into its stream
    d2 = pickle.loads(pickle.dumps(d))
    assert (d2.risk, d2.weights, d2.preview, d2.seed, d2.length) == (d.risk, d.weights, d.preview, d.seed, d.length)
    assert _draws(d2) == _draws(d), "an unpickled driver draws what the original draws next"


def test_drivers_go_to_worker_processes(course):
    drivers = [riskfield.Driver(course, riskfield.PAPER_MEDIAN, seed=s) for s in range(3)]
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        got = pool.map(_draws, drivers)
    assert got == [_draws(riskfield.Driver(course, riskfield.PAPER_MEDIAN, seed=s)) for s in range(3)]


def test_version():
    text = (ROOT / "python" / "pyproject.toml").read_text()
    assert riskfield.__version__ == re.search(r'^version = "([^"]+)"', text, re.M).group(1)


def test_standard_exceptions(course, tmp_path):
    missing = tmp_path / "nope.json"
    with pytest.raises(FileNotFoundError) as e:
        riskfield.Course.load(str(missing))
    assert e.value.filename == str(missing)
    with pytest.raises(FileNotFoundError):
        riskfield.Course.from_net(str(tmp_path / "no.net.xml"), ["e00"])
    with pytest.raises(FileNotFoundError):
        riskfield.Course.from_scenario(str(tmp_path / "no-scenario"))
    with pytest.raises(FileNotFoundError):
        riskfield.fit(str(tmp_path / "c.json"), str(tmp_path / "l.csv"))
    for call in (lambda: riskfield.Driver(course, riskfield.PAPER_MEDIAN, seed=-1),
                 lambda: riskfield.Driver(course, riskfield.PAPER_MEDIAN).reset(seed=-5),
                 lambda: riskfield.sample("paper", 3, seed=-1),
                 lambda: riskfield.mix_seed(-1, 0),
                 lambda: riskfield.Driver(course, riskfield.PAPER_MEDIAN, seed=2 ** 64)):
        with pytest.raises(ValueError, match="must be an integer between 0 and"):
            call()
    with pytest.raises(TypeError):
        riskfield.Driver(course, riskfield.PAPER_MEDIAN, seed="seven")
    with pytest.raises(TypeError):
        riskfield.Driver(course, riskfield.PAPER_MEDIAN).decide("fast")


def test_messages_show_no_rust_debug_format(course):
    p = riskfield.Driver(course, PATH_WEIGHTS, risk="path")
    for bad in ([[float("nan"), 0, 0, 1, 4, 2]], [[1, 2, 0, 1, 0, 2]], [[1, 2, 0, 1, 4]]):
        with pytest.raises(ValueError) as e:
            p.decide((0.0, 0.0, 1.0, 0.0), others=bad)
        assert "{" not in str(e.value) and "Body" not in str(e.value), str(e.value)


def test_help_says_what_the_weights_mean():
    doc = riskfield.Driver.__doc__
    for words in ("A (1/m^2): lane keeping", "B (no unit): obstacles", "C (s^2/m^2): speed keeping",
                  "D (s^4/m^2): acceleration cost", "E (s^2/rad^2): turning cost", "F (no unit, `path` only): road users",
                  "State(x, y, v, psi)", "RoadUser(x, y, psi, v,", "front bumpers"):
        assert words in doc, words
    assert "(m/s)" in riskfield.State.__doc__ and "psi before v" in riskfield.RoadUser.__doc__


def test_star_import_leaves_sumos_traci_alone():
    ns = {}
    exec("import traci\nfrom riskfield import *", ns)
    assert ns["traci"].__name__ == "traci", "riskfield's submodule must not shadow SUMO's traci"
    assert "traci" not in riskfield.__all__


def test_stubs_are_the_public_surface():
    tree = ast.parse(PYI.read_text())
    names = {n.name for n in tree.body if isinstance(n, (ast.ClassDef, ast.FunctionDef))}
    assert not {n for n in names if n.startswith("_")}, "no private names in the stubs"
    assert "Fleet" not in names and "helper_source" not in names
    public = set(riskfield.__all__) - {"PAPER_MEDIAN", "__version__"}
    assert public <= names, f"in __all__ but not in the stubs: {public - names}"
    for n in names:
        assert hasattr(riskfield._riskfield, n), f"stub {n} names nothing real"
    driver = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "Driver")
    decides = [f for f in driver.body if isinstance(f, ast.FunctionDef) and f.name == "decide"]
    assert len(decides) == 2 and all(any(getattr(d, "id", None) == "overload" for d in f.decorator_list) for f in decides)
    assert "Control" in ast.unparse(decides[0].returns) and "NDArray" in ast.unparse(decides[1].returns)
    assert (pathlib.Path(riskfield.__file__).parent / "py.typed").exists()
