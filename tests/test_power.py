"""analysis.power: the vectorised tests are analysis.stats' own (so test_stats' golden values hold for
them), and the power they give has known answers: a paired t-test's and a one-way ANOVA's power
from statsmodels, and alpha when there is no effect, within the Monte-Carlo interval."""

from __future__ import annotations

import json
import re

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps
from test_stats import ANIMALS, BUSHTUCKER, PLANT_GROWTH, ROUNDING_METHODS, ROUNDING_TIMES, long_frame

from analysis import power, stats, tables

KNOWN_NS = (4, 8, 16, 32)
KNOWN_DRAWS = 20_000  # Monte-Carlo half-width ~0.007 at power 0.5


def synthetic_rankings(participants: int = 24, seed: int = 1, effect=(1.0, 0.5, 0.0, -0.5, 0.2)) -> pd.DataFrame:
    """Per-food rankings of the 5 methods (3 foods, 3 categories) from a participant preference plus noise."""
    rng = np.random.default_rng(seed)
    rows = []
    for p in range(participants):
        preference = rng.normal(size=5) + np.asarray(effect)
        for food in ("strawberry", "tofu", "carrot"):
            for category in tables.CATEGORIES:
                ranks = np.argsort(np.argsort(preference + rng.normal(size=5))) + 1
                rows += [{"participant": f"P{p:02d}", "food": food, "scope": "food", "category": category,
                          "method": m, "rank": int(r)} for m, r in zip(tables.METHODS, ranks)]
    return pd.DataFrame(rows)


def within(contrast: pd.DataFrame) -> tuple[pd.Series, pd.Series]:
    means = contrast.groupby(["participant", "group"], observed=True)["rank"].mean().reset_index()
    return (stats.friedman(means, "rank", "group", "participant").iloc[0],
            stats.rm_anova(means, "rank", "group", "participant").iloc[0])


# ------------------------------------------------------------- the tests are analysis.stats'
@pytest.mark.parametrize("grouping", [tables.REACTIVITY, tables.TRANSFER_STYLE], ids=lambda g: g.name)
def test_every_sample_gets_the_p_of_analysis_stats(grouping):
    frame = tables.contrast_rankings(synthetic_rankings(), "comfort", grouping)
    pop = power.population(frame, "rank", "group", "participant")
    idx = np.random.default_rng(0).integers(0, len(pop.subjects), (40, 6))
    got = {test: f(pop, idx) for test, f in power.TEST_FUNCTIONS.items()}
    for d, row in enumerate(idx):  # the sample as a study of its own: a participant drawn twice is two subjects
        drawn = pd.concat([frame[frame["participant"] == pop.subjects[i]].assign(participant=f"S{j}")
                           for j, i in enumerate(row)])
        fr, rm = within(drawn)
        expected = {"anova": stats.one_way_anova(drawn, "rank", "group").iloc[0]["p"], "friedman": fr["p"],
                    "rm_anova": rm["p_GG"]}
        for test, p in expected.items():
            assert got[test][d] == pytest.approx(p, rel=1e-9, abs=1e-15, nan_ok=True), (test, d)


def test_the_population_itself_reproduces_test_stats_golden_values():
    everyone = lambda pop: np.arange(len(pop.subjects))[None, :]  # noqa: E731
    # Friedman: R's friedman.test(RoundingTimes), p = 0.003805
    pop = power.population(long_frame(ROUNDING_TIMES, ROUNDING_METHODS), "y", "level", "subject")
    assert power.friedman_p(pop, everyone(pop))[0] == pytest.approx(0.003805, abs=5e-7)
    # RM-ANOVA, Greenhouse-Geisser: Field's Bushtucker data, JASP p = 0.06258412
    pop = power.population(long_frame(BUSHTUCKER, ANIMALS), "y", "level", "subject")
    assert power.rm_anova_p(pop, everyone(pop))[0] == pytest.approx(0.06258412, abs=5e-9)
    # two levels: no correction, JASP p = 0.002023283
    pop = power.population(long_frame([r[:2] for r in BUSHTUCKER], ANIMALS[:2]), "y", "level", "subject")
    assert power.rm_anova_p(pop, everyone(pop))[0] == pytest.approx(0.002023283, abs=5e-10)
    # one-way ANOVA: R's PlantGrowth, p = 0.01591 (plant i of each group as "subject" i: every row counts)
    plants = np.column_stack([PLANT_GROWTH[g] for g in ("ctrl", "trt1", "trt2")])
    pop = power.population(long_frame(plants, ("ctrl", "trt1", "trt2")), "y", "level", "subject")
    assert power.anova_p(pop, everyone(pop))[0] == pytest.approx(0.01591, abs=5e-6)


