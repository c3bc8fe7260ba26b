"""Missing cues (mcatune.evaluation.missing_cues): the definition on signals whose answer is
known by construction, the rule in the fitness through real evaluations of the built FMUs
(each figure recomputed here from the simulated signals, in plain Python), and the
verdict's line judging what the objective judges."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from mcatune.builder import ensure_fmu
from mcatune.conventions import MOTION, G
from mcatune.evaluation.baseline import hand_scaled_baseline, meets_rules
from mcatune.evaluation.evaluate import EvaluationSetup, Evaluator
from mcatune.evaluation.missing_cues import (
    MISSING_CUE_FELT_S,
    MISSING_CUE_MIN_S,
    MissingCue,
    MissingCueSpec,
    MissingCueUse,
    channel_episodes,
    episodes_of,
    judge,
    missing_cue,
)
from mcatune.evaluation.workspace import WORKSPACE_CONSTRAINT_OFFSET
from mcatune.perception import PERCEPTION_THRESHOLDS
from mcatune.runs.tune_config import TuneConfig
from mcatune.runs.verdict_cues import missing_cue_check
from mcatune.runs.verdict_lines import AMBER, GREEN, RED
from mcatune.signals.traces import save_trace, trace_from_arrays

DEG = math.pi / 180.0
DT = 0.01
T = np.round(np.arange(0.0, 10.0 + 1e-9, DT), 10)
TH_W = PERCEPTION_THRESHOLDS["w_z"]


def window(a: float, b: float) -> np.ndarray:
    return (T >= a - 1e-9) & (T < b - 1e-9)


# ------------------------------------------------------------------ the definition


def test_a_motion_never_felt_is_missed_whole_and_weighed_by_its_size():
    # the vehicle yaws at 10 deg/s for 3 s; the seat does not move
    v = np.where(window(2, 5), 10 * DEG, 0.0)
    c = missing_cue(T, v, np.zeros(T.size), "w_z", TH_W)
    assert c.missed_s == pytest.approx(3.0) and c.deficit_s == pytest.approx(3.0)
    assert c.n_episodes == 1 and c.start_s == pytest.approx(2.0)
    assert c.vehicle_peak == pytest.approx(10 * DEG) and c.felt_peak == 0.0
    # excess: 3 s at 10/3 thresholds, (10/3 - 1) x 3 threshold-seconds
    assert c.excess_s == pytest.approx((10 * DEG / TH_W - 1) * 3.0)
    assert c.violation(0.5) == pytest.approx(2.5 * (1 + (10 * DEG / TH_W - 1)))
    assert c.violation(3.0) == 0.0


def test_an_onset_felt_above_the_threshold_is_a_cue_and_below_it_a_miss_with_its_deficit():
    v = np.where(window(2, 5), 10 * DEG, 0.0)
    onset = np.where(window(2.0, 2.3), 1.2 * TH_W, 0.0)  # a washed-out onset cue
    assert missing_cue(T, v, onset, "w_z", TH_W).missed_s == 0.0
    half = np.where(window(2, 5), 0.5 * TH_W, 0.0)
    c = missing_cue(T, v, half, "w_z", TH_W)
    assert c.missed_s == pytest.approx(3.0) and c.deficit_s == pytest.approx(1.5)
    # the violation falls to 0 as the felt peak rises to the threshold, the time unchanged
    x = 10 * DEG / TH_W - 1  # the mean excess per second
    assert c.violation(0.5) == pytest.approx(2.5 * (1 + x) * 0.5)
    near = missing_cue(T, v, 0.99 * np.where(window(2, 5), TH_W, 0.0), "w_z", TH_W)
    assert near.missed_s == pytest.approx(3.0)
    assert near.violation(0.5) == pytest.approx(2.5 * (1 + x) * 0.01)
    # a blip above the threshold shorter than MISSING_CUE_FELT_S is not a cue: its level
    # is what it holds for that long
    blip = np.where(window(2.0, 2.0 + MISSING_CUE_FELT_S - 2 * DT), 3 * TH_W, 0.0)
    blip[window(2.0, 4.0) & (blip == 0)] = 0.5 * TH_W
    c = missing_cue(T, v, blip, "w_z", TH_W)
    assert c.missed_s == pytest.approx(3.0) and c.felt_peak == pytest.approx(0.5 * TH_W)
    held_long = np.where(window(2.0, 2.0 + MISSING_CUE_FELT_S), 3 * TH_W, 0.0)
    assert missing_cue(T, v, held_long, "w_z", TH_W).missed_s == 0.0
    # felt the other way: not a cue of this motion
    against = np.where(window(2, 5), -2 * TH_W, 0.0)
    assert missing_cue(T, v, against, "w_z", TH_W).missed_s == pytest.approx(3.0)


def test_short_excursions_and_quiet_vehicles_miss_nothing_and_heave_is_read_from_1_g():
    short = np.where(window(2, 2 + MISSING_CUE_MIN_S - DT), 10 * DEG, 0.0)
    assert missing_cue(T, short, np.zeros(T.size), "w_z", TH_W).n_episodes == 0
    assert missing_cue(T, np.full(T.size, 0.9 * TH_W), np.zeros(T.size), "w_z",
                       TH_W).missed_s == 0.0
    th = PERCEPTION_THRESHOLDS["f_z"]
    vz = G + np.where(window(1, 3), 1.0, 0.0)
    c = missing_cue(T, vz, np.full(T.size, G), "f_z", th)
    assert c.missed_s == pytest.approx(2.0) and c.vehicle_peak == pytest.approx(1.0)
    # two episodes, one each way, and a NaN felt counts as not felt
    v = np.where(window(1, 2), 5 * DEG, 0.0) - np.where(window(4, 6), 5 * DEG, 0.0)
    felt = np.full(T.size, np.nan)
    c = missing_cue(T, v, felt, "w_z", TH_W)
    assert c.n_episodes == 2 and c.missed_s == pytest.approx(3.0)
    assert c.longest_s == pytest.approx(2.0) and c.start_s == pytest.approx(4.0)


def _cue(dof: str, missed: float, th: float = TH_W, trace_s: float = 10.0,
         peak: float = 0.0) -> MissingCue:
    """``missed`` seconds of one episode felt not at all, the vehicle at the threshold."""
    return MissingCue(dof, th, trace_s, missed, missed, 1 if missed else 0, 0.0, missed,
                      0.0, peak, 0.0)


def test_only_episodes_the_reference_feels_count_episode_by_episode():
    # two turns: the reference feels A (2-4 s) and misses B (6-8 s); the set does the
    # opposite. Judged per episode, A is lost (2 s) and B shared; judged by missed seconds
    # per channel (2 s each) the swap would pass unseen.
    v = np.where(window(2, 4), 10 * DEG, 0.0) + np.where(window(6, 8), 10 * DEG, 0.0)
    on_a = np.where(window(2, 4), 2 * TH_W, 0.0)
    on_b = np.where(window(6, 8), 2 * TH_W, 0.0)
    reference = channel_episodes(T, v, on_a, "w_z", TH_W)
    tuned = channel_episodes(T, v, on_b, "w_z", TH_W)
    assert list(reference.felt) == [True, False] and list(tuned.felt) == [False, True]
    c = judge(tuned, reference)
    assert c.missed_s == pytest.approx(2.0) and c.start_s == pytest.approx(2.0)
    assert c.shared_s == 0.0
    both = judge(channel_episodes(T, v, np.zeros(T.size), "w_z", TH_W), reference)
    assert both.missed_s == pytest.approx(2.0) and both.shared_s == pytest.approx(2.0)
    assert judge(tuned).missed_s == pytest.approx(2.0)  # no reference: every miss counts
    use = MissingCueUse(({"w_z": c},), 0.5, reference=True)
    assert use.violation == pytest.approx(c.violation(0.5))
    assert use.violation > 0 and not use.feasible
    assert MissingCueUse(({"w_z": c},), 2.0, reference=True).feasible


@pytest.mark.parametrize("table, message", [
    ({"mode": "always"}, "mode"), ({"allowed_s": -1.0}, "allowed_s"),
    ({"reference": "best"}, "reference"), ({"weight": "x"}, "weight")])
def test_bad_missing_cue_tables_are_refused(table, message):
    from mcatune.errors import ConfigError

    with pytest.raises(ConfigError, match=message):
        TuneConfig.from_tables({"trace": {"path": "x.csv"}, "missing_cues": table})


# ------------------------------------------------------------------ the verdict's line


def test_the_verdict_flags_a_lost_cue_and_names_one_the_defaults_miss_too():
    names = ("w_y", "w_x", "w_z", "f_x", "f_y", "f_z")

    def channels(**missed: float) -> dict[str, MissingCue]:
        return {d: _cue(d, missed.get(d, 0.0), PERCEPTION_THRESHOLDS[d], 120.0,
                        3 * PERCEPTION_THRESHOLDS[d]) for d in names}

    lost = missing_cue_check([("", channels(w_z=1.9))])
    assert lost.level == AMBER and "yaw (w_z) 1.9 s missed" in lost.text
    assert lost.figures["w_z_missed_s"] == pytest.approx(1.9)
    both = {**channels(), "f_z": dataclasses.replace(channels()["f_z"], shared_s=64.3)}
    shared = missing_cue_check([("", both)])
    assert shared.level == GREEN and "heave (f_z) 64.3 s" in shared.text
    assert missing_cue_check([("", channels(w_z=0.5))]).level == GREEN
    red = missing_cue_check([("", channels(w_z=40.0))])
    assert red.level == RED


# ------------------------------------------------------------------ through the FMUs


@pytest.fixture(scope="module")
def fmus() -> dict[str, Path]:
    return {"washout": ensure_fmu("MCATune.ClassicalWashout"),
            "hexapod": ensure_fmu("MCAPlatforms.Hexapod6DOF")}


def _turn(tmp_path: Path) -> Path:
    """12 s: a 3 s right-angle turn at up to 29 deg/s, smooth onset and end, nothing else."""
    t = np.arange(1201) * DT
    rise = np.clip((t - 2.0) / 0.5, 0, 1) * np.clip((5.5 - t) / 0.5, 0, 1)
    motion = np.zeros((t.size, 6))
    motion[:, 2] = G
    motion[:, MOTION.index("w_z")] = 29 * DEG * rise
    path = tmp_path / "turn.csv"
    save_trace(trace_from_arrays(t, motion, "turn"), path)
    return path


def _missed_by_hand(time_s, vehicle, felt, th: float, deficit: bool = False) -> float:
    """The missed time (or the deficit) of one channel written out sample by sample
    (module docstring of mcatune.evaluation.missing_cues)."""
    dt = float(time_s[1] - time_s[0])
    total, i, n = 0.0, 0, len(vehicle)
    while i < n:
        side = 1.0 if vehicle[i] > th else -1.0 if vehicle[i] < -th else 0.0
        if side == 0.0:
            i += 1
            continue
        j = i
        while j < n and side * vehicle[j] > th:
            j += 1
        if (j - i) * dt >= MISSING_CUE_MIN_S - 1e-9:
            # the highest level held for MISSING_CUE_FELT_S by a window starting inside
            w = round(MISSING_CUE_FELT_S / dt)
            held = [min(side * f for f in felt[k:k + w]) if k + w <= n else -math.inf
                    for k in range(i, j)]
            p = max(0.0, max(held)) / th
            if p < 1.0:
                total += (j - i) * dt * ((1.0 - p) if deficit else 1.0)
        i = j
    return total


def test_a_washout_that_turns_yaw_down_loses_the_turn_and_the_fitness_sees_it(fmus, tmp_path):
    """The defaults cue the turn; yaw scaled to 0.1 and washed out fast do not, without any
    gain at 0. The missed time agrees with the one written out here; the set is infeasible
    against the defaults (the reference), the defaults themselves are not; ``reference =
    "none"`` and ``mode = "off"`` judge as documented."""
    path = _turn(tmp_path)
    setup = EvaluationSetup(fmus["washout"], fmus["hexapod"], path)
    low_yaw = {"ra_scale_z": 0.1, "rhpf_wn_z": 5.0}
    j = MOTION.index("w_z")
    with Evaluator(setup) as ev:
        defaults = ev.evaluate({})
        lost = ev.evaluate(low_yaw)
    assert defaults.missing_cue_use.cues[0]["w_z"].missed_s == 0.0
    assert defaults.missing_cue_use.violation == 0.0
    c = lost.missing_cue_use.cues[0]["w_z"]
    assert c.missed_s == pytest.approx(
        _missed_by_hand(lost.time_s, lost.vehicle[:, j], lost.felt[:, j], TH_W), abs=1e-9)
    assert c.deficit_s == pytest.approx(_missed_by_hand(
        lost.time_s, lost.vehicle[:, j], lost.felt[:, j], TH_W, deficit=True), abs=1e-9)
    assert c.missed_s > 1.0 and c.felt_peak < TH_W
    assert lost.missing_cue_use.violation == pytest.approx(c.violation(0.5))
    assert lost.fitness == pytest.approx(WORKSPACE_CONSTRAINT_OFFSET + lost.constraint_violation)
    assert lost.record()["missing_cue.w_z_s"] == pytest.approx(c.missed_s)
    others = lost.constraint_violation - lost.missing_cue_use.violation  # workspace, false
    assert others == 0.0  # yaw turned down: no false yaw, no end stop
    for spec in (MissingCueSpec(mode="off"), MissingCueSpec(mode="penalty", weight=0.01),
                 MissingCueSpec(reference="none")):
        with Evaluator(dataclasses.replace(setup, missing_cues=spec)) as ev:
            r = ev.evaluate(low_yaw)
        if spec.mode == "off":
            assert r.constraint_violation == 0.0 and r.fitness == pytest.approx(lost.fidelity)
        elif spec.mode == "penalty":
            assert r.constraint_violation == 0.0
            assert r.fitness == pytest.approx(lost.fidelity + 0.01 * c.violation(0.5))
        else:  # every missed episode: the same, the defaults feeling the turn
            assert r.constraint_violation == pytest.approx(lost.constraint_violation)
            assert not r.missing_cue_use.reference


def _turn_and_brake(tmp_path: Path) -> Path:
    """The turn of :func:`_turn`, and from 8 s a 1 s braking at 1 m/s^2 that the defaults'
    surge channel renders (held at 1.2 thresholds) and the baseline's does not (0.4)."""
    path = _turn(tmp_path)
    from mcatune.signals.traces import load_trace

    trace = load_trace(path)
    t, motion = np.asarray(trace.time_s), np.array(trace.motion)
    rise = np.clip((t - 8.0) / 0.15, 0, 1) * np.clip((9.0 - t) / 0.15, 0, 1)
    motion[:, MOTION.index("f_y")] = -1.0 * rise
    out = tmp_path / "turn_brake.csv"
    save_trace(trace_from_arrays(t, motion, "turn_brake"), out)
    return out


