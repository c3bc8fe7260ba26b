"""The ``[fitness]`` table: which indicators over which DoFs, combined how (:class:`FitnessSpec`).

Kept apart from :mod:`mcatune.evaluation.indicators` (the metrics themselves): this module
is the config's model and its checks; the indicators module stays the arithmetic."""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np
from numpy.typing import ArrayLike
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationInfo,
    field_validator,
    model_validator,
)

from mcatune.conventions import MOTION
from mcatune.errors import ConfigError
from mcatune.evaluation.indicators import (
    DEFAULT_ED_WINDOW_S,
    METRICS,
    MODES,
    IndicatorTable,
    check_names,
    check_weights,
    combine,
    combine_array,
    indicator_array,
    resolve_thresholds,
    threshold_arrays,
    weight_grid,
)
from mcatune.evaluation.spec_errors import checked_init, config_problem
from mcatune.evaluation.vestibular_sets import (
    DEFAULT_VESTIBULAR_SET,
    VESTIBULAR_SETS,
    vestibular_set,
)

if TYPE_CHECKING:  # pandas only where a frame is built: a worker never imports it
    import pandas as pd

COMPARISONS = ("felt", "perceived")
"""What the indicators compare (``FitnessSpec.compare``, ``[fitness] compare``): ``felt``,
the motion at the occupant's head against the vehicle's (the paper's option A, its Fig. 4);
``perceived``, both signals passed through the same vestibular models first (option B,
``docs/perception.md``)."""


def _as_names(value: Any) -> Any:
    """A name or a list of names as a tuple (a TOML list, a Python tuple)."""
    if isinstance(value, str):
        return (value,)
    return tuple(value) if isinstance(value, list) else value


