"""Benchmark: what one evaluation of the 90 s GT-car lap costs with the classical washout
(``MCATune.ClassicalWashout``) and with the coordinated adaptive washout
(``MCATune.AdaptiveWashout``, docs/adaptive-washout.md), both on the 6-DoF hexapod.

Measured as a user runs it (CLI-like: nothing exported, no environment variable set): the
project's FMUs as ``mcatune`` builds them (``fmus/``), the default sub-steps, one
:class:`~mcatune.evaluation.evaluate.Evaluator` per washout. CPU time of the evaluating thread,
medians
over ``--repeats`` (default 20) evaluations, the two evaluators taking turns, then each
``--repeats`` times in a row (as a tuning worker runs them). Timed parameter sets: the
washouts' defaults, and the tuned set of ``_setups.py`` (the classical's feasible demo set)
with the adaptive washout's corresponding genes (``tw_wn_*`` for ``thpf_wn_*``) at the same
values and its adaptation at its defaults. Also the sizes of the two FMUs' equations
(states, parameters, outputs, generated C code).

Run: .venv/bin/python benchmarks/washouts.py [--repeats N]
Figures are printed and written to benchmarks/results/washouts.json.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _setups import RESULTS, TUNED, interleaved, machine, scratch, trace_90s  # noqa: E402

from mcatune.builder import ensure_fmu  # noqa: E402
from mcatune.evaluation.evaluate import EvaluationSetup, Evaluator  # noqa: E402
from mcatune.models import DEFAULT_PLATFORM  # noqa: E402

WASHOUTS = {"classical": "MCATune.ClassicalWashout", "adaptive": "MCATune.AdaptiveWashout"}
TUNED_ADAPTIVE = {k.replace("thpf_wn_", "tw_wn_"): v for k, v in TUNED.items()}
"""The demo's tuned set in the adaptive washout's names (same TA, restoring frequencies and
tilt; its adaptation at the defaults)."""


def _equation_size(fmu: Path) -> dict[str, int]:
    """Sizes of the FMU's equations from its generated sources (``sources/model_config.h``:
    states N_X, free and derived parameters N_P and N_PD, outputs N_Y) and the size of the
    generated C code."""
    import re
    import zipfile

    with zipfile.ZipFile(fmu) as z:
        config = z.read("sources/model_config.h").decode()
        out = {f"n_{name.lower()}": int(value) for name, value in
               re.findall(r"#define N_(X|P|PD|Y|U|W)\s+(\d+)", config)}
        out["model_funcs_c_bytes"] = z.getinfo("sources/model_funcs.c").file_size
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args()
    folder = scratch()
    trace = trace_90s(folder)
    platform = ensure_fmu(DEFAULT_PLATFORM)
    fmus = {k: ensure_fmu(m) for k, m in WASHOUTS.items()}
    path = folder / "lap_90s.csv"
    evs = {k: Evaluator(EvaluationSetup(f, platform, path)) for k, f in fmus.items()}
    figures: dict[str, object] = {
        "trace": trace.name, "duration_s": trace.duration_s, "samples": trace.n_samples,
        "platform": DEFAULT_PLATFORM, "washouts": WASHOUTS, "repeats": args.repeats,
        "machine_before": machine(),
        "fmu": {k: _equation_size(f) for k, f in fmus.items()},
        "solver_step_s": {k: ev.setup.washout_solver_step_s for k, ev in evs.items()},
    }
    try:
        sets = {"tuned": {"classical": TUNED, "adaptive": TUNED_ADAPTIVE},
                "defaults": {"classical": {}, "adaptive": {}}}
        speed: dict[str, object] = {}
        for name, params in sets.items():
            # interleaved() takes one parameter set for all: run it per washout pair member
            # through a thin wrapper that maps the set to each washout's names.
            wrapped = {k: _WithParams(ev, params[k]) for k, ev in evs.items()}
            speed[name] = interleaved(wrapped, {}, args.repeats)
            speed[name]["consecutive_cpu_ratio_adaptive_over_classical"] = (
                speed[name]["adaptive"]["consecutive_cpu_median_ms"]
                / speed[name]["classical"]["consecutive_cpu_median_ms"])
            results = {k: ev.evaluate(params[k]) for k, ev in evs.items()}
            speed[name]["fidelity"] = {k: r.fidelity for k, r in results.items()}
            speed[name]["feasible"] = {k: bool(r.workspace_use.feasible)
                                       for k, r in results.items()}
        figures["speed"] = speed
    finally:
        for ev in evs.values():
            ev.close()
    figures["machine_after"] = machine()
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "washouts.json").write_text(json.dumps(figures, indent=2) + "\n")
    for name in ("tuned", "defaults"):
        s = speed[name]
        print(f"{name}: classical {s['classical']['consecutive_cpu_median_ms']:.2f} ms, "
              f"adaptive {s['adaptive']['consecutive_cpu_median_ms']:.2f} ms CPU per "
              f"evaluation in a row (ratio {s['consecutive_cpu_ratio_adaptive_over_classical']:.2f}"
              f"); taking turns {s['classical']['cpu_median_ms']:.2f} / "
              f"{s['adaptive']['cpu_median_ms']:.2f} ms", flush=True)
    print(json.dumps(figures, indent=2))


class _WithParams:
    """An evaluator with its parameter set bound (``interleaved`` passes one set to all)."""

    def __init__(self, ev: Evaluator, params: dict[str, float]) -> None:
        self.ev, self.params = ev, params

    def evaluate(self, extra: dict[str, float]):
        return self.ev.evaluate({**self.params, **extra})


if __name__ == "__main__":
    main()