def test_the_reference_is_the_hand_scaled_baseline_of_the_start_set(fmus, tmp_path):
    """``reference = "baseline"`` (the default): the evaluator's reference set is the
    baseline an independent bisection finds (an evaluator with the rule off); an episode
    the baseline misses does not count against a set (the braking, shared), where the
    defaults as reference would count it; the verdict's baseline is that bisection's."""
    path = _turn_and_brake(tmp_path)
    start = (("ra_scale_z", 0.5), ("rhpf_wn_z", 0.5), ("ta_scale_x", 0.5), ("ta_scale_y", 0.5),
             ("tc_tilt_scale_y", 1.0))
    setup = EvaluationSetup(fmus["washout"], fmus["hexapod"], path, reference_defaults=start)
    with Evaluator(dataclasses.replace(setup, missing_cues=MissingCueSpec(mode="off"))) as ev:
        independent = hand_scaled_baseline(ev.evaluate, dict(start), meets_rules)
        assert independent is not None and independent.scale < 1.0  # the defaults' false yaw
        base_run = ev.evaluate(independent.parameters)
        defaults_run = ev.evaluate(dict(start))
    brake_ref = episodes_of(base_run)["f_y"]
    assert list(episodes_of(defaults_run)["f_y"].felt) == [True]
    assert list(brake_ref.felt) == [False]  # the baseline does not render the braking
    quiet = {**independent.parameters, "ta_scale_y": 0.0, "tc_tilt_scale_y": 0.0}
    with Evaluator(setup) as ev:
        r = ev.evaluate(quiet)
        assert ev.reference_set() == independent.parameters
        # the verdict's baseline (the final re-runs) is that one, not bisected again
        again = ev.hand_baseline(dict(start))
        assert (again.scale, again.parameters, again.evaluations) == \
            (independent.scale, independent.parameters, independent.evaluations)
        assert again.result.fidelity == base_run.fidelity
    surge = r.missing_cue_use.cues[0]["f_y"]
    assert surge.missed_s == 0.0 and surge.shared_s == pytest.approx(
        (brake_ref.spans[0, 1] - brake_ref.spans[0, 0]) * brake_ref.dt_s)
    with Evaluator(dataclasses.replace(
            setup, missing_cues=MissingCueSpec(reference="defaults"))) as ev:
        strict = ev.evaluate(quiet).missing_cue_use.cues[0]["f_y"]
    assert strict.missed_s == pytest.approx(surge.shared_s) and strict.shared_s == 0.0


