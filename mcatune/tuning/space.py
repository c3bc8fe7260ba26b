"""The search space: the washout FMU's tunable parameters, the free subset and its bounds.

The parameter list is never copied in Python (docs/conventions.md): it is read from the
FMU's model description (:func:`mcatune.fmu.parameters.tunable_parameters`:
``causality="parameter"``, ``variability="tunable"``, type Real, finite ``min`` and
``max``). A run's config picks the free subset by name and may narrow
their bounds; every other tunable parameter stays at its default (or a value the config
gives) and is passed to the FMU unchanged.
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from mcatune.errors import ConfigError, FmuError
from mcatune.fmu.parameters import Parameter, tunable_parameters


def _close_matches(name: str, known: Sequence[str]) -> str:
    """A ' (did you mean ...?)' hint, or '' when nothing is close."""
    matches = difflib.get_close_matches(name, known, n=3, cutoff=0.6)
    return f" (did you mean {', '.join(repr(m) for m in matches)}?)" if matches else ""


@dataclass(frozen=True, eq=True)
class SearchSpace:
    """Free parameters (the optimizer's coordinates, in order) plus fixed values.

    ``x`` vectors are in the parameters' own units, ``u`` vectors in normalised [0, 1]
    coordinates (``x = lower + u * (upper - lower)``), which suit CMA-ES and DE.
    """

    parameters: tuple[Parameter, ...]
    fixed: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "parameters", tuple(self.parameters))
        object.__setattr__(self, "fixed", {k: float(v) for k, v in dict(self.fixed).items()})
        names = [p.name for p in self.parameters]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ConfigError(f"free parameters listed twice: {', '.join(duplicates)}")
        both = sorted(set(names) & set(self.fixed))
        if both:
            raise ConfigError(f"parameters both free and fixed: {', '.join(both)}")

    def __hash__(self) -> int:
        return hash((self.parameters, tuple(sorted(self.fixed.items()))))

    @property
    def names(self) -> tuple[str, ...]:
        """Names of the free parameters, in coordinate order."""
        return tuple(p.name for p in self.parameters)

    @property
    def dim(self) -> int:
        """Number of free parameters."""
        return len(self.parameters)

    @property
    def lower(self) -> np.ndarray:
        """Lower bounds of the free parameters, shape (dim,)."""
        return np.array([p.lower for p in self.parameters], dtype=float)

    @property
    def upper(self) -> np.ndarray:
        """Upper bounds of the free parameters, shape (dim,)."""
        return np.array([p.upper for p in self.parameters], dtype=float)

    @property
    def defaults(self) -> np.ndarray:
        """Defaults of the free parameters clipped into their (possibly narrowed) bounds."""
        return self.clip([p.default for p in self.parameters])

    def _vector(self, x: ArrayLike) -> np.ndarray:
        arr = np.asarray(x, dtype=float)
        if arr.shape[-1:] != (self.dim,):
            raise ValueError(f"expected vectors of length {self.dim}, got shape {arr.shape}")
        return arr

    def clip(self, x: ArrayLike) -> np.ndarray:
        """Clip a vector (or rows of a matrix) into the bounds."""
        return np.clip(self._vector(x), self.lower, self.upper)

    def contains(self, x: ArrayLike) -> bool:
        """True when every coordinate lies within its bounds."""
        arr = self._vector(x)
        return bool(np.all((arr >= self.lower) & (arr <= self.upper)))

    def from_unit(self, u: ArrayLike) -> np.ndarray:
        """Normalised [0, 1] coordinates to parameter values."""
        return self.lower + self._vector(u) * (self.upper - self.lower)

    def to_unit(self, x: ArrayLike) -> np.ndarray:
        """Parameter values to normalised [0, 1] coordinates."""
        return (self._vector(x) - self.lower) / (self.upper - self.lower)

    def to_params(self, x: ArrayLike) -> dict[str, float]:
        """All parameter values by name: the free ones from ``x``, then the fixed ones."""
        arr = self._vector(x)
        if arr.ndim != 1:
            raise ValueError(f"to_params takes one vector, got shape {arr.shape}")
        out = {name: float(v) for name, v in zip(self.names, arr, strict=True)}
        out.update(self.fixed)
        return out


def search_space_from_parameters(
    parameters: Sequence[Parameter],
    free: Sequence[str] | None = None,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    values: Mapping[str, float] | None = None,
) -> SearchSpace:
    """Select the free subset, narrow its bounds and fix the rest.

    ``free``: names of the free parameters in the order the optimizer sees them (None:
    all). ``bounds``: narrowed [lower, upper] of free parameters, inside the declared
    ones. ``values``: values for fixed parameters other than their defaults. Unknown
    names, inverted bounds or bounds/values outside the declared range raise ConfigError.
    """
    by_name = {p.name: p for p in parameters}
    known = list(by_name)

    def check(name: str, what: str) -> Parameter:
        if name not in by_name:
            raise ConfigError(f"unknown parameter {name!r} in {what}{_close_matches(name, known)}")
        return by_name[name]

    free_names = list(known if free is None else free)
    for name in free_names:
        check(name, "the free parameters")
    bounds = dict(bounds or {})
    values = dict(values or {})
    for name in bounds:
        check(name, "the bounds")
        if name not in free_names:
            raise ConfigError(f"bounds given for {name!r}, which is not a free parameter")
    for name in values:
        check(name, "the fixed values")
        if name in free_names:
            raise ConfigError(f"a fixed value is given for {name!r}, which is a free parameter")

    chosen: list[Parameter] = []
    for name in free_names:
        p = by_name[name]
        if name in bounds:
            try:
                lo, hi = (float(v) for v in bounds[name])
            except (TypeError, ValueError) as exc:
                raise ConfigError(
                    f"[search] bounds.{name}: must be two numbers, got {bounds[name]!r}"
                ) from exc
            if not lo < hi:
                raise ConfigError(f"[search] bounds.{name}: lower {lo:g} must be below upper "
                                  f"{hi:g}")
            if lo < p.lower or hi > p.upper:
                raise ConfigError(
                    f"[search] bounds.{name}: [{lo:g}, {hi:g}] lies outside its declared "
                    f"range [{p.lower:g}, {p.upper:g}]"
                )
            p = Parameter(p.name, lo, hi, p.default, p.unit, p.description)
        chosen.append(p)

    fixed: dict[str, float] = {}
    for name, p in by_name.items():
        if name in free_names:
            continue
        v = float(values.get(name, p.default))
        if not p.lower <= v <= p.upper:
            raise ConfigError(
                f"[search] values.{name}: fixed value {v:g} lies outside its declared range "
                f"[{p.lower:g}, {p.upper:g}]"
            )
        fixed[name] = v
    return SearchSpace(tuple(chosen), fixed)


def search_space_from_fmu(
    fmu_path: str | Path,
    free: Sequence[str] | None = None,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    values: Mapping[str, float] | None = None,
) -> SearchSpace:
    """Read the washout FMU's tunable parameters and build the run's search space."""
    import fmpy

    path = Path(fmu_path)
    if not path.exists():
        raise FmuError(f"FMU not found: {path}")
    try:
        md = fmpy.read_model_description(str(path))
    except Exception as exc:  # fmpy raises bare Exceptions for malformed files
        raise FmuError(f"cannot read the model description of {path}: {exc}") from exc
    params = tunable_parameters(md)
    if not params:
        raise FmuError(f"{path} has no tunable Real parameters with finite min and max")
    return search_space_from_parameters(params, free, bounds, values)
