"""A user's pure-feedback plant, written as expressions: single runs, a batch and a sweep.

The plant is non-affine in x2 (ẋ1 = x1 + x2 + 0.1 x2³), so its canonical coordinates are not
its states (z2 = ẋ1, spec §1.2): dynsurf derives them.  Every path — one run, a threaded
batch, a sweep over a process pool — must give the same numbers to the last bit.
"""

from __future__ import annotations

from pathlib import Path

import pytest

import dynsurf as ds

USER = """
[scenario]
name = "user/non-affine"
[simulation]
t_final = 3.0
dt = 1e-3
[plant]
type = "expr"
states = ["x1", "x2"]
inputs = ["v"]
outputs = ["x1"]
params = { a = 1.0, b = 0.1 }
f = ["a*x1 + x2 + b*x2**3", "-x1 + (1 + 0.1*cos(x1))*v"]
x0 = [0.0, 0.0]
[actuator]
type = "saturation"
v_max = 40.0
[reference]
type = "expr"
y_d = "0.5*(sin(t) + sin(0.5*t))"
[controller]
type = "chen2016"
k = [6.0, 6.0]
lambda = 1.0
tau = [0.02]
delta = 0.5
sigma = 0.01
Gamma = 5.0
varpi = 10.0
r = [1.0, 5.0, 5.0, -0.1]
"""

SWEEP = """
name = "user-schemes"
base = "user.toml"
mode = "grid"
chunk_size = 2
metrics = ["IAE", "ISDE", "IAV", "ISDV"]

[[grid]]
path = "controller.scheme"
values = ["S1", "S2", "S3"]

[[grid]]
path = "plant.params.b"
values = [0.05, 0.1]
"""


@pytest.fixture
def user(tmp_path: Path) -> Path:
    p = tmp_path / "user.toml"
    p.write_text(USER, encoding="utf-8")
    return p


def test_user_plant_single_batch_and_sweep_agree_to_the_last_bit(user, tmp_path):
    pytest.importorskip("pyarrow")
    from dynsurf.sweeps import read_results, run_sweep

    base = ds.load(user)
    ovs = [{"controller.scheme": s, "plant.params.b": b}
           for s in ("S1", "S2", "S3") for b in (0.05, 0.1)]
    alone = [ds.simulate(base.with_(**ov), record=False) for ov in ovs]
    assert all(r.ok for r in alone)
    br = ds.simulate_batch(base, ovs, workers=2)
    (tmp_path / "sweep.toml").write_text(SWEEP, encoding="utf-8")
    rep = run_sweep(tmp_path / "sweep.toml", tmp_path / "out", workers=2, progress=False)
    assert rep.complete
    rows = read_results(tmp_path / "out").to_pydict()
    for i, ov in enumerate(ovs):
        met = alone[i].metrics()
        assert br.metrics[i] == met
        j = next(k for k in range(len(rows["IAE"]))
                 if rows["controller.scheme"][k] == ov["controller.scheme"]
                 and rows["plant.params.b"][k] == ov["plant.params.b"])
        for m in ("IAE", "ISDE", "IAV", "ISDV"):
            assert rows[m][j] == met[m], (ov, m)


def test_derived_coordinates_matter(user):
    # feeding back z = x (wrong for this plant) instead of the derived z is worse
    base = ds.load(user)
    data = base.model_dump(by_alias=True, exclude={"provenance"})
    good = ds.simulate(base, record=False).metrics()["IAE"]
    data["plant"]["z"] = ["x1", "x2"]
    with pytest.raises(ds.ScenarioError, match=r"plant\.z") as err:
        ds.from_dict(data)  # the wrong z is refused with the coordinate that differs
    assert "z2" in str(err.value) and "\n" not in str(err.value)
    assert good < 0.2


def test_user_plant_behind_an_actuator_chain(user):
    base = ds.load(user)
    data = base.model_dump(by_alias=True, exclude={"provenance"})
    data["actuator"] = [{"type": "dead_zone", "m": 1.0, "b": 0.5},
                        {"type": "rate_limit", "rate": 200.0},
                        {"type": "saturation", "v_max": 40.0}]
    sc = ds.from_dict(data)
    res = ds.simulate(sc)
    assert res.ok
    assert max(abs(res["v"])) <= 40.0
    clean = ds.simulate(base, record=False).metrics()["IAE"]
    assert res.metrics()["IAE"] != clean  # the chain acts on the loop
