"""``docs/config.md``, generated from the run config's schema
(:class:`mcatune.runs.tune_config.TuneConfig`): every table and key, what it expects and its
default, and each optimizer's options (``tests/test_config.py`` checks the file is this
text)."""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel

from mcatune.runs.config import TRACE_FORMS, show
from mcatune.runs.tune_config import (
    DEFAULT_MAX_EVALUATIONS,
    TABLES,
    TRACE_TABLES,
    WHOLE_TABLES,
    TuneConfig,
    field_class,
    table_keys,
)
from mcatune.tuning.fidelity import DESCRIPTIONS as SCREENING_DESCRIPTIONS
from mcatune.tuning.fidelity import ScreeningSpec
from mcatune.tuning.optimizers import MULTI_OBJECTIVE_OPTIMIZERS, OPTIMIZERS, option_model


def config_reference() -> str:
    """``docs/config.md``: every table and key of the schema, what it expects and its
    default (the test suite checks the file is this text)."""
    defaults = TuneConfig(name="x", trace_path=Path("trace.csv")).model_dump()
    special = {("run", "name"): "the config file's name", ("run", "output_dir"):
               "`runs` in the current directory", ("optimizer", "max_evaluations"):
               f"`{DEFAULT_MAX_EVALUATIONS}` (none when max_time_s is given)"}
    lines = ["# The run config: every table and key", "",
             "Generated from the schema, `mcatune.runs.tune_config.TuneConfig` (regenerate "
             "with `python -c \"from mcatune.runs.config_docs import config_reference; "
             "print(config_reference(), end='')\" > docs/config.md`; a test checks this file "
             "is the schema's text). A key left out takes its default; a bad value is one "
             "line naming the file and the key path, e.g. `x.toml: [run] seed: expected an "
             "integer >= 0 (at most 4294967295), got -1`. A run's `config.toml` is its config "
             "resolved: every key explicit, every path absolute. `docs/runs.md` explains the "
             "run and its folder.", "",
             "Every number has a type and a range: an integer key takes no `1e9` or `3.7`; "
             "timeouts are at most a day, solver steps at most 1 s and (checked with the "
             "traces, before the run) at most the trace's sample step; a search bound lies "
             "within +-1e12 and spans more than float resolution. `[execution] n_workers` "
             "beyond the CPUs a process pool (or a local dask cluster) can use is capped to "
             "them, with a warning. Before an optimizer allocates its population, its memory "
             "(population x free parameters x 8 bytes x the optimizer's factor) is estimated; "
             "more than half the machine's available memory is refused in one line.", ""]
    for table, keys in TABLES.items():
        lines += [f"## [{table}]", "", "| key | expected | default |", "|---|---|---|"]
        for name in table_keys(table):
            description = _describe(table, name, keys.get(name))
            if (table, name) in special:
                default = special[(table, name)]
            elif table in TRACE_TABLES and name not in keys:
                default = "-"
            elif name in (defaults.get(table) or {}):
                default = f"`{show(defaults[table][name])}`"
            elif name in keys and TuneConfig.model_fields[keys[name]].default is not None:
                default = f"`{show(TuneConfig.model_fields[keys[name]].default)}`"
            elif table == "screening":
                default = f"`{show(getattr(ScreeningSpec(), name))}`"
            else:
                default = "none"
            lines.append(f"| `{name}` | {description} | {default} |")
        lines.append("")
        if table == "optimizer":
            lines += _options_reference()
    return "\n".join(lines)


def _options_reference() -> list[str]:
    """``[optimizer.options.<name>]`` of every optimizer: its constructor's keywords."""
    lines = []
    for name in (*OPTIMIZERS, *MULTI_OBJECTIVE_OPTIMIZERS):
        lines += [f"### [optimizer.options.{name}]", "", "| key | expected | default |",
                  "|---|---|---|"]
        for option, info in option_model(name).model_fields.items():
            expected_text = info.description or "checked by the optimizer"
            if option == "n_objectives":
                expected_text = "set by [optimizer] objectives (not a config key)"
            lines.append(f"| `{option}` | {expected_text} | `{show(info.default)}` |")
        lines.append("")
    return lines


def _describe(table: str, name: str, field: str | None) -> str:
    """What a key expects, as its field (or its spec's field) describes it."""
    if field is not None:
        return TuneConfig.model_fields[field].description or ""
    if table in TRACE_TABLES:
        texts = {"label": "the trace's name in records and reports (with path)",
                 "weights": "a number > 0 per path (with paths; the mean's weights)",
                 **{k: f"the traces as {v}" for k, v in TRACE_FORMS.items()}}
        return texts.get(name, f"`{name}` of every trace of the table (a "
                               f"[[{table}.files]] entry's own wins)")
    model = field_class(WHOLE_TABLES[table])
    if model is not None and issubclass(model, BaseModel):
        return model.model_fields[name].description or ""
    return SCREENING_DESCRIPTIONS.get(name, "checked by `mcatune.tuning.fidelity.ScreeningSpec`")
