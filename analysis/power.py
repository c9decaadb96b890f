"""Simulation-based power analysis: a finished study's participants as the population.

For each participant count n, `draws` samples of n participants are drawn with replacement from
the population (a participant drawn twice counts as two subjects), each test is run on every
sample, and the power is the share of samples with p <= alpha, with a Clopper-Pearson interval
for its Monte-Carlo error. The tests are analysis.stats' own, vectorised over the samples from
per-participant summaries (count, sum and sum of squares of the dv per level; the participant's
means, their within-participant ranks and tie term), so a sample costs a few array operations:

- "anova": the paper's one-way ANOVA (stats.one_way_anova): every observation of every sampled
  participant counts, the contrast's levels are the groups;
- "friedman": Friedman's test (stats.friedman) on participant means, tie-corrected;
- "rm_anova": the repeated-measures ANOVA (stats.rm_anova) on participant means, its
  Greenhouse-Geisser corrected p (the within-subject table's "p (GG)"; with two levels it is the
  uncorrected p, which is a paired t-test's).

A p that a test cannot give (no variance in a sample: stats returns NaN there too) does not reject;
the `undefined` column counts such samples. Every test and contrast sees the same samples at a given
n (common random numbers, drawn from SeedSequence(seed, spawn_key=(n,))), so the differences between
tests are not the noise of separate draws.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd
from scipy import stats as sps

from analysis import stats
from analysis.figures import FigureStyle, figure_grid, save_figure
from analysis.tables import CATEGORIES, CATEGORY_LABELS, REACTIVITY, TRANSFER_STYLE, MethodGrouping, contrast_rankings
from study.session.protocol import MAX_PARTICIPANTS

TESTS = ("anova", "friedman", "rm_anova")
TEST_LABELS = {"anova": "the paper's one-way ANOVA on ranks", "friedman": "Friedman's test",
               "rm_anova": "the RM-ANOVA (Greenhouse-Geisser)"}
CONTRASTS = {g.name: g for g in (REACTIVITY, TRANSFER_STYLE)}
MIN_N = 2  # the within-subject tests need two subjects
MAX_DRAWS = 1_000_000
_CELLS_PER_CHUNK = 4_000_000  # samples x n x levels held at once (~32 MB of float64)
_RELATIVE_ZERO = 1e-12  # a sum of squares below this fraction of the total is zero (rounding of exact zeros)
CURVE_COLUMNS = ("category", "contrast", "test", "n", "draws", "rejections", "undefined", "power", "ci_low",
                 "ci_high", "alpha", "population", "population_p")


@dataclass(frozen=True)
class PowerOptions:
    """What the power analysis computes; validated when built (ValueError names the value)."""

    ns: tuple[int, ...] = (4, 6, 8, 11, 16, 24, 32)
    draws: int = 2000
    alpha: float = 0.05
    tests: tuple[str, ...] = TESTS
    confidence: float = 0.95  # of the Monte-Carlo (Clopper-Pearson) interval
    target: float = 0.8  # the power the summary asks the smallest n for
    seed: int = 0

    def __post_init__(self) -> None:
        ns = tuple(self.ns)
        bad = [n for n in ns if isinstance(n, bool) or not isinstance(n, (int, np.integer))
               or not MIN_N <= n <= MAX_PARTICIPANTS]
        if not ns or bad:
            raise ValueError(f"participant count(s) n {bad or list(ns)} not allowed; use integers "
                             f"{MIN_N}..{MAX_PARTICIPANTS} (the largest study the protocol allows)")
        if len(set(ns)) != len(ns):
            raise ValueError(f"participant counts n {list(ns)} repeat a value")
        object.__setattr__(self, "ns", tuple(sorted(int(n) for n in ns)))
        if isinstance(self.draws, bool) or not isinstance(self.draws, (int, np.integer)) or not 1 <= self.draws <= MAX_DRAWS:
            raise ValueError(f"draws={self.draws!r} not allowed; use an integer 1..{MAX_DRAWS}")
        for name in ("alpha", "confidence", "target"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value < 1:
                raise ValueError(f"{name}={value!r} not allowed; use a number strictly between 0 and 1")
        unknown = [t for t in self.tests if t not in TESTS]
        if not self.tests or unknown or len(set(self.tests)) != len(self.tests):
            raise ValueError(f"tests {unknown or list(self.tests)} not allowed; use distinct names from {list(TESTS)}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ValueError(f"seed={self.seed!r} not allowed; seeds are integers >= 0")


# ------------------------------------------------------------------------------- population
class Population(NamedTuple):
    """Per-participant summaries of a long frame; every array (P, k), levels in stats' order."""

    subjects: tuple
    levels: tuple
    counts: np.ndarray  # observations per level
    sums: np.ndarray
    sumsq: np.ndarray
    means: np.ndarray  # sums / counts: what the within-subject tests take
    ranks: np.ndarray  # the means ranked within the participant (ties averaged)
    ties: np.ndarray  # (P,) sum of t^3 - t over the participant's tied means


