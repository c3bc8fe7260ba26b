"""The paper's genetic algorithm ("MCA-Genetic", Casas et al. 2016, section 3 and Appendix A).

One generation, as Appendix A writes it:

1. evaluate the population and sort it by fitness (lower is better), keep the best;
2. natural selection: ``numDeaths = populationSize * mortalityRate`` of the worst die;
   the survivors are the ``parents``;
3. elitism: of the survivors only the first ``populationSize * elitismRate`` stay in the
   population ("retain a very small percentage of the population, by not deleting the
   first elements in the population vector");
4. reproduction until the population is back to ``populationSize``:
   ``p1 = pickRandomParent(parents); p2 = pickRandomParent(parents);
   child = mitosis(p1, p2)``, then ``generateMutation(child[j], mutationProb)`` for
   every gene j.

Readings where the paper leaves room (each a choice of this implementation):

- *Survival vs mortality.* Table 7 gives "percentage of natural selection 40 %" and
  section 4.2 calls it "a survival rate of 40%", so ``survival_rate = 0.4`` and
  ``mortalityRate = 1 - survival_rate`` (12 of 20 die, 8 parents). The number of
  survivors is rounded to the nearest integer and kept >= 1; the elites are at most
  the survivors.
- *Mitosis.* "for each of the n parameters that form the DNA, the new child will take
  randomly and equiprobably either the first parent value or the second parent
  value": uniform crossover, one fair coin per gene. ``pickRandomParent`` picks
  uniformly among the parents, the two picks independent ("asexual random
  reproduction", "parent marriages can be random"), so p1 may equal p2.
- *Mutation.* "All of the chromosomes of the individual are traversed and some are
  changed by a random value. The number of mutations is also random and depends of
  the desired mutation probability": each gene, with probability ``mutation_probability``,
  is replaced by a value drawn uniformly within its bounds. The algorithm has only
  four parameters (population, mortality, elitism, mutation probability; section 3 and
  "the genetic algorithm only needs four parameters"), so there is no mutation step
  size: a fresh uniform draw, like the random initial population, is the reading
  that needs none.
- *Re-evaluating elites.* Appendix A re-evaluates the whole population each
  generation, elites included. The fitness here is a deterministic simulation, so an
  elite's fitness is kept instead ("it makes sense to retain good solutions that took
  a while to simulate"); the search is the same, with fewer evaluations. Each ``ask``
  after the first returns only the children.
- *Termination.* The paper's time limit (and ``maxIters``) is the driver's
  ``Budget``; ``max_generations`` is optional here.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from mcatune.errors import ConfigError
from mcatune.tuning.optimizers.base import Optimizer


class PaperGA(Optimizer):
    """Casas et al. (2016) MCA-Genetic; defaults from its Table 7."""

    name = "ga"

    def __init__(
        self,
        lower: ArrayLike,
        upper: ArrayLike,
        *,
        seed: int = 0,
        population_size: int = 20,
        mutation_probability: float = 0.2,
        elitism_rate: float = 0.2,
        survival_rate: float = 0.4,
        max_generations: int | None = None,
    ) -> None:
        super().__init__(lower, upper, seed=seed)
        if population_size < 2:
            raise ConfigError(f"population_size must be >= 2, got {population_size}")
        for label, v in (
            ("mutation_probability", mutation_probability),
            ("elitism_rate", elitism_rate),
            ("survival_rate", survival_rate),
        ):
            if not 0.0 <= v <= 1.0:
                raise ConfigError(f"{label} must lie in [0, 1], got {v}")
        if max_generations is not None and max_generations < 1:
            raise ConfigError(f"max_generations must be >= 1, got {max_generations}")
        self.population_size = int(population_size)
        self.mutation_probability = float(mutation_probability)
        self.elitism_rate = float(elitism_rate)
        self.survival_rate = float(survival_rate)
        self.max_generations = max_generations
        n_deaths = round(self.population_size * (1.0 - self.survival_rate))
        self.n_survivors = min(max(self.population_size - n_deaths, 1), self.population_size)
        n_elite = round(self.population_size * self.elitism_rate)
        self.n_elite = min(n_elite, self.n_survivors, self.population_size - 1)
        self.generation = 0
        """Generations completed (evaluated and bred)."""
        self.population = np.empty((0, self.dim))
        self.population_f = np.empty(0)
        """Last evaluated population, sorted best first (for tests and reports)."""
        self.parents = np.empty((0, self.dim))
        """Parents of the children last asked."""
        self._elite_x = np.empty((0, self.dim))
        self._elite_f = np.empty(0)
        self._pending = self._uniform(self.population_size)  # generateRandomPopulation

    warm_startable = True

    def warm_start(self, X: ArrayLike) -> None:
        """The best sets ``X`` take the first places of the initial population, up to half
        of it (the rest stays random, for diversity)."""
        X = self._warm_sets(X)[: max(1, self.population_size // 2)]
        self._pending = self._pending.copy()
        self._pending[: len(X)] = X

    def _ask(self, max_k: int | None) -> np.ndarray:
        return self._pending

    def _tell(self, X: np.ndarray, f: np.ndarray) -> None:
        pop_x = np.vstack([self._elite_x, X])
        pop_f = np.concatenate([self._elite_f, f])
        order = np.argsort(pop_f, kind="stable")  # sortByEvaluationValue (elites first on ties)
        pop_x, pop_f = pop_x[order], pop_f[order]
        self.population, self.population_f = pop_x, pop_f
        self.generation += 1
        # natural selection: the worst die, the survivors are the parents
        self.parents = pop_x[: self.n_survivors].copy()
        # elitism: only the first elements stay in the population
        self._elite_x = pop_x[: self.n_elite].copy()
        self._elite_f = pop_f[: self.n_elite].copy()
        self._pending = self._breed(self.population_size - self.n_elite)

    def _breed(self, n_children: int) -> np.ndarray:
        """Asexual random reproduction by mitosis, then per-gene mutation."""
        n_parents = len(self.parents)
        i1 = self.rng.integers(n_parents, size=n_children)  # pickRandomParent
        i2 = self.rng.integers(n_parents, size=n_children)
        from_first = self.rng.random((n_children, self.dim)) < 0.5  # mitosis: fair coin/gene
        children = np.where(from_first, self.parents[i1], self.parents[i2])
        mutate = self.rng.random((n_children, self.dim)) < self.mutation_probability
        fresh = self._uniform(n_children)
        return np.where(mutate, fresh, children)

    def _stop(self) -> dict[str, Any]:
        if self.max_generations is not None and self.generation >= self.max_generations:
            return {"max_generations": self.max_generations}
        return {}

    def info(self) -> dict[str, Any]:
        return {
            "generations": self.generation,
            "population_size": self.population_size,
            "survivors": self.n_survivors,
            "elites": self.n_elite,
            "mutation_probability": self.mutation_probability,
        }
