"""Optimizers on analytic functions: optimum found, seeds reproduce, budgets hold, GA rules."""

from __future__ import annotations

import itertools
import math
import time

import numpy as np
import pytest

from mcatune.errors import ConfigError
from mcatune.tuning.optimizers import (
    CMAES,
    OPTIMIZERS,
    Budget,
    GridSearch,
    PaperGA,
    Progress,
    make_optimizer,
    minimize,
)
from mcatune.tuning.optimizers.testfunctions import rosenbrock, shifted_quadratic, sphere

LOWER = np.array([-1.0, 0.0, 2.0])
UPPER = np.array([1.0, 4.0, 10.0])
CENTRE = np.array([0.3, 2.9, 3.7])  # inside the box, off the grid of 5 points


def quad(X):
    return [shifted_quadratic((x - CENTRE) / (UPPER - LOWER), 0.0) for x in X]


# budgets and tolerances (on x, normalised) each optimizer meets on this quadratic
CASES = {
    "grid": ({"points_per_dim": 21}, 21**3, 0.05),
    "montecarlo": ({}, 4000, 0.12),
    "ga": ({}, 3000, 0.03),
    "cmaes": ({}, 1500, 1e-3),
    "de": ({}, 4000, 0.03),
    "tpe": ({}, 300, 0.03),
    "cmaes_bipop": ({"restarts": 4, "restart_strategy": "bipop", "options": {"tolfun": 1e-6}},
                    1500, 1e-3),
}
METHOD = {"cmaes_bipop": "cmaes"}


@pytest.mark.slow
@pytest.mark.parametrize("name", list(CASES))
def test_finds_the_optimum_of_a_shifted_quadratic(name):
    options, max_evals, tol = CASES[name]
    opt = make_optimizer(METHOD.get(name, name), LOWER, UPPER, seed=1, **options)
    res = minimize(quad, opt, Budget(max_evaluations=max_evals))
    err = np.abs((res.x - CENTRE) / (UPPER - LOWER))
    assert np.all(err < tol), (name, res.x, res.f)
    assert res.f == pytest.approx(quad([res.x])[0])
    assert res.n_evaluations <= max_evals
    assert np.all((res.x >= LOWER) & (res.x <= UPPER))


@pytest.mark.slow
@pytest.mark.parametrize("name", list(OPTIMIZERS))
def test_same_seed_same_run_other_seed_other_run(name):
    def run(seed):
        seen = []

        def obj(X):
            seen.append(np.array(X))
            return [rosenbrock(x) for x in X]

        opt = make_optimizer(name, [-2, -2], [2, 2], seed=seed)
        res = minimize(obj, opt, Budget(max_evaluations=150))
        return res, np.vstack(seen)

    (r1, x1), (r2, x2) = run(7), run(7)
    np.testing.assert_array_equal(x1, x2)
    assert r1.f == r2.f and r1.history == r2.history
    if name != "grid":
        _, x3 = run(8)
        assert not np.array_equal(x1[: len(x3)], x3[: len(x1)])


def test_cmaes_is_not_disturbed_by_the_global_numpy_random_state():
    def run(noise):
        opt = CMAES([0, 0], [1, 1], seed=3)
        out = []
        for _ in range(5):
            np.random.seed(noise)
            np.random.rand(17)
            X = opt.ask()
            out.append(X)
            opt.tell(X, [sphere(x - 0.3) for x in X])
        return np.vstack(out)

    np.testing.assert_array_equal(run(1), run(2))


@pytest.mark.parametrize("name", list(OPTIMIZERS))
@pytest.mark.parametrize("max_evals", [1, 7, 33])
def test_never_more_evaluations_than_the_budget(name, max_evals):
    count = 0

    def obj(X):
        nonlocal count
        count += len(X)
        return [sphere(x) for x in X]

    opt = make_optimizer(name, [-1] * 4, [1] * 4, seed=0)
    res = minimize(obj, opt, Budget(max_evaluations=max_evals))
    assert count == res.n_evaluations == max_evals
    assert "max_evaluations" in res.stop_reasons
    assert "incomplete_batch" not in res.stop_reasons


