"""Uncertainty and paired comparisons for the figures a study reports (scipy.stats does the
statistics; this module only decides which test fits which measure).

- a success rate: successes of trials with its Wilson 95 % interval;
- an error: its median with a bootstrap 95 % interval (percentile method over the cases);
- two methods on the same trials: the exact McNemar test (a binomial test on the discordant
  trials) for successes, the Wilcoxon signed-rank test for paired errors, Holm-adjusted over the
  pairs of one table;
- significance groups: methods the data cannot separate share a letter (the maximal cliques of
  the "not significantly different" graph, lettered best first).

scipy.stats and networkx are imported where a statistic is computed: every API process imports
this module (the job kinds name the study's designs) and computes none (38 MB with them).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from itertools import combinations
from typing import Any

import numpy as np

CONFIDENCE = 0.95
ALPHA = 0.05
BOOTSTRAP_RESAMPLES = 2_000


@dataclass(frozen=True)
class Rate:
    successes: int
    trials: int
    low: float | None  # Wilson interval; None without trials
    high: float | None

    @property
    def rate(self) -> float | None:
        return self.successes / self.trials if self.trials else None

    def as_dict(self) -> dict:
        return {"successes": self.successes, "trials": self.trials, "rate": self.rate, "ci": [self.low, self.high]}

    def __str__(self) -> str:
        if self.low is None or self.high is None:
            return "–"
        return f"{self.successes}/{self.trials} [{100 * self.low:.0f}–{100 * self.high:.0f}%]"


def rate_of(successes: int, trials: int) -> Rate:
    """A rate from its counts, with its Wilson interval."""
    return success_rate(np.arange(trials) < successes)


def success_rate(outcomes: Sequence[bool] | np.ndarray) -> Rate:
    """``outcomes`` ``(N,)`` as a rate with its Wilson interval."""
    from scipy import stats

    successes, trials = int(np.sum(outcomes)), len(outcomes)
    if not trials:
        return Rate(0, 0, None, None)
    ci = stats.binomtest(successes, trials).proportion_ci(CONFIDENCE, method="wilson")
    return Rate(successes, trials, float(ci.low), float(ci.high))


@dataclass(frozen=True)
class Median:
    value: float | None
    low: float | None  # bootstrap interval; None with fewer than two cases
    high: float | None
    cases: int

    def as_dict(self) -> dict:
        return {"median": self.value, "ci": [self.low, self.high], "cases": self.cases}

    def __str__(self) -> str:
        if self.value is None:
            return "–"
        if self.low is None:
            return f"{self.value:.1f}"
        return f"{self.value:.1f} [{self.low:.1f}–{self.high:.1f}]"


def median_interval(values: Sequence[float] | np.ndarray, seed: int = 0) -> Median:
    """The median of ``values`` ``(N,)`` with a percentile-bootstrap interval (``seed`` fixes the
    resamples, so a table is reproducible)."""
    from scipy import stats

    values = np.asarray(values, float)
    if not len(values):
        return Median(None, None, None, 0)
    median = float(np.median(values))
    if len(values) < 2 or np.all(values == values[0]):
        return Median(median, median if len(values) > 1 else None, median if len(values) > 1 else None, len(values))
    found = stats.bootstrap(
        (values,),
        np.median,
        confidence_level=CONFIDENCE,
        n_resamples=BOOTSTRAP_RESAMPLES,
        method="percentile",
        rng=np.random.default_rng(seed),
    )
    return Median(median, float(found.confidence_interval.low), float(found.confidence_interval.high), len(values))


def paired_success_p(a: np.ndarray, b: np.ndarray) -> float:
    """Exact McNemar: two methods' outcomes ``(N,)`` on the same trials; only the discordant
    trials say anything (1.0 when there are none)."""
    from scipy import stats

    a, b = np.asarray(a, bool), np.asarray(b, bool)
    only_a, only_b = int(np.sum(a & ~b)), int(np.sum(~a & b))
    if only_a + only_b == 0:
        return 1.0
    return float(stats.binomtest(only_a, only_a + only_b, 0.5).pvalue)


def paired_error_p(a: np.ndarray, b: np.ndarray) -> float:
    """Wilcoxon signed-rank on two methods' errors ``(N,)`` on the same cases (1.0 when every
    difference is zero)."""
    from scipy import stats

    differences = np.asarray(a, float) - np.asarray(b, float)
    if not np.any(differences):
        return 1.0
    return float(stats.wilcoxon(differences).pvalue)


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjustment of a family of p-values (scipy has only Benjamini–Hochberg,
    which controls a different error)."""
    order = np.argsort(pvalues, kind="stable")
    adjusted = np.empty(len(pvalues))
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (len(pvalues) - rank) * pvalues[i]))
        adjusted[i] = running
    return adjusted.tolist()


