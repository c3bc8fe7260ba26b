"""The missing-cue rule's reference set, found by an evaluator (:mod:`mcatune.evaluation.
missing_cues`): the hand-scaled baseline of the set a run starts from, once per evaluator,
and its episodes once per trace. A mixin of :class:`mcatune.evaluation.evaluate.Evaluator`,
which gives it ``setup``, ``evaluate``, ``evaluate_traces``, ``_replays``,
``_all_parameters`` and ``_simulate``."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from mcatune.errors import McatuneError
from mcatune.evaluation.baseline import (
    HandBaseline,
    hand_scaled_baseline,
    meets_rules,
    scale_names,
)
from mcatune.evaluation.missing_cues import Episodes, channels_episodes
from mcatune.signals.kinematics import felt_motion


class MissingCueReference:
    """What an evaluator needs to judge missing cues against a reference (module
    docstring); its state is set by :meth:`_init_reference`."""

    def _init_reference(self) -> None:
        self._reference_set: dict[str, float] | None = None
        self._baseline_found: tuple[float, int] | None = None
        self._reference_error: McatuneError | None = None
        self._finding_reference = False

    def reference_set(self) -> dict[str, float] | None:
        """The missing-cue rule's reference set (full parameters), found once per
        evaluator: the hand-scaled baseline of ``reference_defaults`` (``reference =
        "baseline"``, the same bisection the verdict's baseline runs; the defaults when
        there is none), or those defaults (``"defaults"``). None when evaluating it failed
        (an FMU error, kept: not tried again): then every missed episode counts, and each
        result says why (``MissingCueUse.note``)."""
        if self._reference_error is not None:
            return None
        if self._reference_set is None:
            setup = self.setup
            chosen = self._start_set()
            if setup.missing_cues.reference == "baseline" and setup.reference_parameters:
                chosen = dict(setup.reference_parameters)
            elif setup.missing_cues.reference == "baseline":
                self._finding_reference = True
                try:
                    found = self._bisect_baseline(chosen)
                except McatuneError as exc:
                    self._reference_error = exc
                    return None
                finally:
                    self._finding_reference = False
                self._baseline_found = (found.scale, found.evaluations) if found else None
                if found is not None:
                    chosen = found.parameters
            self._reference_set = chosen
        return dict(self._reference_set)

    def _start_set(self) -> dict[str, float]:
        setup = self.setup
        return dict(setup.fixed_parameters if setup.reference_defaults is None
                    else setup.reference_defaults)

    def _bisect_baseline(self, defaults: Mapping[str, float]) -> HandBaseline | None:
        return hand_scaled_baseline(
            self.evaluate if len(self._replays) == 1 else self.evaluate_traces,
            dict(defaults), meets_rules)

    def hand_baseline(self, defaults: Mapping[str, float]) -> HandBaseline | None:
        """The hand-scaled baseline of ``defaults`` (:mod:`mcatune.evaluation.baseline`);
        when they are the missing-cue rule's start set, the one its reference found (the
        same bisection, not run twice: its set evaluated once more, with the rule's
        reference, as any other)."""
        if (self.setup.missing_cues.reference != "baseline"
                or self.setup.reference_parameters is not None
                or dict(defaults) != self._start_set()):
            return self._bisect_baseline(defaults)
        params = self.reference_set()
        if params is None:  # its bisection failed: the verdict's fails the same way
            return self._bisect_baseline(defaults)
        if self._baseline_found is None:
            return None
        scale, count = self._baseline_found
        result = (self.evaluate if len(self._replays) == 1 else self.evaluate_traces)(params)
        return HandBaseline(scale, params, result, scale_names(list(defaults)), count)

    def _missing_reference(self, replay: Any, thresholds: Any
                           ) -> dict[str, Episodes] | None:
        """The reference set's episodes on ``replay`` (``[missing_cues] reference``; None:
        no reference, or while the reference is being found), simulated once per trace
        and thresholds."""
        spec = self.setup.missing_cues
        if spec.reference == "none" or spec.mode == "off" or self._finding_reference:
            return None
        key = tuple(sorted((thresholds or {}).items()))
        cached = replay.missing_reference.get(key)
        if cached is None:
            reference = self.reference_set()
            if reference is None:
                return None
            try:
                _, rec = self._simulate(self._all_parameters(reference), replay)
            except McatuneError as exc:
                self._reference_error = exc
                return None
            felt = felt_motion(replay.time, rec.pose, self.setup.head_offset_m)
            cached = replay.missing_reference[key] = channels_episodes(
                replay.time, replay.inputs, felt, thresholds)
        return cached

    def missing_reference_note(self) -> str:
        """Why this evaluator judges missing cues without the reference it was given ("":
        it does not)."""
        if self._reference_error is None:
            return ""
        return (f"the missing-cue rule's reference (the {self.setup.missing_cues.reference} "
                f"of the start set) failed ({self._reference_error}): every missed episode "
                "counts")