def test_time_budget_stops_between_batches():
    """No batch starts once the limit is reached (each batch after the first starts only if
    the one before ended below it), and the run ends on the time limit, not before."""
    seen: list[Progress] = []

    def slow(X):
        time.sleep(0.02)
        return [sphere(x) for x in X]

    res = minimize(slow, PaperGA([-1, -1], [1, 1]), Budget(max_time_s=0.3), seen.append)
    assert res.stop_reasons == {"max_time_s": 0.3}
    assert res.elapsed_s >= 0.3
    assert len(seen) >= 2  # 0.02 s per batch: the limit is not reached by the first
    assert all(p.elapsed_s < 0.3 for p in seen[:-1])  # a batch started only below the limit
    assert seen[-1].n_evaluations == res.n_evaluations  # and none after the last seen


def test_unbounded_budget_is_refused_except_for_the_grid():
    with pytest.raises(ConfigError, match="needs a budget"):
        minimize(lambda X: [0.0] * len(X), PaperGA([0], [1]), Budget())
    res = minimize(lambda X: [sphere(x) for x in X], GridSearch([0, 0], [1, 1]), Budget())
    assert res.n_evaluations == 25 and res.stop_reasons == {"grid_exhausted": 25}


@pytest.mark.parametrize("d, n", [(3, 1), (4, 2), (3, 3), (2, 5)])
def test_grid_visits_exactly_d_to_the_n_points_in_lexicographic_order(d, n):
    lo, hi = np.zeros(n), np.arange(1, n + 1, dtype=float)
    seen = []

    def obj(X):
        seen.extend(map(tuple, X))
        return [0.0] * len(X)

    res = minimize(obj, GridSearch(lo, hi, points_per_dim=d, batch_size=4), Budget())
    expected = list(itertools.product(*(np.linspace(0, h, d) for h in hi)))
    assert seen == expected
    assert len(set(seen)) == d**n == res.n_evaluations
    assert res.info["grid_complete"]


def test_grid_says_when_the_budget_ended_first():
    res = minimize(
        lambda X: [sphere(x) for x in X],
        GridSearch([0, 0, 0], [1, 1, 1], points_per_dim=10),
        Budget(max_evaluations=123),
    )
    assert res.stop_reasons == {"max_evaluations": 123}
    assert res.info["grid_points_visited"] == 123 and res.info["grid_points_total"] == 1000
    assert not res.info["grid_complete"]


def test_grid_single_point_is_the_midpoint():
    g = GridSearch([0, 2], [1, 4], points_per_dim=[1, 3])
    np.testing.assert_array_equal(g.ask(), [[0.5, 2.0], [0.5, 3.0], [0.5, 4.0]])


def _drive_ga(ga, f, generations):
    """Run the GA by hand, returning the population snapshots after each tell."""
    snaps = []
    for _ in range(generations):
        X = ga.ask()
        ga.tell(X, [f(x) for x in X])
        snaps.append((ga.population.copy(), ga.population_f.copy(), ga.parents.copy()))
    return snaps


def test_ga_population_size_constant_and_elitism_keeps_the_best():
    ga = PaperGA([-5] * 3, [5] * 3, seed=4)  # Table 7 defaults
    assert (ga.population_size, ga.n_survivors, ga.n_elite) == (20, 8, 4)
    assert ga.mutation_probability == 0.2
    first = ga.ask()
    assert first.shape == (20, 3)
    ga.tell(first, [sphere(x) for x in first])
    best = [ga.population_f[0]]
    for pop, pop_f, _ in _drive_ga(ga, sphere, 30):
        assert pop.shape == (20, 3) and pop_f.shape == (20,)
        assert np.all(np.diff(pop_f) >= 0)  # sorted best first
        best.append(pop_f[0])
    assert np.all(np.diff(best) <= 0)  # the best of the population never worsens
    assert ga.ask().shape == (16, 3)  # only the children are evaluated; elites keep f


def test_ga_without_elitism_can_lose_its_best():
    ga = PaperGA([-5] * 3, [5] * 3, seed=4, elitism_rate=0.0, mutation_probability=0.5)
    X = ga.ask()
    ga.tell(X, [sphere(x) for x in X])
    best = [ga.population_f[0]] + [s[1][0] for s in _drive_ga(ga, sphere, 40)]
    assert np.any(np.diff(best) > 0)  # so the previous test's monotonicity is elitism's doing


def test_ga_mitosis_without_mutation_takes_every_gene_from_the_parents():
    ga = PaperGA([0] * 6, [1] * 6, seed=11, mutation_probability=0.0)
    X = ga.ask()
    ga.tell(X, [sphere(x) for x in X])
    mixed = 0
    for _ in range(10):
        parents = ga.parents.copy()
        assert len(parents) == 8  # survival 40 % of 20
        children = ga.ask()
        for child in children:
            for j, gene in enumerate(child):
                assert gene in parents[:, j]
            # a child mixes parents when no single parent supplies all its genes
            mixed += not any(np.array_equal(child, p) for p in parents)
        ga.tell(children, [sphere(x) for x in children])
    assert mixed > 0