@dataclass(frozen=True)
class Comparison:
    """Two methods on the pairs of trials or cases they share."""

    a: str
    b: str
    pairs: int
    p: float
    p_holm: float
    better: str | None  # the one with the higher rate or the lower median difference, if separated

    def as_dict(self) -> dict:
        return {
            "a": self.a,
            "b": self.b,
            "pairs": self.pairs,
            "p": self.p,
            "p_holm": self.p_holm,
            "better": self.better,
        }


def compare_all(
    samples: dict[str, Any], test: Callable[[Any, Any], float], a_ahead: Callable[[Any, Any], bool]
) -> list[Comparison]:
    """Every pair of ``samples`` (per name: what ``test`` takes, e.g. outcomes or errors ``(N,)`` on
    trials both share), Holm-adjusted over the pairs; a separated pair's ``better`` by ``a_ahead``."""
    pairs = list(combinations(samples, 2))
    raw = [test(samples[a], samples[b]) for a, b in pairs]
    out = []
    for (a, b), p, adjusted in zip(pairs, raw, holm(raw), strict=True):
        better = None
        if adjusted < ALPHA:
            better = a if a_ahead(samples[a], samples[b]) else b
        size = samples[a][1] if isinstance(samples[a], tuple) else len(samples[a])
        out.append(Comparison(a, b, int(size), p, adjusted, better))
    return out


def compare_paired_errors(errors: dict[str, np.ndarray]) -> list[Comparison]:
    """Errors ``(N,)`` of each method on the same N cases: Wilcoxon signed-rank."""
    return compare_all(errors, paired_error_p, _lower_ranks)


def compare_paired_successes(outcomes: dict[str, np.ndarray]) -> list[Comparison]:
    """Outcomes ``(N,)`` of each method on the same N trials: exact McNemar."""
    return compare_all(outcomes, paired_success_p, lambda a, b: bool(np.mean(a) > np.mean(b)))


def compare_independent_errors(errors: dict[str, np.ndarray]) -> list[Comparison]:
    """Errors of each method on cases of its own: Mann–Whitney U."""
    from scipy import stats

    return compare_all(
        errors,
        lambda a, b: float(stats.mannwhitneyu(a, b).pvalue),
        lambda a, b: bool(np.median(a) < np.median(b)),
    )


def compare_independent_rates(counts: dict[str, tuple[int, int]]) -> list[Comparison]:
    """(successes, trials) of each method on trials of its own: Fisher's exact test."""
    from scipy import stats

    def test(a: tuple[int, int], b: tuple[int, int]) -> float:
        return float(stats.fisher_exact([[a[0], a[1] - a[0]], [b[0], b[1] - b[0]]]).pvalue)

    return compare_all(counts, test, lambda a, b: a[0] / max(a[1], 1) > b[0] / max(b[1], 1))


def _lower_ranks(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether ``a``'s errors are the lower ones in the Wilcoxon test's sense: the signed ranks of
    ``a - b`` lean negative."""
    from scipy import stats

    differences = np.asarray(a, float) - np.asarray(b, float)
    ranks = stats.rankdata(np.abs(differences))
    return bool(ranks[differences < 0].sum() > ranks[differences > 0].sum())


def significance_groups(ranked: list[str], comparisons: list[Comparison]) -> dict[str, str]:
    """A compact letter display: ``ranked`` names best first; two methods share a letter unless
    their comparison separated them. Letters go to the maximal groups of mutually inseparable
    methods, ``a`` to the group holding the best one."""
    import networkx as nx

    graph = nx.Graph()
    graph.add_nodes_from(ranked)
    separated = {frozenset((c.a, c.b)) for c in comparisons if c.better is not None}
    graph.add_edges_from(pair for pair in combinations(ranked, 2) if frozenset(pair) not in separated)
    position = {name: i for i, name in enumerate(ranked)}
    cliques = sorted(
        (sorted(c, key=position.__getitem__) for c in nx.find_cliques(graph)), key=lambda c: [position[n] for n in c]
    )
    letters = {name: "" for name in ranked}
    for letter, clique in zip("abcdefghijklmnopqrstuvwxyz", cliques, strict=False):
        for name in clique:
            letters[name] += letter
    return letters