def population(data: pd.DataFrame, dv: str, within: str, subject: str) -> Population:
    """Summaries of the subjects with at least one `dv` value at every level of `within` (others dropped)."""
    where = "population"
    stats.require_columns(data, (dv, within, subject), where)
    frame = pd.DataFrame({"s": data[subject], "w": data[within], "y": stats._numeric(data, dv, where)}).dropna()
    levels = stats._levels(frame["w"])
    if len(levels) < 2:
        raise ValueError(f"{where}: {within!r} needs at least 2 levels, got {levels}")
    frame = frame.assign(y2=frame["y"] ** 2)
    agg = frame.groupby(["s", "w"], observed=True).agg(c=("y", "size"), s1=("y", "sum"), s2=("y2", "sum"))
    wide = agg.unstack("w").reindex(columns=levels, level="w").dropna()
    if len(wide) < MIN_N:
        raise ValueError(f"{where}: need at least {MIN_N} subjects with a value at every level of {within!r}, "
                         f"got {len(wide)}")
    counts, sums, sumsq = (wide[c].to_numpy(dtype=float) for c in ("c", "s1", "s2"))
    means = sums / counts
    ranks = sps.rankdata(means, axis=1)
    ties = np.array([float((t**3 - t).sum()) for t in (np.unique(row, return_counts=True)[1] for row in means)])
    return Population(tuple(wide.index), tuple(levels), counts, sums, sumsq, means, ranks, ties)


# ------------------------------------------------------------------- the tests, vectorised
def _zero_below(values: np.ndarray, scale: np.ndarray) -> np.ndarray:
    return np.where(values <= _RELATIVE_ZERO * np.maximum(scale, 1.0), 0.0, values)


def anova_p(pop: Population, idx: np.ndarray) -> np.ndarray:
    """(D,) p of the one-way ANOVA on every observation of each sample's participants (idx (D, n))."""
    c, s, q = (a[idx].sum(axis=1) for a in (pop.counts, pop.sums, pop.sumsq))  # (D, k)
    k, total = c.shape[1], c.sum(axis=1)
    fitted = (s**2 / c).sum(axis=1)
    between = _zero_below(fitted - s.sum(axis=1) ** 2 / total, q.sum(axis=1))
    within = _zero_below(q.sum(axis=1) - fitted, q.sum(axis=1))
    df1, df2 = k - 1, total - k
    with np.errstate(divide="ignore", invalid="ignore"):
        f = (between / df1) / (within / df2)
    p = sps.f.sf(f, df1, df2)
    p = np.where(within == 0, np.where(between > 0, 0.0, np.nan), p)  # scipy's f_oneway: inf -> 0, 0/0 -> NaN
    return np.where(df2 > 0, p, np.nan)


