"""dynsurf: adaptive neural dynamic surface control, reproduced faithfully and run fast.

Examples
--------
>>> import dynsurf as ds
>>> sc = ds.scenario("chen2016/smd-case1")                       # doctest: +SKIP
>>> res = ds.simulate(sc.with_(**{"actuator.v_max": 10}))        # doctest: +SKIP
>>> res.metrics()["IAE"]                                         # doctest: +SKIP
"""

from dynsurf._numba_cache import configure as _configure_cache

_configure_cache()

from dynsurf.engine.batch import BatchResult, monte_carlo, simulate_batch  # noqa: E402
from dynsurf.engine.python_plant import PythonPlant  # noqa: E402
from dynsurf.engine.realtime import Controller, PlantSimulator, controller  # noqa: E402
from dynsurf.engine.simulate import simulate  # noqa: E402
from dynsurf.plants.function import FunctionPlant, plant  # noqa: E402
from dynsurf.results.result import Result, SimulationStopped, Status  # noqa: E402
from dynsurf.scenarios.loader import (  # noqa: E402
    ScenarioError,
    builtin_names,
    from_dict,
    load,
    with_overrides,
)
from dynsurf.scenarios.schema import Scenario  # noqa: E402
from dynsurf.tuning import calibrate, tune  # noqa: E402

__version__ = "0.1.0"


def scenario(name: str) -> Scenario:
    """Load a built-in scenario by name (``dynsurf list`` shows them)."""
    return load(name)


__all__ = ["BatchResult", "Controller", "FunctionPlant", "PlantSimulator", "PythonPlant",
           "Result", "Scenario", "ScenarioError", "SimulationStopped", "Status",
           "builtin_names", "calibrate", "controller", "from_dict", "load", "monte_carlo", "plant",
           "scenario", "simulate", "simulate_batch", "tune", "with_overrides"]
