"""Robust controller tuning and calibration: ``dynsurf tune`` / :func:`tune`, ``dynsurf
calibrate`` / :func:`calibrate`.

Differential evolution over the decision variables of a scenario, every generation one block
of candidates × robust draws computed by the sweeps' executors into a sweep results directory,
feasibility first, resumable (``docs/tuning.md``, ``docs/calibration.md``).
"""

from dynsurf.tuning.calibration import CalibrationResult, calibrate, load_calibration
from dynsurf.tuning.spec import LoadedTune, TuneError, TuneSpec, load_tune, shipped_specs
from dynsurf.tuning.tune import TuneResult, evaluate, tune

__all__ = ["CalibrationResult", "LoadedTune", "TuneError", "TuneResult", "TuneSpec",
           "calibrate", "evaluate", "load_calibration", "load_tune", "shipped_specs", "tune"]