def test_study_power_on_the_whole_population_gives_the_report_tables_p():
    rankings = synthetic_rankings(participants=12)
    curve = power.study_power(rankings, power.PowerOptions(ns=(4,), draws=10))
    anova = tables.anova_table(rankings).data
    within_table = tables.within_subject_table(rankings).data
    for r in curve.itertuples(index=False):
        if r.test == "anova":
            expected = anova[(anova["category"] == r.category) & (anova["variable"] == r.contrast)]["p"].item()
        else:
            row = within_table[(within_table["measure"] == r.category) & (within_table["comparison"] == r.contrast)
                               & (within_table["test"] == r.test)]
            expected = row["p" if r.test == "friedman" else "p_GG"].item()
        assert r.population_p == pytest.approx(expected, rel=1e-9), (r.category, r.contrast, r.test)
        assert r.population == 12


# --------------------------------------------------------------------------- known answers
def assert_within_interval(curve: pd.DataFrame, expected: dict[int, float]) -> None:
    for r in curve.itertuples(index=False):
        assert r.ci_low <= expected[r.n] <= r.ci_high, f"n={r.n}: power {r.power:.4f} [{r.ci_low:.4f}, " \
                                                       f"{r.ci_high:.4f}], expected {expected[r.n]:.4f}"


def paired_population(d: float, size: int = 20_000, seed: int = 5) -> tuple[pd.DataFrame, float]:
    """Two levels per subject whose differences are normal with standardised mean d; and the population's own d."""
    rng = np.random.default_rng(seed)
    base = rng.normal(size=size)
    diff = rng.normal(d, 1.0, size)
    frame = long_frame(np.column_stack([base, base + diff]), ("a", "b"))
    return frame, float(diff.mean() / diff.std())  # resampling draws from the population: its moments, ddof 0


@pytest.mark.parametrize("d", [0.5, 1.0])
def test_rm_anova_with_two_levels_has_the_power_of_statsmodels_paired_t_test(d):
    TTestPower = pytest.importorskip("statsmodels.stats.power").TTestPower
    frame, d_population = paired_population(d)
    options = power.PowerOptions(ns=KNOWN_NS, draws=KNOWN_DRAWS, tests=("rm_anova",), seed=11)
    curve = power.bootstrap_power(frame, "y", "level", "subject", options)
    assert_within_interval(curve, {n: TTestPower().power(effect_size=d_population, nobs=n, alpha=0.05) for n in KNOWN_NS})
    assert (curve["undefined"] == 0).all()


def test_one_way_anova_has_the_power_of_statsmodels_f_test():
    FTestAnovaPower = pytest.importorskip("statsmodels.stats.power").FTestAnovaPower
    rng = np.random.default_rng(6)
    means = np.array([0.0, 0.4, 0.8])
    x = rng.normal(size=(20_000, 3)) + means  # independent observations: the one-way ANOVA's own model
    f_population = float(np.sqrt(((x.mean(axis=0) - x.mean()) ** 2).mean()) / np.sqrt(((x - x.mean(axis=0)) ** 2).mean()))
    options = power.PowerOptions(ns=KNOWN_NS, draws=KNOWN_DRAWS, tests=("anova",), seed=12)
    curve = power.bootstrap_power(long_frame(x, ("a", "b", "c")), "y", "level", "subject", options)
    assert_within_interval(curve, {n: FTestAnovaPower().power(effect_size=f_population, nobs=3 * n, alpha=0.05,
                                                              k_groups=3) for n in KNOWN_NS})


