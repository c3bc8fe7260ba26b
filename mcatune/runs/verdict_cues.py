"""The verdict's ``missing_cues`` line: a motion of the vehicle the tuned set no longer lets
the occupant feel (:mod:`mcatune.evaluation.missing_cues`, the rule the objective's
``[missing_cues]`` applies).

Per channel and trace, the episodes the tuned set misses and the reference feels (the
reference the objective uses, ``[missing_cues] reference``: the hand-scaled baseline on the
tuning traces and the defaults on validation traces by default) are its lost time, judged
against :data:`~mcatune.evaluation.missing_cues.MISSING_CUE_ALLOWED_S` (0.5 s) whatever the
run's allowance: green within it; red when the lost episodes last more than
:data:`MISSING_CUE_RED_SHARE` of the trace with the vehicle beyond
:data:`MISSING_CUE_RED_PEAK` thresholds (a quarter of the ride's clear motion not felt);
amber between. Motions the reference misses as well are named in the text (the washout or
its reach, not the tuning), not flagged.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from mcatune.evaluation.cues import FORCE_CUES, ROTATION_CUES
from mcatune.evaluation.missing_cues import (
    MISSING_CUE_ALLOWED_S,
    MISSING_CUE_FELT_S,
    MISSING_CUE_MIN_S,
    MissingCue,
    missing_cues_of,
)
from mcatune.runs.verdict_lines import _RANK, AMBER, GREEN, RED, Check, _motion, _pct, _s

MISSING_CUE_RED_SHARE = 0.25
"""A missing cue is red when its missed episodes last more than this share of the trace ..."""

MISSING_CUE_RED_PEAK = 2.0
"""... with the vehicle beyond this many thresholds (the false cues' red figures)."""

CHANNEL_NAMES: dict[str, str] = {**{dof: name for dof, (name, _) in ROTATION_CUES.items()},
                                 **FORCE_CUES}

MissingRow = tuple[str, Mapping[str, MissingCue]]
"""One trace's missing cues: (its name, "" for a run's only trace; the tuned set's, judged
against the trace's reference), per channel."""


def missing_level(tuned: MissingCue) -> str:
    """The level of one channel of one trace (module docstring)."""
    if tuned.missed_s <= MISSING_CUE_ALLOWED_S:
        return GREEN
    if (tuned.share > MISSING_CUE_RED_SHARE
            and tuned.vehicle_peak > MISSING_CUE_RED_PEAK * tuned.threshold):
        return RED
    return AMBER


def _episode_text(c: MissingCue) -> str:
    """The missed time and the longest missed episode's figures."""
    text = f"{_s(c.missed_s)} missed"
    if c.n_episodes:
        text += (f" ({c.n_episodes} episode{'s' if c.n_episodes > 1 else ''}, "
                 f"{_pct(c.share)} of the trace; the longest {_s(c.longest_s)} "
                 f"from {c.start_s:.1f} s, the vehicle at up to {_motion(c.dof, c.vehicle_peak)}, "
                 f"felt at most {_motion(c.dof, c.felt_peak)} for {_s(MISSING_CUE_FELT_S)})")
    return text


def missing_cue_check(rows: Sequence[MissingRow], reference: str = "the defaults") -> Check:
    """The ``missing_cues`` line of the traces ``rows``, judged against ``reference`` (what
    the rows were judged against, in words): the flagged channels first (worst trace
    each), then the motions the reference misses as well."""
    level = GREEN
    flagged: list[str] = []
    shared: list[str] = []
    figures: dict[str, float] = {}
    for dof, name in CHANNEL_NAMES.items():
        cues = [(label, after[dof]) for label, after in rows]
        label, worst = max(cues, key=lambda c: (_RANK[missing_level(c[1])], c[1].missed_s))
        figures[f"{dof}_missed_s"] = sum(c[1].missed_s for c in cues)
        figures[f"{dof}_shared_s"] = sum(c[1].shared_s for c in cues)
        where = f" on {label}" if len(rows) > 1 else ""
        line_level = missing_level(worst)
        if line_level != GREEN:
            level = max(level, line_level, key=_RANK.__getitem__)
            flagged.append(f"{name} ({dof}){where} {_episode_text(worst)}")
        both = max(cues, key=lambda c: c[1].shared_s)
        if both[1].shared_s > MISSING_CUE_ALLOWED_S:
            at = f" on {both[0]}" if len(rows) > 1 else ""
            shared.append(f"{name} ({dof}){at} {_s(both[1].shared_s)}")
    th = sorted({_motion(dof, rows[0][1][dof].threshold) for dof in CHANNEL_NAMES})
    head = (f"vehicle motion beyond {' / '.join(th)} for {_s(MISSING_CUE_MIN_S)} or more "
            f"that {reference} lets the occupant feel and the tuned set does not (felt: "
            f"beyond the threshold for {_s(MISSING_CUE_FELT_S)}), "
            f"{_s(MISSING_CUE_ALLOWED_S)} allowed per axis and trace: ")
    text = head + ("; ".join(flagged) if flagged else "no cue lost")
    if shared:
        text += ("; missed by the reference as well (the washout's structure or what "
                 "[search] frees, not this tuning): " + "; ".join(shared))
    return Check("missing_cues", "missing cues", level, text, figures)


def missing_cue_rows(d: Any) -> tuple[list[MissingRow], str]:
    """Every trace's missing cues of a collected run (tuning, then validation traces),
    each judged against the reference the objective uses for it (module docstring), and
    that reference in words."""
    th = d.config.fitness.thresholds
    how = d.config.missing_cues.reference
    base = getattr(d, "baseline", None) if how == "baseline" else None
    rows = getattr(d, "per_trace", None) or []

    def reference(label: str | None, role: str, defaults: Any) -> Any:
        if how == "none":
            return None
        if base is None or role != "tuning":
            return defaults
        results = getattr(base.result, "results", None)
        return results[label] if results is not None else base.result

    words = {"none": "a reference that feels every motion",
             "defaults": "the defaults"}.get(how, "the hand-scaled baseline" if base is not None
                                             else "the defaults (no baseline)")
    if how == "baseline" and base is not None and any(t.role != "tuning" for t in rows):
        words += " (the defaults on validation traces)"
    notes: list[str] = []

    def judged(after: Any, label: str | None, role: str, defaults: Any) -> Mapping[str, Any]:
        """The tuned set's cues as its evaluation judged them (the objective's reference,
        the very figures; a run whose reference failed is judged as its objective was),
        else (the rule off in the objective) judged here against the reference."""
        use = getattr(after, "missing_cue_use", None)
        if d.config.missing_cues.mode != "off" and use is not None and len(use.cues) == 1:
            if use.note:
                notes.append(use.note)
            return use.cues[0]
        return missing_cues_of(after, th, reference(label, role, defaults))

    if len(rows) > 1:
        out = [(f"{t.label} ({t.role})", judged(t.after, t.label, t.role, t.before))
               for t in rows]
    else:
        label = rows[0].label if rows else None
        out = [("", judged(d.after, label, "tuning", d.before))]
    if notes:
        words = f"no reference ({notes[0]})"
    return out, words
