"""The closed loop: residual → missing effect → added effect → error before and after.

The package's rooms, in the order a loop run meets them:

* :mod:`.measurements`: the rows of a data file (kinds, units, checks);
* :mod:`.library`: the candidate effects, each mapping itself to
  :class:`oracle.effects.Effects`;
* :mod:`.forward`: the forward model (FE oracle runs, cached per parameter point);
* :mod:`.fitting`: MAP fits, the Laplace posterior, the profile likelihood;
* :mod:`.trace`: the score test and the size scan of each candidate;
* :mod:`.carry`: a refit carried to a finer resolution;
* :mod:`.stages`: one stage of the stepwise search, the pair step, the forward stages;
* :mod:`.revise`: backward and exchange steps on the final model;
* :mod:`.run`: :func:`run_loop`: base model, stages, revision, final model, verdict;
* :mod:`.report`: the report, its figure and its page;
* :mod:`.synthetic`: synthetic data with known effects.
"""

from .carry import _at_resolution
from .fitting import STEPS, Fit, Prior, default_prior, fit, profile_interval
from .forward import Forward
from .library import LAB_EFFECTS, LEVEL_EFFECTS, LIBRARY, NUCLEUS_RADIUS, SYNTHETIC_SIZES, Candidate, candidate, level_name
from .measurements import INDENT_KINDS, KINDS, VALUE_RANGE, Measurements, read_measurements
from .report import OUTCOMES, LoopReport, plot_residuals, write_report
from .run import run_loop
from .synthetic import TABLE1_LEVELS, synthetic_aspiration, synthetic_indentation
from .trace import SCAN, scan, score

__all__ = ["INDENT_KINDS", "KINDS", "LAB_EFFECTS", "LEVEL_EFFECTS", "LIBRARY", "NUCLEUS_RADIUS", "SCAN", "STEPS", "SYNTHETIC_SIZES",
           "TABLE1_LEVELS", "VALUE_RANGE", "OUTCOMES", "LoopReport", "Candidate", "Fit", "Forward", "Measurements", "Prior", "_at_resolution",
           "candidate", "default_prior", "fit", "level_name", "plot_residuals", "profile_interval", "read_measurements",
           "run_loop", "scan", "score", "synthetic_aspiration", "synthetic_indentation", "write_report"]