def test_a_reference_that_errs_leaves_the_candidates_judged_without_it(fmus, tmp_path):
    """A vendor platform that errs (fmi2Error) while the commanded surge exceeds 2 cm:
    the start set (ta_scale_y 0.5: 3.9 cm on this trace) and so the reference fail, a set
    with little surge (0.4 cm) does not. The set is evaluated, judged against every missed
    episode, and says why; the reference is not tried again for the next set."""
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    from faulty_fmu import build_faulty_fmu

    from mcatune.errors import FmuError

    platform = build_faulty_fmu(tmp_path / "err.fmu", kind="error", input_name="cmd_y",
                                input_above=0.02, source=Path(fmus["hexapod"]))
    path = _turn_and_brake(tmp_path)
    start = (("ta_scale_y", 0.5), ("ra_scale_z", 0.5))
    setup = EvaluationSetup(fmus["washout"], platform, path, reference_defaults=start)
    with Evaluator(setup) as ev:
        with pytest.raises(FmuError):
            ev.evaluate({"ta_scale_y": 0.5})  # the start set itself errs
        r = ev.evaluate({"ta_scale_y": 0.05})
        assert ev.reference_set() is None
        again = ev.evaluate({"ta_scale_y": 0.04})
    use = r.missing_cue_use
    assert not use.reference and "failed" in use.note and "every missed episode" in use.note
    assert again.missing_cue_use.note == use.note
    strict = MissingCueSpec(reference="none")
    with Evaluator(dataclasses.replace(setup, missing_cues=strict)) as ev:
        plain = ev.evaluate({"ta_scale_y": 0.05})
    assert plain.missing_cue_use.violation == use.violation and plain.missing_cue_use.note == ""


