"""JCGM 101 uncertainty evaluation: Monte Carlo core, GUM framework, validation, reports.

The public names of the uncertainty package, gathered from its modules:

- :mod:`~avcmm_drake.metrology.uncertainty.core`: :func:`monte_carlo` (a priori
  and adaptive Monte Carlo, JCGM 101 7 and thesis 4.6; the adaptive procedure
  of JCGM 101 7.9 in :mod:`~avcmm_drake.metrology.uncertainty.adaptive`),
  :func:`monte_carlo_simulation` (the same for a ``simulate(rng, m)`` that draws
  and evaluates in one step, e.g. the CMM reuse method) and
  :class:`MonteCarloResult`;
- :mod:`~avcmm_drake.metrology.uncertainty.guf`: :func:`gum_uncertainty` (law of
  propagation of uncertainty, GUM 5) with :class:`GufResult`, and
  :func:`validate_guf` (JCGM 101 8) with :class:`GufValidation`;
- :mod:`~avcmm_drake.metrology.uncertainty.statistics`: :func:`coverage_interval`,
  :func:`numerical_tolerance`, :func:`adaptive_batch_size`,
  :func:`minimum_trials`;
- :mod:`~avcmm_drake.metrology.uncertainty.streams`: :func:`chunk_generators`,
  :func:`trial_generators` and the stream-to-trial mapping shared with the CMM
  Monte Carlo driver;
- :mod:`~avcmm_drake.metrology.uncertainty.report`: :func:`result_to_dict`,
  :func:`write_json`, :func:`write_samples_csv`, :func:`plot_histogram` and the
  budget writers :func:`budget_markdown`, :func:`plot_budget`,
  :func:`write_budget`;
- :mod:`~avcmm_drake.metrology.progress`: :class:`Cancelled`,
  :class:`ProgressBar`, :class:`ProgressInfo`.
"""

from ..progress import Cancelled, ProgressBar, ProgressCallback, ProgressInfo
from .core import (
    DEFAULT_MAX_TRIALS,
    ChunkValues,
    MonteCarloResult,
    monte_carlo,
    monte_carlo_simulation,
)
from .guf import GufResult, GufValidation, gum_uncertainty, validate_guf
from .report import (
    budget_markdown,
    plot_budget,
    plot_histogram,
    result_to_dict,
    write_budget,
    write_json,
    write_samples_csv,
)
from .statistics import (
    adaptive_batch_size,
    coverage_interval,
    minimum_trials,
    numerical_tolerance,
)
from .streams import (
    DEFAULT_CHUNK,
    ChunkStream,
    chunk_generators,
    chunk_stream,
    root_seed_sequence,
    trial_generators,
)

__all__ = [
    "DEFAULT_CHUNK",
    "DEFAULT_MAX_TRIALS",
    "Cancelled",
    "ChunkStream",
    "ChunkValues",
    "GufResult",
    "GufValidation",
    "MonteCarloResult",
    "ProgressBar",
    "ProgressCallback",
    "ProgressInfo",
    "adaptive_batch_size",
    "budget_markdown",
    "chunk_generators",
    "chunk_stream",
    "coverage_interval",
    "gum_uncertainty",
    "minimum_trials",
    "monte_carlo",
    "monte_carlo_simulation",
    "numerical_tolerance",
    "plot_budget",
    "plot_histogram",
    "result_to_dict",
    "root_seed_sequence",
    "trial_generators",
    "validate_guf",
    "write_budget",
    "write_json",
    "write_samples_csv",
]