class FitnessSpec(BaseModel):
    """What the fitness is, and the ``[fitness]`` table of a run config (this model is the
    config's field, its keys declared here only): which metrics over which DoFs, weighted
    and combined how, with which perception thresholds.

    The default is the paper's final test: NPC, NAAD and AAS, equally weighted, additive,
    over all six DoFs, with the default perception thresholds. ``weights`` as in
    :func:`combine`; ``thresholds`` as in :func:`resolve_thresholds` (stored resolved, all
    six DoFs; ``"off"`` for the plain indicators); ``compare`` one of :data:`COMPARISONS`
    (what the indicators compare: felt or perceived motion); ``vestibular`` the named
    parameter set of the vestibular models (:data:`VESTIBULAR_SETS`, with its source;
    used when ``compare = "perceived"``). Picklable (worker processes),
    hashable; a bad value built in Python is a one-line ConfigError naming the key.
    """

    model_config = ConfigDict(frozen=True, strict=True, extra="forbid", validate_default=True)

    metrics: Annotated[tuple[str, ...], BeforeValidator(_as_names)] = Field(
        ("NPC", "NAAD", "AAS"), description=f"a list of metric names ({', '.join(METRICS)})")
    dofs: Annotated[tuple[str, ...], BeforeValidator(_as_names)] = Field(
        MOTION, description=f"a list of DoF names ({', '.join(MOTION)})")
    weights: dict[str, float] | None = Field(
        None, description="a number >= 0 (at most 1e6) per DoF, metric or 'dof.metric'")
    mode: str = Field("additive", description=f"a combination mode ({', '.join(MODES)})")
    ed_window_s: float = Field(DEFAULT_ED_WINDOW_S, gt=0, le=1e6, allow_inf_nan=False,
                               description="a number of seconds > 0")
    thresholds: Any = Field(None, description='"off" or a number >= 0 per DoF (m/s^2 for '
                                              'f_*, rad/s for w_*)')
    compare: Literal["felt", "perceived"] = Field("felt",
                                                  description='"felt" or "perceived"')
    vestibular: str = Field(
        DEFAULT_VESTIBULAR_SET,
        description="the vestibular models' named parameter set, with compare = "
                    f"\"perceived\" ({', '.join(VESTIBULAR_SETS)}; docs/perception.md)")
    _weight_grid: np.ndarray = PrivateAttr()
    _thresholds: np.ndarray = PrivateAttr()
    _rests: np.ndarray = PrivateAttr()

    @field_validator("metrics", "dofs")
    @classmethod
    def _known_names(cls, value: tuple[str, ...], info: ValidationInfo) -> tuple[str, ...]:
        known, what = (METRICS, "metric") if info.field_name == "metrics" else (MOTION, "DoF")
        try:
            return check_names(value, known, what)
        except ConfigError as exc:
            raise config_problem(exc) from None

    @field_validator("mode")
    @classmethod
    def _known_mode(cls, value: str) -> str:
        if value not in MODES:
            raise config_problem(ConfigError(
                f"unknown combination mode '{value}' (use one of {', '.join(MODES)})"))
        return value

    @field_validator("vestibular")
    @classmethod
    def _known_set(cls, value: str) -> str:
        try:
            return vestibular_set(value).name
        except ConfigError as exc:
            raise config_problem(exc) from None

    @field_validator("weights")
    @classmethod
    def _known_weights(cls, value: dict[str, float] | None) -> dict[str, float] | None:
        if value is None:
            return None
        try:
            check_weights(value)
        except ConfigError as exc:
            raise config_problem(exc) from None
        return {k: float(v) for k, v in value.items()}

    @field_validator("thresholds")
    @classmethod
    def _resolved_thresholds(cls, value: Any) -> dict[str, float]:
        try:
            return resolve_thresholds(value)
        except ConfigError as exc:
            raise config_problem(exc) from None

    @model_validator(mode="after")
    def _arrays(self) -> FitnessSpec:
        try:
            self._weight_grid = weight_grid(self.weights, self.dofs, self.metrics)
        except ConfigError as exc:
            raise config_problem(exc) from None
        self._thresholds, self._rests = threshold_arrays(self.thresholds, self.dofs)
        return self

    def _key(self) -> tuple[Any, ...]:
        return (self.metrics, self.dofs, self.mode, self.ed_window_s, self.compare,
                self.vestibular,
                tuple(sorted((self.weights or {}).items())) if self.weights is not None
                else None, tuple(sorted(self.thresholds.items())))

    def __eq__(self, other: object) -> bool:
        return type(other) is type(self) and self._key() == other._key()  # type: ignore[attr-defined]

    def __hash__(self) -> int:
        return hash(self._key())

    def vestibular_parameters(self) -> dict[str, float]:
        """The vestibular FMU's parameter values of the chosen set (``vestibular``)."""
        return vestibular_set(self.vestibular).parameters()

    def table(self, vehicle: ArrayLike, felt: ArrayLike, dt_s: float) -> pd.DataFrame:
        """The indicator table of the selected DoFs and metrics (:func:`indicator_table`
        with this spec's names and thresholds, checked once when the spec was made)."""
        return self.cells(vehicle, felt, dt_s).to_frame()

    def cells(self, vehicle: ArrayLike, felt: ArrayLike, dt_s: float) -> IndicatorTable:
        """:meth:`table`'s cells and labels, without pandas (an evaluation in a worker)."""
        values = indicator_array(vehicle, felt, dt_s, self.dofs, self.metrics,
                                  self.ed_window_s, self._thresholds, self._rests)
        return IndicatorTable(values, self.dofs, self.metrics)

    def combine(self, table: pd.DataFrame | IndicatorTable) -> float:
        """Combine a table as this spec says (:func:`combine`; a table of exactly this
        spec's DoFs and metrics, in order, directly with the spec's weight grid)."""
        if isinstance(table, IndicatorTable):
            if table.dofs == self.dofs and table.metrics == self.metrics:
                return combine_array(table.values, self._weight_grid, self.mode)
            table = table.to_frame()
        if table.index.tolist() == list(self.dofs) \
                and table.columns.tolist() == list(self.metrics):
            return combine_array(table.to_numpy(dtype=float), self._weight_grid, self.mode)
        return combine(table, self.metrics, self.dofs, self.weights, self.mode)

    def fitness(self, vehicle: ArrayLike, felt: ArrayLike, dt_s: float) -> float:
        """The combined indicator (>= 1, 1 perfect) of felt against vehicle motion.

        The same number as ``self.combine(self.table(...))``, without pandas (hot path).
        """
        arrays = self.__pydantic_private__  # one look-up (a private attribute costs ~3 us)
        values = indicator_array(
            vehicle, felt, dt_s, self.dofs, self.metrics, self.ed_window_s,
            arrays["_thresholds"], arrays["_rests"],
        )
        return combine_array(values, arrays["_weight_grid"], self.mode)


FitnessSpec.__init__ = checked_init("fitness")  # type: ignore[method-assign]
