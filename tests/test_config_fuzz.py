"""Fuzzed run configs: a few hundred random mutations of configs/demo.toml (wrong types,
unknown keys and tables, NaN and infinities, huge numbers, negative counts, upside-down
bounds, a table that is not a table) through the loader, with a fixed seed. Each is either
accepted (and then its resolved config reads back equal) or a ConfigError of one line that
names the file and the mutated key's table; never a traceback."""

from __future__ import annotations

import copy
import math
import random
import tomllib
from pathlib import Path
from typing import Any

import pytest

from mcatune.errors import ConfigError
from mcatune.runs.tune_config import TABLES, TuneConfig, table_keys

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "configs" / "demo.toml"
N_MUTATIONS = 400
SEED = 20261225

BAD_VALUES: list[Any] = [
    "x", "", "fmu", "all", "../../etc", "a\nb", True, False, 0, 1, -1, -7, 3.7, 0.0, -0.5,
    math.nan, math.inf, -math.inf, 1e308, -1e308, 10**30, -(10**30), 2**63, [], [1], ["a"],
    [3.0, -3.0], [0.8, 0.2], [1, 2, 3], [math.nan, 1.0], ["NPC", "NPC"], {}, {"x": 1},
    {"f_x": [3.0, -3.0]}, {"ga": {"population_size": "big"}}, {"ga": {"population_size": 1e9}},
    {"cmaes": {"restarts": [0.5]}}, {"ga": {"population_size": 10**9}},
    {"nsga2": {"n_objectives": 3}}, {"w_z": -0.05},
    {"stroke": "long"}, [{"path": 3}], [{"path": "a.csv", "weight": -1}], [{}],
    # the ranges: nonsense that is a valid number (issue 24)
    100000, 86401, 1e30, 2**32, [1e-300, 1e-299], [0.0, 1e300], [1.0, 1.0 + 1e-13],
    {"ta_scale_y": [1e-300, 1e-299]}, {"f_x": 1e30}, {"cmaes": {"sigma0": 1e300}},
    {"cmaes": {"restarts": 2000}}, {"de": {"population_size": 10**6}},
]
"""Values a mutation puts at a key: every TOML type, the edge numbers, wrong shapes."""


def _mutations(rng: random.Random, base: dict[str, Any]):
    """(description, tables, table): one change to ``base`` each."""
    tables = list(TABLES)
    for i in range(N_MUTATIONS):
        data = copy.deepcopy(base)
        kind = rng.choice(("value", "value", "value", "unknown_key", "unknown_table",
                           "not_a_table", "nested"))
        table = rng.choice(tables)
        if kind == "unknown_table":
            data[f"tabel{i}"] = {"x": 1}
            yield f"unknown table tabel{i}", data, f"tabel{i}"
            continue
        if kind == "not_a_table":
            data[table] = rng.choice(BAD_VALUES[:25])
            yield f"[{table}] = {data[table]!r}", data, table
            continue
        keys = list(table_keys(table))
        section = data.setdefault(table, {})
        if kind == "unknown_key":
            section[f"kee{i}"] = rng.choice(BAD_VALUES)
            yield f"[{table}] kee{i}", data, table
            continue
        name = rng.choice(keys)
        value = rng.choice(BAD_VALUES)
        if kind == "nested" and isinstance(section.get(name), dict) and section[name]:
            inner = rng.choice(list(section[name]))
            section[name] = {**section[name], inner: value}
        else:
            section[name] = value
        yield f"[{table}] {name} = {value!r}", data, table


@pytest.fixture(scope="module")
def base() -> dict[str, Any]:
    data = tomllib.loads(DEMO.read_text())
    # every optional table present, so that its keys are mutated too
    data["validation"] = {"path": "../traces/aircraft_c172_turns_climb.csv"}
    data["frequency"] = {"criteria": "default", "weight": 0.5, "mode": "penalty"}
    data["envelope"] = {"f_x": [-3.0, 3.0]}
    data["screening"] = {"decimation": 2}
    data["search"]["bounds"] = {"ta_scale_y": [0.2, 0.8]}
    data["search"]["values"] = {"rl_rate_limit_y": 0.1}
    data["optimizer"]["options"] = {"ga": {"population_size": 10}}
    data["fitness"]["weights"] = {"f_x": 2.0}
    data["fitness"]["thresholds"] = {"w_z": 0.05}
    data["workspace"]["pose_limits"] = {"x": 0.3}
    data["platform"]["parameters"] = {"stroke": 0.4}
    return data