def friedman_p(pop: Population, idx: np.ndarray) -> np.ndarray:
    """(D,) p of Friedman's test (tie-corrected Q, chi-square with k - 1 df) on each sample."""
    n, k = idx.shape[1], pop.ranks.shape[1]
    rank_sums = pop.ranks[idx].sum(axis=1)
    denominator = n * k * (k + 1) - pop.ties[idx].sum(axis=1) / (k - 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        q = 12.0 * ((rank_sums - n * (k + 1) / 2.0) ** 2).sum(axis=1) / denominator
    return np.where(denominator > 0, sps.chi2.sf(q, k - 1), np.nan)


def rm_anova_p(pop: Population, idx: np.ndarray) -> np.ndarray:
    """(D,) Greenhouse-Geisser corrected p of the repeated-measures ANOVA on each sample."""
    x = pop.means[idx]  # (D, n, k)
    n, k = x.shape[1:]
    grand = x.mean(axis=(1, 2))
    ss_effect = n * ((x.mean(axis=1) - grand[:, None]) ** 2).sum(axis=1)
    ss_subject = k * ((x.mean(axis=2) - grand[:, None]) ** 2).sum(axis=1)
    ss_total = ((x - grand[:, None, None]) ** 2).sum(axis=(1, 2))
    ss_error = _zero_below(np.maximum(ss_total - ss_effect - ss_subject, 0.0), ss_total)
    df1, df2 = k - 1, (k - 1) * (n - 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = (ss_effect / df1) / (ss_error / df2)
        if k == 2:
            eps = np.ones(len(x))
        else:  # Greenhouse-Geisser epsilon from the covariance of orthonormal contrasts
            basis, _ = np.linalg.qr(np.column_stack([np.ones(k), np.eye(k)[:, : k - 1]]))
            y = x @ basis[:, 1:]
            y = y - y.mean(axis=1, keepdims=True)
            cov = np.einsum("dni,dnj->dij", y, y) / (n - 1)
            trace = np.einsum("dii->d", cov)
            eps = np.where(trace > 0, trace**2 / (df1 * np.einsum("dij,dji->d", cov, cov)), np.nan)
    ok = (ss_error > 0) & np.isfinite(eps)
    return np.where(ok, sps.f.sf(np.where(ok, f, 0.0), df1 * np.where(ok, eps, 1.0), df2 * np.where(ok, eps, 1.0)),
                    np.nan)


TEST_FUNCTIONS = {"anova": anova_p, "friedman": friedman_p, "rm_anova": rm_anova_p}


# ----------------------------------------------------------------------------------- power
def samples(population_size: int, n: int, draws: int, seed: int) -> Iterator[np.ndarray]:
    """The draws of n participant indices (with replacement), in chunks (rows of idx (D, n)) that fit in memory."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(n,)))
    per_chunk = max(1, _CELLS_PER_CHUNK // (n * 8))
    for start in range(0, draws, per_chunk):
        yield rng.integers(0, population_size, size=(min(per_chunk, draws - start), n))


def monte_carlo_interval(rejections, draws, confidence: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    """Clopper-Pearson interval of a binomial proportion, vectorised (exact: covers at least `confidence`)."""
    k, d = np.asarray(rejections, dtype=float), np.asarray(draws, dtype=float)
    a = (1.0 - confidence) / 2.0
    low = np.where(k > 0, sps.beta.ppf(a, np.maximum(k, 1e-300), d - k + 1), 0.0)
    high = np.where(k < d, sps.beta.isf(a, k + 1, np.maximum(d - k, 1e-300)), 1.0)
    return low, high


def bootstrap_power(data: pd.DataFrame, dv: str, within: str, subject: str,
                    options: PowerOptions = PowerOptions()) -> pd.DataFrame:
    """Power of each of options.tests for `within` on `dv`, resampling `subject`s with replacement.

    `data` is long (one row per observation; several per subject and level are fine: the one-way
    ANOVA takes every row, the within-subject tests the subject's mean per level). Returns one row per
    test and n: test, n, draws, rejections, undefined, power, ci_low, ci_high, alpha, population (the
    number of subjects resampled), population_p (the test's p on the population itself).
    """
    pop = population(data, dv, within, subject)
    everyone = np.arange(len(pop.subjects))[None, :]
    found = {}
    for n in options.ns:
        counts = np.zeros((len(options.tests), 2), dtype=int)  # rejections, undefined
        for idx in samples(len(pop.subjects), n, options.draws, options.seed):
            for j, test in enumerate(options.tests):
                p = TEST_FUNCTIONS[test](pop, idx)
                counts[j] += (int((p <= options.alpha).sum()), int(np.isnan(p).sum()))
        found[n] = counts
    rows = [{"test": test, "n": n, "draws": options.draws, "rejections": found[n][j, 0], "undefined": found[n][j, 1],
             "alpha": options.alpha, "population": len(pop.subjects),
             "population_p": float(TEST_FUNCTIONS[test](pop, everyone)[0])}
            for j, test in enumerate(options.tests) for n in options.ns]
    out = pd.DataFrame(rows)
    out["power"] = out["rejections"] / out["draws"]
    out["ci_low"], out["ci_high"] = monte_carlo_interval(out["rejections"], out["draws"], options.confidence)
    return out


def study_power(rankings: pd.DataFrame, options: PowerOptions = PowerOptions(),
                categories: Sequence[str] = CATEGORIES,
                contrasts: Sequence[MethodGrouping] = (REACTIVITY, TRANSFER_STYLE)) -> pd.DataFrame:
    """The power curves of a study's per-food rankings: each category and contrast (reactivity: Less
    vs More Reactive vs Ours; transfer style: in-mouth vs Fixed Pose), each test. Columns CURVE_COLUMNS."""
    parts = []
    for category in categories:
        for grouping in contrasts:
            frame = contrast_rankings(rankings, category, grouping).assign(rank=lambda f: f["rank"].astype(float))
            try:
                curve = bootstrap_power(frame, "rank", "group", "participant", options)
            except ValueError as e:  # e.g. a study without Fixed Pose has no transfer-style contrast
                raise ValueError(f"contrast {grouping.name!r} on {category}: {e}") from None
            parts.append(curve.assign(category=category, contrast=grouping.name))
    return pd.concat(parts, ignore_index=True)[list(CURVE_COLUMNS)]


def smallest_n(curve: pd.DataFrame, target: float = 0.8) -> pd.DataFrame:
    """Per category, contrast and test: the smallest n of the curve whose power is >= target (NaN:
    none), its power and interval, and the largest power reached (with its n)."""
    rows = []
    for (category, contrast, test), group in curve.groupby(["category", "contrast", "test"], sort=False):
        group = group.sort_values("n")
        hit = group[group["power"] >= target]
        best = group.loc[group["power"].idxmax()]
        first = hit.iloc[0] if len(hit) else None
        rows.append({"category": category, "contrast": contrast, "test": test, "target": target,
                     "n": int(first["n"]) if first is not None else np.nan,
                     "power": first["power"] if first is not None else np.nan,
                     "ci_low": first["ci_low"] if first is not None else np.nan,
                     "ci_high": first["ci_high"] if first is not None else np.nan,
                     "max_power": best["power"], "max_power_n": int(best["n"])})
    return pd.DataFrame(rows)


def sentences(curve: pd.DataFrame, target: float = 0.8) -> list[str]:
    """One sentence per category and contrast: for each test, the smallest n with power >= target."""
    found = smallest_n(curve, target)
    out = []
    for (category, contrast), group in found.groupby(["category", "contrast"], sort=False):
        grouping = CONTRASTS[contrast]
        levels = " vs ".join(label for _, label, _ in grouping.groups)
        parts = []
        for r in group.itertuples(index=False):
            if np.isnan(r.n):
                parts.append(f"{TEST_LABELS[r.test]} does not reach it within n <= {int(curve['n'].max())} "
                             f"(largest power {r.max_power:.2f}, at n = {r.max_power_n})")
            else:
                parts.append(f"{TEST_LABELS[r.test]} at n = {int(r.n)} (power {r.power:.2f}, "
                             f"{r.ci_low:.2f}-{r.ci_high:.2f})")
        out.append(f"{grouping.label} ({levels}) on {CATEGORY_LABELS[category].lower()}: {target:.0%} power with "
                   + "; ".join(parts) + ".")
    return out


# --------------------------------------------------------------------------- figure, report
TEST_STYLES = {"anova": ("#D55E00", "-"), "friedman": ("#0072B2", "--"), "rm_anova": ("#009E73", "-.")}


def power_figure(curve: pd.DataFrame, target: float = 0.8, style: FigureStyle = FigureStyle()):
    """Power against n: one panel per contrast (rows) and category (columns), one line per test with
    its Monte-Carlo interval as a band; dotted lines at the target power and at alpha."""
    contrasts = list(dict.fromkeys(curve["contrast"]))
    categories = list(dict.fromkeys(curve["category"]))
    fig, axes = figure_grid(style, len(contrasts), len(categories), sharex=True, sharey=True)
    alpha = float(curve["alpha"].iloc[0])
    for r, contrast in enumerate(contrasts):
        for c, category in enumerate(categories):
            ax = axes[r, c]
            for test, group in curve[(curve["contrast"] == contrast) & (curve["category"] == category)].groupby(
                    "test", sort=False):
                color, line = TEST_STYLES[test]
                group = group.sort_values("n")
                ax.fill_between(group["n"], group["ci_low"], group["ci_high"], color=color, alpha=0.2, linewidth=0)
                ax.plot(group["n"], group["power"], line, marker="o", markersize=2.5, color=color, linewidth=1.2,
                        label=TEST_LABELS[test][0].upper() + TEST_LABELS[test][1:])
            ax.axhline(target, color="black", linestyle=":", linewidth=0.8)
            ax.axhline(alpha, color="grey", linestyle=":", linewidth=0.8)
            ax.set_ylim(0, 1)
            ax.grid(linewidth=0.4, alpha=0.5)
            if r == 0:
                ax.set_title(CATEGORY_LABELS[category], fontsize=style.font_size + 1)
            if c == 0:
                ax.set_ylabel(f"{CONTRASTS[contrast].label}\npower", fontsize=style.font_size)
            if r == len(contrasts) - 1:
                ax.set_xlabel("participants n", fontsize=style.font_size)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside upper center", ncols=len(labels), fontsize=style.font_size, frameon=False)
    return fig


class PowerReport(NamedTuple):
    curve: pd.DataFrame
    smallest: pd.DataFrame
    sentences: list[str]
    paths: dict[str, Path]


def write_power_report(curve: pd.DataFrame, out_dir: Path | str, options: PowerOptions, study_name: str = "") -> PowerReport:
    """power.csv (the curves), power_n.csv (smallest n per test), power_curves.png/.pdf and power.md."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    smallest = smallest_n(curve, options.target)
    said = sentences(curve, options.target)
    paths = {"csv": out_dir / "power.csv", "smallest_csv": out_dir / "power_n.csv", "md": out_dir / "power.md"}
    curve.to_csv(paths["csv"], index=False)
    smallest.to_csv(paths["smallest_csv"], index=False)
    paths["png"], paths["pdf"] = save_figure(power_figure(curve, options.target), out_dir, "power_curves")
    population = int(curve["population"].iloc[0])
    lines = [f"# Power analysis{f' of `{study_name}`' if study_name else ''}", "",
             f"Population: the {population} participants of the study. For each n, {options.draws} samples of n "
             f"participants drawn with replacement; power = share of samples with p <= {options.alpha:g}, with its "
             f"{options.confidence:.0%} Monte-Carlo interval (Clopper-Pearson). Tests: "
             + ", ".join(f"`{t}` ({TEST_LABELS[t]})" for t in options.tests) + f". Seed {options.seed}.", "",
             f"## Smallest n with power >= {options.target:g}", "", *(f"- {s}" for s in said), "",
             "## Power curves", "", "![power curves](power_curves.png)", "",
             "| category | contrast | test | n | power | interval | undefined | p in the study itself |",
             "| --- | --- | --- | ---: | ---: | --- | ---: | ---: |"]
    lines += [f"| {r.category} | {r.contrast} | {r.test} | {r.n} | {r.power:.3f} | {r.ci_low:.3f}-{r.ci_high:.3f} | "
              f"{r.undefined} | {r.population_p:.2g} |" for r in curve.itertuples(index=False)]
    lines += ["", "Undefined: samples in which the test has no p (no variance); they count as not significant.",
              "", stats.ANOVA_ON_RANKS_NOTE, ""]
    paths["md"].write_text("\n".join(lines), encoding="utf-8")
    return PowerReport(curve, smallest, said, paths)
