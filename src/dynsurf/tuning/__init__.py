"""Robust controller tuning: ``dynsurf tune SPEC.toml --out DIR`` and :func:`tune`.

Differential evolution over the decision variables of a scenario, every generation one
:func:`dynsurf.simulate_batch` of candidates × robust draws, feasibility first, resumable
(``docs/tuning.md``).
"""

from dynsurf.tuning.spec import LoadedTune, TuneError, TuneSpec, load_tune, shipped_specs
from dynsurf.tuning.tune import TuneResult, evaluate, tune

__all__ = ["LoadedTune", "TuneError", "TuneResult", "TuneSpec", "evaluate", "load_tune",
           "shipped_specs", "tune"]