def test_the_unmutated_config_is_accepted_and_reads_back_equal(base):
    cfg = TuneConfig.from_tables(base, base_dir=DEMO.parent, where=str(DEMO))
    again = TuneConfig.from_tables(tomllib.loads(cfg.to_toml()), base_dir=Path("/"))
    assert again == cfg and again.to_toml() == cfg.to_toml()


FMU_CHECKED = {("platform", "parameters"), ("search", "values")}
"""Numeric keys whose range is the FMU's declared one (checked by prepare, with the FMU)."""


def _numeric_keys(tables: dict[str, Any], path: tuple[str, ...] = ()):
    """(key path, value) of every number and list of numbers in resolved tables."""
    for name, value in tables.items():
        if isinstance(value, dict):
            yield from _numeric_keys(value, (*path, name))
        elif isinstance(value, int | float) and not isinstance(value, bool):
            yield (*path, name), value
        elif (isinstance(value, list) and value and all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in value)):
            yield (*path, name), value


@pytest.mark.parametrize("huge", [1e308, 10**30, -1e308])
def test_every_numeric_key_has_a_range(base, huge):
    """Each number of the resolved config set to a huge value (a list: each end) is refused
    in one line naming its key, save those the FMU's declared ranges bound (prepare) and
    n_workers (capped to the CPUs, with a warning)."""
    import warnings

    cfg = TuneConfig.from_tables(base, base_dir=DEMO.parent, where="demo.toml")
    keys = [(p, v) for p, v in _numeric_keys(tomllib.loads(cfg.to_toml()))
            if p[0] not in ("trace", "validation") and p[:2] not in FMU_CHECKED]
    assert len(keys) > 30  # the resolved config spells out every key
    accepted = []
    for path, value in keys:
        data = copy.deepcopy(base)
        node = data
        for part in path[:-1]:
            node = node.setdefault(part, {})
        node[path[-1]] = ([huge] * len(value) if isinstance(value, list) else huge)
        if isinstance(value, list) and len(value) == 2:
            node[path[-1]] = [-abs(huge), abs(huge)]  # a range [min, max]
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                got = TuneConfig.from_tables(data, base_dir=DEMO.parent, where="demo.toml")
        except ConfigError as exc:
            text = str(exc)
            assert "\n" not in text and text.startswith("demo.toml"), (path, text)
            assert f"[{path[0]}" in text, (path, text)
            continue
        if path == ("execution", "n_workers"):
            assert got.n_workers is not None and got.n_workers <= 4096
            continue
        accepted.append(path)
    assert not accepted, accepted


def test_fuzzed_configs_are_accepted_or_one_line_naming_the_key(base):
    rng = random.Random(SEED)
    outcomes = {"accepted": 0, "refused": 0}
    for what, data, table in _mutations(rng, base):
        try:
            cfg = TuneConfig.from_tables(data, base_dir=DEMO.parent, where="demo.toml")
        except ConfigError as exc:
            text = str(exc)
            assert "\n" not in text, (what, text)
            assert text.startswith("demo.toml"), (what, text)
            assert f"[{table}" in text, (what, text)
            outcomes["refused"] += 1
            continue
        except Exception as exc:  # noqa: BLE001 (the point: nothing else escapes)
            pytest.fail(f"{what}: {type(exc).__name__}: {exc}")
        # accepted: the resolved config is valid TOML and reads back to an equal config
        back = TuneConfig.from_tables(tomllib.loads(cfg.to_toml()), base_dir=Path("/"),
                                      where="resolved")
        assert back == cfg, what
        outcomes["accepted"] += 1
    # the mutations reach both ways (a fuzzer that only ever refuses tests little)
    assert outcomes["refused"] > N_MUTATIONS / 2 and outcomes["accepted"] > 5, outcomes