@pytest.mark.slow
def test_simulate_of_a_multi_trace_run_judges_with_the_runs_reference(fmus, tmp_path):
    """A run over the turn and the GT lap finds one baseline for both (the lap's small
    scale); ``mt.simulate(run=...)`` replays each trace on its own, and must judge missing
    cues against that run's baseline, not one found on the turn alone (which feels the
    turn where the run's does not): its combined fitness is the run's evaluator's."""
    import mcatune as mt
    from mcatune.runs.run import tune
    from mcatune.runs.tune import prepare

    lap = Path(__file__).resolve().parents[1] / "traces" / "lap_gt_car.csv"
    data = {
        "run": {"name": "two", "output_dir": str(tmp_path / "runs"), "seed": 2},
        "trace": {"files": [{"path": str(_turn(tmp_path)), "label": "turn"},
                            {"path": str(lap), "label": "lap"}]},
        "washout": {"fmu": str(fmus["washout"])},
        "platform": {"fmu": str(fmus["hexapod"])},
        "search": {"free": ["ra_scale_z", "rhpf_wn_z"]},
        "optimizer": {"names": ["montecarlo"], "max_evaluations": 2},
        "execution": {"kind": "serial"},
    }
    cfg = TuneConfig.from_tables(data, base_dir=tmp_path)
    run = tune(cfg, progress=False)
    assert run.summary.baseline is not None
    quiet = {"ra_scale_z": 0.1, "rhpf_wn_z": 5.0}  # loses the turn
    sim = mt.simulate(run=run.directory, values=quiet)
    setup, _ = prepare(run.config)
    with Evaluator(setup) as ev:
        expected = ev.evaluate_traces(sim.parameters)
    assert sim.combined.fitness == pytest.approx(expected.fitness, rel=1e-12)