def null_population(levels: int, subject_sd: float, seed: int) -> pd.DataFrame:
    """20000 subjects, `levels` normal values each (plus a subject effect), level means made exactly equal."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(20_000, levels)) + subject_sd * rng.normal(size=(20_000, 1))
    x -= x.mean(axis=0) - x.mean()
    return long_frame(x, tuple("abcde"[:levels]))


@pytest.mark.parametrize("alpha", [0.05, 0.01])
def test_no_effect_gives_power_alpha(alpha):
    options = dict(ns=KNOWN_NS, draws=KNOWN_DRAWS, alpha=alpha)
    # the paired t-test (RM-ANOVA, two levels) and the one-way ANOVA on independent rows are exact under H0
    paired = power.bootstrap_power(null_population(2, 1.0, 7), "y", "level", "subject",
                                   power.PowerOptions(**options, tests=("rm_anova",), seed=13))
    assert_within_interval(paired, dict.fromkeys(KNOWN_NS, alpha))
    between = power.bootstrap_power(null_population(3, 0.0, 8), "y", "level", "subject",
                                    power.PowerOptions(**options, tests=("anova",), seed=14))
    assert_within_interval(between, dict.fromkeys(KNOWN_NS, alpha))
    # Greenhouse-Geisser with three levels under sphericity is conservative (its epsilon is biased low at small n)
    corrected = power.bootstrap_power(null_population(3, 1.0, 9), "y", "level", "subject",
                                      power.PowerOptions(**options, tests=("rm_anova",), seed=15))
    assert (corrected["ci_low"] <= alpha).all()
    assert corrected["power"].iloc[0] < corrected["power"].iloc[-1]  # ... less so as n grows


def test_the_papers_anova_on_ranks_rejects_too_often_without_an_effect():
    """Participants who keep their own preferences across foods, no method better on average: the
    within-subject tests stay near alpha, the one-way ANOVA on every ranking does not (pseudo-replication)."""
    rankings = synthetic_rankings(participants=1000, seed=2, effect=(0.0,) * 5)
    curve = power.study_power(rankings, power.PowerOptions(ns=(11,), draws=2000), categories=("comfort",),
                              contrasts=(tables.REACTIVITY,)).set_index("test")
    assert curve.loc["anova", "ci_low"] > 3 * 0.05
    assert curve.loc["friedman", "ci_high"] < 0.08 and curve.loc["rm_anova", "ci_high"] < 0.08


def test_friedman_power_equals_sampling_from_the_model_itself():
    """No closed form: the resampled power against fresh draws from the generating model (scipy's test)."""
    rng = np.random.default_rng(8)
    shift = np.array([0.0, 0.3, 0.6])
    model = lambda size: rng.normal(size=(size, 3)) + rng.normal(size=(size, 1)) + shift  # noqa: E731
    n, draws = 12, 2000
    options = power.PowerOptions(ns=(n,), draws=draws, tests=("friedman",), seed=15)
    resampled = power.bootstrap_power(long_frame(model(20_000), ("a", "b", "c")), "y", "level", "subject",
                                      options).iloc[0]
    direct = sum(sps.friedmanchisquare(*model(n).T).pvalue <= 0.05 for _ in range(draws))
    low, high = power.monte_carlo_interval(direct, draws)
    assert low <= resampled["power"] <= high and resampled["ci_low"] <= direct / draws <= resampled["ci_high"]


def test_monte_carlo_interval_is_clopper_pearson():
    for k, n in ((0, 50), (3, 50), (25, 50), (50, 50), (1000, 2000)):
        ref = sps.binomtest(k, n).proportion_ci(0.95, method="exact")
        low, high = power.monte_carlo_interval(k, n, 0.95)
        assert (float(low), float(high)) == (pytest.approx(ref.low, abs=1e-12), pytest.approx(ref.high, abs=1e-12))


# --------------------------------------------------------------------------- report, input
def test_smallest_n_and_sentences_name_each_contrast(tmp_path):
    rankings = synthetic_rankings()
    options = power.PowerOptions(ns=(4, 8, 16), draws=300)
    report = power.write_power_report(power.study_power(rankings, options), tmp_path, options, "synthetic")
    assert all(p.exists() for p in report.paths.values())
    curve = pd.read_csv(report.paths["csv"])
    assert list(curve.columns) == list(power.CURVE_COLUMNS)
    assert len(curve) == 3 * 2 * 3 * 3  # categories x contrasts x tests x n
    assert len(report.sentences) == 3 * 2
    for r in report.smallest.itertuples(index=False):
        group = curve[(curve["category"] == r.category) & (curve["contrast"] == r.contrast) & (curve["test"] == r.test)]
        reached = group[group["power"] >= 0.8]["n"]
        assert (np.isnan(r.n) and reached.empty) or r.n == reached.min()
    assert report.sentences[0].startswith("Reactivity (Less Reactive vs More Reactive vs Ours) on safety: 80% power")
    assert "power_curves.png" in report.paths["md"].read_text()


def test_the_same_seed_gives_the_same_curve():
    rankings = synthetic_rankings(participants=8)
    curve = lambda seed: power.study_power(rankings, power.PowerOptions(ns=(4, 6), draws=200, seed=seed),  # noqa: E731
                                           categories=("comfort",))
    first = curve(3)
    pd.testing.assert_frame_equal(first, curve(3))
    assert not first["rejections"].equals(curve(4)["rejections"])


@pytest.mark.parametrize("kwargs, named", [
    ({"ns": (4, 10_000)}, "10000"), ({"ns": (1,)}, r"\[1\]"), ({"ns": ()}, r"\[\]"), ({"ns": (4, 4)}, "repeat"),
    ({"draws": 0}, "draws=0"), ({"alpha": 1.5}, "alpha=1.5"), ({"tests": ("anova", "t_test")}, "t_test"),
    ({"seed": -1}, "seed=-1"), ({"confidence": 0}, "confidence=0"),
])
def test_bad_options_name_the_value(kwargs, named):
    with pytest.raises(ValueError, match=named):
        power.PowerOptions(**kwargs)


def test_a_contrast_the_study_cannot_make_is_named():
    rankings = synthetic_rankings(participants=4)
    no_fixed_pose = rankings[rankings["method"] != "fixed_pose"]
    with pytest.raises(ValueError, match="contrast 'transfer_style' on safety.*at least 2 levels"):
        power.study_power(no_fixed_pose, power.PowerOptions(ns=(4,), draws=10))


def test_a_population_needs_two_complete_subjects():
    frame = long_frame([[1.0, 2.0], [2.0, np.nan]], ("a", "b"))
    with pytest.raises(ValueError, match="at least 2 subjects"):
        power.population(frame, "y", "level", "subject")


# ----------------------------------------------------------------------------- bitelab power
def fake_study(root, participants: int, finished: bool = True, seed: int = 0):
    """A study folder whose sessions hold the paper's plan and rankings (Ours preferred) but no trial files:
    what `bitelab power` reads, without simulating a trial."""
    from study.session.protocol import PlannedTrial, load_protocol
    from study.session.runner import JOURNAL_FILE, answer_record, create_study, trial_record, write_session_mcap

    study = create_study(root, load_protocol().with_participants(participants), seed)
    rng = np.random.default_rng(seed)
    preference = {"ours": -1.0, "less_reactive": -0.3, "human_oracle": 0.0, "more_reactive": 0.3, "fixed_pose": 1.0}
    for p in study.plan.participants:
        steps = p.steps if finished or p.index > 0 else p.steps[:4]
        records, t = [], 0.0
        for step in steps:
            if isinstance(step, PlannedTrial):
                records.append(trial_record(p, step, outcome="success", cause="", duration_s=1.0, experience={},
                                            session_t_s=t))
                t += 1.0
                continue
            for q in step.questions:
                if q.kind == "ranking":
                    score = {lab: preference[p.method_of[lab]] + rng.normal() for lab in p.sorted_labels}
                    value = {lab: i + 1 for i, lab in enumerate(sorted(score, key=score.get))}
                else:
                    value = int(rng.integers(1, 6))
                records.append(answer_record(p, q, value, t))
        write_session_mcap(root / p.participant / "session.mcap", study, p, records, None)
        (root / p.participant / JOURNAL_FILE).write_bytes(b"".join(json.dumps(r, sort_keys=True).encode() + b"\n"
                                                                   for r in records))  # as Journal.append writes
    return root


@pytest.fixture(scope="module")
def finished_study(tmp_path_factory):
    return fake_study(tmp_path_factory.mktemp("power") / "study", 6)


def run_power(*args):
    from typer.testing import CliRunner

    from study.cli import app

    return CliRunner().invoke(app, ["power", *map(str, args)], env={"COLUMNS": "300"})


def test_bitelab_power_writes_the_report(finished_study, tmp_path):
    out = tmp_path / "power"
    result = run_power(finished_study, "--n", "4,8", "--draws", "200", "--out", out)
    assert result.exit_code == 0, result.output
    assert "Reactivity (Less Reactive vs More Reactive vs Ours) on comfort: 80% power with" in result.output
    curve = pd.read_csv(out / "power.csv")
    assert set(curve["n"]) == {4, 8} and set(curve["population"]) == {6} and (curve["draws"] == 200).all()
    assert {"power_n.csv", "power_curves.png", "power_curves.pdf", "power.md"} <= {p.name for p in out.iterdir()}


@pytest.mark.parametrize("args, named", [
    (("--n", "4,x"), "'x' is not an integer"), (("--n", "4,10000"), "10000"), (("--n", "1"), r"\[1\]"),
    (("--tests", "anova,t_test"), "'t_test' is not known"), (("--contrasts", "speed"), "'speed' is not known"),
    (("--draws", "0"), "draws=0"), (("--alpha", "1.5"), "alpha=1.5"), (("--n", "4,,8"), "empty item"),
])
def test_bitelab_power_bad_input_exits_2_naming_the_value(finished_study, tmp_path, args, named):
    result = run_power(finished_study, "--out", tmp_path / "out", *args)
    assert result.exit_code == 2, result.output
    assert re.search(named, " ".join(result.output.split())), result.output
    assert not (tmp_path / "out").exists()


def test_bitelab_power_refuses_an_empty_or_unfinished_study(tmp_path):
    (tmp_path / "empty").mkdir()
    result = run_power(tmp_path / "empty", "--out", tmp_path / "out")
    assert result.exit_code == 2 and "holds no participant session" in result.output
    unfinished = fake_study(tmp_path / "unfinished", 3, finished=False)
    result = run_power(unfinished, "--out", tmp_path / "out")
    assert result.exit_code == 2 and "P01" in result.output and "study resume" in result.output, result.output
    assert not (tmp_path / "out").exists()