def test_ga_mutation_draws_genes_uniformly_within_the_bounds():
    ga = PaperGA([0, 10], [1, 20], seed=2, mutation_probability=1.0)
    X = ga.ask()
    ga.tell(X, [sphere(x) for x in X])
    children = ga.ask()
    parents = ga.parents
    for j in range(2):
        assert not np.any(np.isin(children[:, j], parents[:, j]))  # every gene redrawn
    assert np.all((children >= [0, 10]) & (children <= [1, 20]))


def test_ga_selects_the_fittest_as_parents():
    ga = PaperGA([0, 0], [1, 1], seed=5)
    X = ga.ask()
    f = [sphere(x) for x in X]
    ga.tell(X, f)
    np.testing.assert_array_equal(ga.parents, X[np.argsort(f, kind="stable")[:8]])


def test_failed_evaluations_are_never_best_and_do_not_break_cmaes():
    def obj(X):
        return [math.inf if x[0] > 0.5 else sphere(x - 0.2) for x in X]

    for name in OPTIMIZERS:
        res = minimize(
            obj, make_optimizer(name, [0, 0], [1, 1], seed=0), Budget(max_evaluations=200)
        )
        assert math.isfinite(res.f) and res.x[0] <= 0.5


def test_callback_sees_progress_and_can_stop():
    seen: list[Progress] = []

    def cb(p: Progress):
        seen.append(p)
        return p.n_evaluations >= 60

    res = minimize(
        lambda X: [sphere(x) for x in X],
        PaperGA([-1, -1], [1, 1]),
        Budget(max_evaluations=10**6),
        cb,
    )
    assert res.stop_reasons == {"callback": True}
    assert [p.n_evaluations for p in seen] == [20, 36, 52, 68]
    assert all(b.best_f <= a.best_f for a, b in itertools.pairwise(seen))
    assert seen[-1].evaluations_per_s > 0


def test_bad_options_are_config_errors():
    with pytest.raises(ConfigError, match="unknown optimizer 'gaa'"):
        make_optimizer("gaa", [0], [1])
    with pytest.raises(ConfigError, match="unknown option.*mutation_prob"):
        make_optimizer("ga", [0], [1], mutation_prob=0.1)
    with pytest.raises(ConfigError, match="lower bound 1.0 must be below 0.0"):
        make_optimizer("montecarlo", [1], [0])
    with pytest.raises(ConfigError, match="survival_rate"):
        PaperGA([0], [1], survival_rate=1.5)


def test_tell_checks_it_gets_what_was_asked():
    ga = PaperGA([0, 0], [1, 1])
    X = ga.ask()
    with pytest.raises(ValueError, match="other than those asked"):
        ga.tell(X + 0.1, [0.0] * len(X))


def test_single_and_multi_objective_registries_are_apart():
    from mcatune.tuning.optimizers import MULTI_OBJECTIVE_OPTIMIZERS

    assert all(cls.n_objectives == 1 for cls in OPTIMIZERS.values())
    assert not set(OPTIMIZERS) & set(MULTI_OBJECTIVE_OPTIMIZERS)
    assert make_optimizer("nsga2", [0, 0], [1, 1], n_objectives=3).n_objectives == 3
    with pytest.raises(ConfigError, match="choose one of .*cmaes.*nsga2"):
        make_optimizer("nsga", [0], [1])


@pytest.mark.parametrize("name", list(OPTIMIZERS))
def test_every_optimizer_asks_batches_for_parallel_workers(name):
    opt = make_optimizer(name, [0] * 6, [1] * 6, seed=0)
    X = opt.ask()
    assert X.shape[0] >= 2 and X.shape[1] == 6
    assert len({tuple(x) for x in X}) == len(X)  # distinct vectors, worth evaluating apart


def _flat_after(tolfun):
    """cma options that end a run soon on a sphere (its fitness range below ``tolfun``)."""
    return {"tolfun": tolfun}


def _run_restarts(strategy, restarts, budget, seed=3, dim=4):
    opt = CMAES([-2] * dim, [2] * dim, seed=seed, restarts=restarts, restart_strategy=strategy,
                options=_flat_after(1e-4))
    res = minimize(lambda X: [sphere(x - 0.3) for x in X], opt, Budget(max_evaluations=budget))
    return opt, res


