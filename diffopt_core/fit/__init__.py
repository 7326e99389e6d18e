"""The fit: `fit(bundle, config, prior)` runs the three DiffOpt stages; `initial_motion` is the "init" baseline."""

from diffopt_core.fit.config import FitConfig, LossWeights, StageIters, config_from_dict, fit_preset
from diffopt_core.fit.optimize import FitResult, Progress, fit
from diffopt_core.fit.baseline import initial_motion

__all__ = ["FitConfig", "FitResult", "LossWeights", "Progress", "StageIters", "config_from_dict", "fit",
           "fit_preset", "initial_motion"]
