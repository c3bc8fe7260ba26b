"""Frequency-domain side of mcatune: the washout's linear model derived from its FMU's own
equations, OMCT-style tests (path a: that model; path b: sinusoidal runs through the FMUs),
criteria and presentation.

Modules, each importing only those before it (docs/frequency.md)::

    omct_catalog -> omct_result -> criteria -> omct_report
    lti -> linear, criteria -> omct -> sine_runs
"""

from .criteria import (
    DEFAULT_CRITERIA_PATH,
    Criteria,
    check,
    criteria_penalty,
    load_criteria,
    omct_frame,
    sinacori_fidelity,
)
from .linear import (
    ActiveLimitError,
    LinearModelUnavailable,
    frequency_response,
    has_linear_model,
    linear_model,
    washout_defaults,
)
from .lti import LinearModel, TransferFunction
from .omct import (
    OmctPenalty,
    bode_data,
    felt_responses,
    omct_model,
    omct_penalty,
    omct_responses,
    washout_linear_model,
)
from .omct_catalog import OMCT_FREQUENCIES_RAD_S, OMCT_TESTS, OmctTest
from .omct_report import bode_text, plot_omct
from .omct_result import OmctResult
from .sine_runs import Agreement, RunSettings, SmallSignal, fit_sine, omct_fmu

__all__ = [
    "DEFAULT_CRITERIA_PATH", "Criteria", "check", "criteria_penalty", "load_criteria",
    "omct_frame", "sinacori_fidelity", "ActiveLimitError", "LinearModelUnavailable",
    "frequency_response", "has_linear_model", "linear_model", "washout_defaults", "OmctResult",
    "LinearModel", "TransferFunction",
    "bode_data", "felt_responses", "omct_model", "omct_responses", "washout_linear_model",
    "OmctPenalty", "omct_penalty",
    "OMCT_FREQUENCIES_RAD_S", "OMCT_TESTS", "OmctTest", "bode_text", "plot_omct",
    "Agreement", "RunSettings", "SmallSignal", "fit_sine", "omct_fmu",
]