def test_ipop_restarts_double_the_population_until_the_restarts_are_used():
    opt, res = _run_restarts("ipop", 3, 20_000)
    runs = res.info["runs"]
    assert len(runs) == 4  # the first run and three restarts, then it stops by itself
    assert [r["population_size"] for r in runs] == [opt.popsize0 * 2**i for i in range(4)]
    assert all(r["sigma0"] == 0.25 for r in runs)
    assert all(r["stop"] for r in runs[:-1])  # each ended by a cma criterion
    assert sum(r["evaluations"] for r in runs) == res.n_evaluations < 20_000
    assert "max_evaluations" not in res.stop_reasons
    assert any(k.startswith("cma_") for k in res.stop_reasons)
    starts = [r["start_evaluation"] for r in runs]
    assert starts == [0, *np.cumsum([r["evaluations"] for r in runs[:-1]]).tolist()]


def test_bipop_alternates_regimes_by_the_evaluations_each_has_used():
    opt, res = _run_restarts("bipop", 8, 20_000)
    runs = res.info["runs"]
    assert len(runs) == 9 and runs[0]["regime"] == "first"
    small, large, n_large = runs[0]["evaluations"], 0, 0
    for r in runs[1:]:
        expect = "small" if small < max(1, large) else "large"
        assert r["regime"] == expect
        if expect == "large":
            n_large += 1
            assert r["population_size"] == opt.popsize0 * 2**n_large
            assert r["sigma0"] == 0.25
        else:
            assert opt.popsize0 <= r["population_size"] <= opt.popsize0 * 2**n_large
            assert 0.25 * 0.01 <= r["sigma0"] <= 0.25
            # a small run ends after half the large regime's evaluations (one batch over)
            assert r["evaluations"] < 0.5 * large + r["population_size"]
        if r is not runs[-1]:
            if expect == "large":
                large += r["evaluations"]
            else:
                small += r["evaluations"]
    assert {"small", "large"} <= {r["regime"] for r in runs}


@pytest.mark.slow
def test_restarts_are_reproducible_and_cma_stays_seeded():
    _, a = _run_restarts("bipop", 5, 3000, seed=5)
    _, b = _run_restarts("bipop", 5, 3000, seed=5)
    _, c = _run_restarts("bipop", 5, 3000, seed=6)
    assert a.history == b.history and a.info["runs"] == b.info["runs"]
    assert a.history != c.history


def test_without_restarts_cmaes_is_unchanged_by_the_restart_options():
    def run(**kw):
        res = minimize(lambda X: [rosenbrock(x) for x in X],
                       CMAES([-2, -2], [2, 2], seed=2, **kw), Budget(max_evaluations=300))
        return res.history

    assert run() == run(restart_strategy="bipop", popsize_factor=3.0)


def test_cmaes_restart_options_are_checked():
    with pytest.raises(ConfigError, match="restart_strategy must be one of ipop, bipop"):
        CMAES([0], [1], restarts=2, restart_strategy="lpop")
    with pytest.raises(ConfigError, match="restarts must be an integer >= 0"):
        CMAES([0], [1], restarts=-1)
    with pytest.raises(ConfigError, match="popsize_factor must be >= 1"):
        CMAES([0], [1], popsize_factor=0.5)


def test_tpe_batches_follow_the_budget_and_tell_every_trial():
    from mcatune.tuning.optimizers import OptunaTPE

    opt = OptunaTPE([0, 0], [1, 1], seed=1, batch_size=5, n_startup_trials=4)
    res = minimize(lambda X: [sphere(x - 0.4) for x in X], opt, Budget(max_evaluations=23))
    assert res.n_evaluations == 23 and opt.n_batches == 5  # 4 batches of 5, one of 3
    states = [t.state.name for t in opt.study.trials]
    assert states == ["COMPLETE"] * 23  # the last batch was asked for the 3 left only
    values = [t.value for t in opt.study.trials]
    assert min(values) == res.f


