"""The hand-scaled baseline: what an engineer gets by hand in ten minutes.

Take the washout's defaults and multiply every scale factor (a parameter whose name holds
``scale``: ``ta_scale_*``, ``ra_scale_*``, ``tc_tilt_scale_*`` of the classical washout)
by one factor ``k`` in [0, 1], the largest for which the set meets the workspace rule
(no time at a limit, no violation of the run's stroke and velocity fractions, on every
trace), gives no false cue the verdict flags (none longer than
:data:`~mcatune.evaluation.cues.FALSE_CUE_ALLOWED_S` on any axis of any trace, whatever the
run's ``[false_cues]`` mode) and, where the run declares one, meets the envelope
certificate. An engineer scaling by hand stops where the seat stops feeling wrong, not only
where the actuators stop hitting their ends. ``k`` is found by
bisection, assuming that less scale never uses more workspace (true of the classical
washout's linear channels; a set at ``k`` is always re-checked, so the baseline is
feasible whatever the washout does). The verdict measures the tuned set's gain against
this baseline, not against defaults that may sit on an end stop (``docs/report.md``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from mcatune.evaluation.cues import FALSE_CUE_ALLOWED_S

SCALE_MARK = "scale"
"""A washout parameter whose name holds this is a scale factor of the baseline."""

BISECTION_STEPS = 8
"""Halvings of [0, 1]: k to 1/256, finer than a person turns a gain by hand."""


def scale_names(names: Sequence[str]) -> tuple[str, ...]:
    """The scale factors among a washout's parameter names."""
    return tuple(n for n in names if SCALE_MARK in n.lower())


@dataclass(frozen=True)
class HandBaseline:
    """The defaults with every scale factor times ``scale``, and its evaluation."""

    scale: float
    parameters: dict[str, float]
    result: Any  # EvaluationResult or MultiTraceResult
    scaled: tuple[str, ...]
    evaluations: int

    @property
    def fidelity(self) -> float:
        return float(self.result.fidelity)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON values for ``summary.json``."""
        return {"scale": self.scale, "fidelity": self.fidelity, "scaled": list(self.scaled),
                "evaluations": self.evaluations,
                "parameters": {k: self.parameters[k] for k in self.scaled}}


def scaled(defaults: Mapping[str, float], names: Sequence[str], k: float) -> dict[str, float]:
    """``defaults`` with each of ``names`` multiplied by ``k``."""
    out = dict(defaults)
    for n in names:
        out[n] = float(defaults[n]) * k
    return out


def hand_scaled_baseline(evaluate: Callable[[dict[str, float]], Any],
                         defaults: Mapping[str, float],
                         feasible: Callable[[Any], bool],
                         steps: int = BISECTION_STEPS) -> HandBaseline | None:
    """The largest ``k`` (module docstring) by bisection; ``evaluate`` maps a full
    parameter set to its result, ``feasible`` says whether a result meets the rules. None
    when the washout has no scale factor, or when even ``k = 0`` is not feasible (the
    platform cannot hold still: no baseline to compare with)."""
    names = scale_names(list(defaults))
    if not names:
        return None
    count = 0

    def at(k: float) -> Any:
        nonlocal count
        count += 1
        return evaluate(scaled(defaults, names, k))

    top = at(1.0)
    if feasible(top):
        return HandBaseline(1.0, scaled(defaults, names, 1.0), top, names, count)
    lo, hi, best = 0.0, 1.0, at(0.0)
    if not feasible(best):
        return None
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        r = at(mid)
        if feasible(r):
            lo, best = mid, r
        else:
            hi = mid
    return HandBaseline(lo, scaled(defaults, names, lo), best, names, count)


def meets_rules(result: Any) -> bool:
    """No time at a limit and no workspace violation (the run's fractions), whatever the
    run's ``[workspace] mode``; no false cue longer than the verdict's green limit on any
    axis of any trace, whatever the run's ``[false_cues]`` mode and allowance; and, where
    the run declares an envelope, a certificate within it."""
    use = result.workspace_use
    envelope = getattr(result, "envelope", None)
    return (float(use.limit_time_s) == 0.0 and float(use.violation) == 0.0
            and cues_within_verdict(getattr(result, "false_cue_use", None))
            and (envelope is None or bool(envelope.feasible)))


def cues_within_verdict(cue_use: Any) -> bool:
    """Whether every false cue of ``cue_use`` (a ``FalseCueUse``; None: not measured) lasts
    at most :data:`FALSE_CUE_ALLOWED_S`, the verdict's green limit."""
    if cue_use is None:
        return True
    return all(c.duration_s <= FALSE_CUE_ALLOWED_S for trace in cue_use.cues
               for c in trace.values())
