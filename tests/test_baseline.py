"""The hand-scaled baseline (mcatune.evaluation.baseline): the largest common factor on the
washout's scale factors whose set an engineer could fly, on the real FMUs.

On the bundled GT lap the defaults sit on the end stops, and the largest factor that only
keeps the actuators off them (the rule before the false-cue check) still gives seconds of
false force cues from the tilt return. The baseline must be found below that factor, with
every false cue within the verdict's green limit, and be the largest such factor to the
bisection's resolution."""

from __future__ import annotations

from pathlib import Path

import pytest

from mcatune.builder import ensure_fmu
from mcatune.evaluation.baseline import (
    BISECTION_STEPS,
    cues_within_verdict,
    hand_scaled_baseline,
    meets_rules,
    scale_names,
    scaled,
)
from mcatune.evaluation.cues import FALSE_CUE_ALLOWED_S
from mcatune.evaluation.evaluate import EvaluationSetup, Evaluator
from mcatune.frequency.linear import washout_defaults

ROOT = Path(__file__).resolve().parents[1]
RESOLUTION = 0.5 ** BISECTION_STEPS


def _workspace_only(result) -> bool:
    use = result.workspace_use
    return float(use.limit_time_s) == 0.0 and float(use.violation) == 0.0


def _worst_cue_s(result) -> float:
    return max(c.duration_s for trace in result.false_cue_use.cues for c in trace.values())


@pytest.fixture(scope="module")
def lap():
    washout = ensure_fmu("MCATune.ClassicalWashout")
    setup = EvaluationSetup(washout, ensure_fmu("MCAPlatforms.Hexapod6DOF"),
                            ROOT / "traces" / "lap_gt_car.csv")
    with Evaluator(setup) as ev:
        yield ev, dict(washout_defaults(washout))


@pytest.mark.slow
def test_lap_baseline_has_no_flagged_false_cue_and_is_the_largest_such_factor(lap):
    ev, defaults = lap
    names = scale_names(list(defaults))
    assert not meets_rules(ev.evaluate(defaults))  # the defaults park on the end stops

    old = hand_scaled_baseline(ev.evaluate, defaults, _workspace_only)
    new = hand_scaled_baseline(ev.evaluate, defaults, meets_rules)
    assert old is not None and new is not None
    # the workspace-only factor gives false cues longer than the verdict tolerates ...
    assert _worst_cue_s(old.result) > FALSE_CUE_ALLOWED_S
    # ... so the baseline lies below it, off the stops and without a flagged false cue
    assert new.scale < old.scale
    assert _workspace_only(new.result)
    assert _worst_cue_s(new.result) <= FALSE_CUE_ALLOWED_S
    # and a factor one bisection step larger breaks a rule: it is the largest to 1/256
    above = ev.evaluate(scaled(defaults, names, new.scale + RESOLUTION))
    assert not meets_rules(above)
    assert new.result.fidelity >= old.result.fidelity - 1e-12  # less scale, less cueing


def test_cues_within_verdict_counts_every_axis_of_every_trace():
    class Cue:
        def __init__(self, s):
            self.duration_s = s

    class Use:
        def __init__(self, *traces):
            self.cues = traces

    ok = {"f_x": Cue(FALSE_CUE_ALLOWED_S), "w_x": Cue(0.0)}
    bad = {"f_x": Cue(0.0), "w_y": Cue(FALSE_CUE_ALLOWED_S + 0.01)}
    assert cues_within_verdict(None)
    assert cues_within_verdict(Use(ok))
    assert not cues_within_verdict(Use(ok, bad))