def test_tpe_learns_from_failed_evaluations_as_worst_values():
    from mcatune.tuning.optimizers import OptunaTPE

    def obj(X):
        return [math.inf if x[0] > 0.5 else sphere(x - 0.2) for x in X]

    opt = OptunaTPE([0, 0], [1, 1], seed=2)
    res = minimize(obj, opt, Budget(max_evaluations=120))
    told = np.array([t.value for t in opt.study.trials])
    finite_max = max(v for v, t in zip(told, opt.study.trials, strict=True)
                     if t.params["u0"] <= 0.5)
    failed = told[[t.params["u0"] > 0.5 for t in opt.study.trials]]
    assert failed.size and np.all(np.isfinite(failed)) and np.all(failed > finite_max)
    late = [t.params["u0"] for t in opt.study.trials[60:]]
    early = [t.params["u0"] for t in opt.study.trials[:20]]
    assert np.mean(np.array(late) > 0.5) < np.mean(np.array(early) > 0.5)  # avoided later
    assert res.x[0] <= 0.5


def test_tpe_options_are_checked():
    with pytest.raises(ConfigError, match="batch_size must be an integer >= 1"):
        make_optimizer("tpe", [0], [1], batch_size=0)
    with pytest.raises(ConfigError, match="multivariate must be true or false"):
        make_optimizer("tpe", [0], [1], multivariate="yes")


def test_default_method_follows_problem_size_and_budget():
    from mcatune.tuning.optimizers import default_method

    assert [default_method(n) for n in (1, 4, 8)] == ["cmaes"] * 3
    assert default_method(9, 180) == default_method(18, 110) == "cmaes"
    assert default_method(9, 181) == default_method(18) == default_method(40, 5000) == "ga"
    with pytest.raises(ConfigError, match="free parameters must be an integer >= 1"):
        default_method(0)


@pytest.mark.parametrize("n_free", [1, 3, 8, 12, 18, 40])
@pytest.mark.parametrize("budget", [None, 50, 300, 2000])
def test_default_options_build_the_default_method(n_free, budget):
    from mcatune.tuning.optimizers import default_method, default_options

    method = default_method(n_free, budget)
    options = default_options(method, n_free)
    opt = make_optimizer(method, [0] * n_free, [1] * n_free, seed=1, **options)
    for key, value in options.items():  # each option reached the optimizer as given
        assert getattr(opt, key) == value
    res = minimize(lambda X: [sphere(x - 0.5) for x in X], opt, Budget(max_evaluations=40))
    assert res.n_evaluations == 40


def test_default_options_of_every_optimizer_are_accepted():
    from mcatune.tuning.optimizers import MULTI_OBJECTIVE_OPTIMIZERS, default_options

    for name in [*OPTIMIZERS, *MULTI_OBJECTIVE_OPTIMIZERS]:
        make_optimizer(name, [0, 0], [1, 1], **default_options(name, 2))
    assert default_options("ga", 5) == {"population_size": 20, "mutation_probability": 0.2,
                                        "elitism_rate": 0.2, "survival_rate": 0.4}
    with pytest.raises(ConfigError, match="unknown optimizer 'gaa'"):
        default_options("gaa", 3)


@pytest.mark.parametrize("name, options, words", [
    ("cmaes", {"population_size": "big"},
     r"population_size must be an integer \(at most 1000000\), got 'big'"),
    ("cmaes", {"restarts": [0.5, 0.5, 0.5]}, "restarts must be an integer"),
    ("cmaes", {"population_size": 1e9},
     r"population_size must be an integer \(at most 1000000\), got 1000000000.0"),
    ("ga", {"population_size": 10**9}, r"population_size must be an integer \(at most 1000000\)"),
    ("cmaes", {"sigma0": float("inf")}, r"sigma0 must be a number \(finite, within \+-1e12\)"),
    ("de", {"crossover": 1e300}, r"crossover must be a number \(finite, within \+-1e12\)"),
    ("ga", {"mutation_probability": "0.2"}, "mutation_probability must be a number"),
])
def test_option_values_of_the_wrong_type_are_one_line_before_the_optimizer_is_built(
        name, options, words):
    # the fuzzed configs of a reliability review: each was a traceback, the float 1e9 a
    # 60 GiB allocation attempt
    with pytest.raises(ConfigError, match=words) as info:
        make_optimizer(name, [0.0, 0.0], [1.0, 1.0], **options)
    assert "\n" not in str(info.value)


