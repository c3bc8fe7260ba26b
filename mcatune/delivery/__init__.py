"""From a tuned run to the simulator: named parameter sets (a run's best, a file, the
defaults) and their export as JSON, CSV, a Modelica model or a washout FMU."""

from mcatune.delivery.deliver import FORMATS, export_parameter_set, export_run, modelica_text
from mcatune.delivery.parameter_sets import (
    DEFAULTS,
    ParameterSet,
    defaults_set,
    load_parameter_file,
    parameter_set,
    run_best_set,
)

__all__ = [
    "DEFAULTS", "FORMATS", "ParameterSet", "defaults_set", "export_parameter_set", "export_run",
    "load_parameter_file", "modelica_text", "parameter_set", "run_best_set",
]