def test_a_population_beyond_the_machines_memory_is_refused_in_one_line_before_allocation():
    """The estimate (population x free parameters x 8 bytes x the optimizer's factor)
    against the memory available: CMA-ES's IPOP restarts double the population each time,
    so 2000 restarts of a 10-gene problem ask for more than any machine has."""
    from mcatune.tuning.optimizers import (
        POPULATION_ARRAYS,
        available_memory_bytes,
        population_bytes,
    )

    have = available_memory_bytes()
    assert have is not None and have > 0  # Linux: MemAvailable
    assert population_bytes("ga", 18, {"population_size": 1000}) == 1000 * 18 * 8 * \
        POPULATION_ARRAYS["ga"]
    with pytest.raises(ConfigError, match=r"^optimizer 'cmaes': a population of .* needs inf "
                                          r"GiB, more than this machine can hold") as info:
        make_optimizer("cmaes", [0.0] * 10, [1.0] * 10, restarts=2000)
    assert "\n" not in str(info.value) and "lower population_size" in str(info.value)
    # a population just above half the available memory: refused; one well below: built
    genes = 2000
    too_many = int(have / (genes * 8 * POPULATION_ARRAYS["de"])) + 1
    if too_many <= 1_000_000:
        with pytest.raises(ConfigError, match="more than this machine can hold"):
            make_optimizer("de", [0.0] * genes, [1.0] * genes, population_size=too_many)
    opt = make_optimizer("de", [0.0] * 4, [1.0] * 4, population_size=1000)
    assert opt.population_size == 1000


def test_no_free_parameter_says_what_to_do():
    with pytest.raises(ConfigError, match=r"\[search\] free: name at least one parameter"):
        make_optimizer("ga", [], [])


DOCS_TABLE = ("<!-- time_to_quality.py --phase auto-report: table begins -->",
              "<!-- time_to_quality.py --phase auto-report: table ends -->")


def measured_rows():
    """The rows of docs/optimizers.md's measured table (written by
    ``benchmarks/time_to_quality.py --phase auto-report``): problem, genes, envelope, budget,
    one cell per optimizer, the optimizer the rule picked when it was written."""
    from pathlib import Path

    page = (Path(__file__).resolve().parents[1] / "docs" / "optimizers.md").read_text()
    table = page.split(DOCS_TABLE[0], 1)[1].split(DOCS_TABLE[1], 1)[0]
    lines = [line for line in table.strip().splitlines() if line.startswith("|")]
    head = [c.strip() for c in lines[0].strip("|").split("|")]
    rows = []
    for line in lines[2:]:
        cells = dict(zip(head, (c.strip() for c in line.strip("|").split("|")), strict=True))
        rows.append(cells)
    return head, rows


def test_the_docs_table_and_the_rule_agree():
    """docs/optimizers.md's measured table names, per problem shape, the optimizer the rule
    picks: the rule today must pick the same (a rule changed without the table, or the
    reverse, fails here). The table covers every branch of the rule."""
    from mcatune.tuning.optimizers import default_method

    head, rows = measured_rows()
    assert head[:4] == ["problem", "genes", "envelope", "budget"] and head[-1] == "rule picks"
    assert len(rows) >= 12
    picks = set()
    for r in rows:
        genes, budget, envelope = int(r["genes"]), int(r["budget"]), r["envelope"] == "on"
        assert r["envelope"] in ("on", "off")
        assert r["rule picks"] == f"`{default_method(genes, budget, envelope)}`", r
        picks.add((genes > 8, envelope, r["rule picks"]))
    shapes = {(big, env) for big, env, _ in picks}
    assert shapes == {(False, False), (False, True), (True, False), (True, True)}
    # more than 8 genes without the envelope: both sides of the budget threshold measured
    assert {p for big, env, p in picks if big and not env} == {"`cmaes`", "`ga`"}


@pytest.mark.parametrize("genes, budget, envelope, expected", [
    (4, 150, False, "cmaes"), (4, 600, False, "cmaes"), (8, 600, False, "cmaes"),
    (8, 150, True, "cmaes"), (8, None, True, "cmaes"),
    (14, 150, False, "cmaes"), (14, 180, False, "cmaes"), (14, 200, False, "ga"),
    (14, 300, False, "ga"), (14, 600, False, "ga"), (14, None, False, "ga"),
    (14, 150, True, "cmaes"), (14, 300, True, "cmaes"), (14, 600, True, "cmaes"),
    (40, None, True, "cmaes"),
])
def test_the_rule_picks_what_docs_optimizers_says(genes, budget, envelope, expected):
    """The shapes docs/optimizers.md's rule distinguishes (genes up to 8 or more, the
    budget's threshold of 180 evaluations, [envelope] on or off, a time budget = None):
    CMA-ES up to 8 genes, with the envelope, and on larger problems up to 180 evaluations;
    the paper's GA beyond. TPE is never the default on today's objective."""
    from mcatune.tuning.optimizers import default_method

    assert default_method(genes, budget, envelope) == expected
