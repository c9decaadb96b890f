"""Per-person gain tuning, the paper's future work (Sec. III-B: "the reactive constants may be tuned
to each individual's preference"), on a virtual participant.

optuna's TPE sampler searches the force gains of data/tuning.toml (entry and exit kP and kI, across
and along the mouth axis; the torque parts stay 0) within its bounds. One evaluation is a set of
real trials (each of the participant's foods, `trials_per_food` times), always on the same trial
seeds and each from the participant's initial trust, so evaluations differ only in the gains. Its
score is what the participant perceived, never the method's name, in this order:

1. safety stops (a hard failure: one stop ranks an evaluation below every evaluation without),
2. failed transfers (trials that did not end in success),
3. comfort: the mean over the trials of the participant's comfort discomfort
   (`VirtualParticipant.discomfort(obs, "comfort")`, the model that answers its questionnaire).

The scalar optuna minimises keeps that order exactly (`Score.value`). The base method's own gains
(Ours) are the first evaluation, so the best evaluation, the tuned method, is never worse than Ours
on the tuning trials.

A tuning folder (DIR):

    DIR/optuna.journal              the history (optuna's journal file storage, append-only): each
                                    evaluation's gains, score, outcomes and trial files
    DIR/trials/E007_02_tofu.mcap    evaluation 7's trial 2 (tofu), a trial file like any other
    DIR/methods.toml                [method.tuned_S], the best evaluation so far (rewritten
                                    atomically after each evaluation)

Resume: `bitelab tune` again on DIR (same participant, foods, bounds and sampler seed) continues.
The sampler is made afresh for each evaluation, seeded by (seed, evaluations done), so what it asks
depends only on the history: a resumed run evaluates the same gains as a straight run. An
evaluation a kill interrupted is evaluated again with its recorded gains; its trial files that are
complete are read back instead of run again, a damaged one is moved aside (NAME.corrupt).
"""

from __future__ import annotations

import dataclasses
import fcntl
import json
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from bitelab_data import DataFileError, data_path, load_table, require_keys
from controller.config import ControllerParams, MethodConfig
from sim.food import FoodSpec
from study.session.protocol import STREAM_HELD_OUT, STREAM_TUNING, Protocol, load_protocol, make_plan, seed_int
from study.session.questionnaire import QuestionnairePriors, VirtualParticipant, load_questionnaire_priors
from study.session.runner import TRIALS_DIR, inspect_trial_file, move_aside, observation, remove_stale_temporaries

if TYPE_CHECKING:
    import optuna

HISTORY_FILE = "optuna.journal"
METHODS_FILE = "methods.toml"
LOCK_FILE = ".tune.lock"
STUDY_NAME = "bitelab-tune"
PARTICIPANT_INDEX = 0  # the tuned participant is P01 of the study with its seed
PERCEPT_INDEX_PER_STREAM = 1000  # trial k of stream s is perceived as trial index s * 1000 + k
MAX_BUDGET = 1000
PHASES = ("entry", "exit")
GAINS = ("kP", "kI_Hz")
AXES = {"across": (0, 1), "along": (2,)}  # mouth frame: x along the lips and y up; z out of the mouth
PARAMS = tuple(f"{phase}_{gain}_{axis}" for phase in PHASES for gain in GAINS for axis in AXES)
_CONFIG_KEYS = ("base_method", "kP", "kI_Hz", "log_scale", "trials_per_food", "budget", "startup_trials")


class TuningError(DataFileError):
    """A tuning folder or input that cannot be used as it is; the message says why."""


# ------------------------------------------------------------------------------ configuration
@dataclass(frozen=True)
class Bounds:
    low: float
    high: float

    def __post_init__(self) -> None:
        if not 0 < self.low < self.high:
            raise DataFileError(f"bounds [{self.low}, {self.high}] need 0 < low < high")

    def __contains__(self, value: float) -> bool:
        return self.low <= value <= self.high


@dataclass(frozen=True)
class TuningConfig:
    """data/tuning.toml [tuning], validated."""

    base_method: str
    kP: Bounds
    kI_Hz: Bounds
    log_scale: bool
    trials_per_food: int
    budget: int
    startup_trials: int

    def __post_init__(self) -> None:
        for name, low, high in (("trials_per_food", 1, 10), ("budget", 1, MAX_BUDGET), ("startup_trials", 0, MAX_BUDGET)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                raise DataFileError(f"tuning.toml: {name}={value!r} must be an integer {low}..{high}")
        if not isinstance(self.log_scale, bool):
            raise DataFileError(f"tuning.toml: log_scale={self.log_scale!r} must be true or false")

    def bounds(self, param: str) -> Bounds:
        return self.kP if "_kP_" in param else self.kI_Hz

    def distributions(self) -> dict[str, "optuna.distributions.FloatDistribution"]:
        from optuna.distributions import FloatDistribution

        return {p: FloatDistribution(self.bounds(p).low, self.bounds(p).high, log=self.log_scale) for p in PARAMS}

    def to_dict(self) -> dict:
        return {**dataclasses.asdict(self), "kP": [self.kP.low, self.kP.high],
                "kI_Hz": [self.kI_Hz.low, self.kI_Hz.high]}


def load_tuning_config(path: Path | None = None) -> TuningConfig:
    t, where = load_table(path or data_path("tuning.toml"), "tuning")
    require_keys(t, _CONFIG_KEYS, where)
    try:
        return TuningConfig(str(t["base_method"]), Bounds(*map(float, t["kP"])), Bounds(*map(float, t["kI_Hz"])),
                            t["log_scale"], t["trials_per_food"], t["budget"], t["startup_trials"])
    except (TypeError, ValueError) as e:
        raise DataFileError(f"{where}: {e}") from None


# ---------------------------------------------------------------------------- gains <-> method
def gains_of(method: MethodConfig) -> dict[str, float]:
    """The method's force gains as search parameters; ValueError if x and y differ (not searchable)."""
    out = {}
    for phase in PHASES:
        for gain in GAINS:
            vector = getattr(method, f"{phase}_{gain}")
            for axis, idx in AXES.items():
                values = {vector[i] for i in idx}
                if len(values) != 1:
                    raise ValueError(f"method {method.name!r}: {phase}_{gain} differs between x and y ({list(vector[:2])}); "
                                     f"the tuner searches one value across the mouth axis")
                out[f"{phase}_{gain}_{axis}"] = float(vector[idx[0]])
    return out


def with_gains(base: MethodConfig, gains: Mapping[str, float], name: str, label: str) -> MethodConfig:
    """`base` with the force gains `gains` (the keys of PARAMS); torque parts 0."""
    fields = {}
    for phase in PHASES:
        for gain in GAINS:
            vector = [0.0] * 6
            for axis, idx in AXES.items():
                for i in idx:
                    vector[i] = float(gains[f"{phase}_{gain}_{axis}"])
            fields[f"{phase}_{gain}"] = tuple(vector)
    return dataclasses.replace(base, name=name, label=label, **fields)


def tuned_name(participant_seed: int) -> str:
    return f"tuned_{participant_seed}"


# -------------------------------------------------------------------------------- participant
class TrialSlot(NamedTuple):
    """One trial of an evaluation: the same food, seed and perceptual noise in every evaluation."""

    index: int
    food: str
    seed: int  # TrialSpec.seed: sensor noise, food placement, the person's draws in this trial
    percept_index: int  # the trial index the virtual participant's perceptual noise is keyed by


@dataclass(frozen=True)
class TuningParticipant:
    """Participant P01 of the study with seed `seed` (`bitelab study run --seed S`): its simulated
    person, its foods (unless given) and its questionnaire model (weights, perceptual noise)."""

    seed: int
    person_seed: int
    foods: tuple[str, ...]

    @classmethod
    def from_seed(cls, seed: int, foods: Sequence[str] | None = None, protocol: Protocol | None = None) -> "TuningParticipant":
        plan = make_plan((protocol or load_protocol()).with_participants(1), seed).participants[PARTICIPANT_INDEX]
        return cls(seed, plan.person_seed, tuple(foods) if foods else plan.foods)

    def slots(self, stream: int, trials_per_food: int) -> tuple[TrialSlot, ...]:
        """Each food `trials_per_food` times, seeds from the participant's stream (STREAM_TUNING, ...)."""
        foods = [food for food in self.foods for _ in range(trials_per_food)]
        return tuple(TrialSlot(k, food, seed_int(self.seed, PARTICIPANT_INDEX, stream, k),
                               stream * PERCEPT_INDEX_PER_STREAM + k) for k, food in enumerate(foods))

    def answerer(self, priors: QuestionnairePriors | None = None) -> VirtualParticipant:
        return VirtualParticipant(self.seed, PARTICIPANT_INDEX, priors)


def tuning_slots(participant: TuningParticipant, trials_per_food: int) -> tuple[TrialSlot, ...]:
    return participant.slots(STREAM_TUNING, trials_per_food)


def held_out_slots(participant: TuningParticipant, trials_per_food: int) -> tuple[TrialSlot, ...]:
    return participant.slots(STREAM_HELD_OUT, trials_per_food)


# --------------------------------------------------------------------------------- evaluation
class TrialRun(NamedTuple):
    slot: TrialSlot
    path: Path
    outcome: str
    experience: dict[str, float]
    ran: bool  # simulated now (False: read back from a complete file of an interrupted run)


class Score(NamedTuple):
    """One evaluation as the participant perceived it; `key` orders evaluations (lower is better)."""

    stops: int  # safety stops
    failures: int  # trials that did not end in success (stops included)
    comfort: float  # mean comfort discomfort over the trials, scale units (>= 0)
    trials: int

    @property
    def key(self) -> tuple[int, int, float]:
        return self.stops, self.failures, self.comfort

    @property
    def value(self) -> float:
        """What optuna minimises: stops * (n + 1) + failures + c / (1 + c); the order of `key`
        (failures <= n and the squashed comfort < 1), and TPE only ranks values."""
        return self.stops * (self.trials + 1) + self.failures + self.comfort / (1.0 + self.comfort)

    @property
    def successes(self) -> int:
        return self.trials - self.failures

    def describe(self) -> str:
        stops = f", {self.stops} safety stop{'s' * (self.stops != 1)}" if self.stops else ""
        return f"{self.successes}/{self.trials} bites{stops}, comfort {self.comfort:.3f}"


def score_runs(participant: TuningParticipant, runs: Sequence[TrialRun],
               priors: QuestionnairePriors | None = None) -> Score:
    """The participant's own score of a set of trials (what it perceived; no method name). A fresh
    answerer each time: a VirtualParticipant keeps what it perceived of each trial index."""
    answerer = participant.answerer(priors)
    observations = [observation({"trial_index": r.slot.percept_index, "label": "A", "food": r.slot.food,
                                 "extra": False, "outcome": r.outcome, "experience": r.experience}) for r in runs]
    comfort = float(np.mean([answerer.discomfort(o, "comfort") for o in observations]))
    return Score(sum(r.outcome == "safety_stop" for r in runs), sum(r.outcome != "success" for r in runs), comfort,
                 len(runs))


def run_slots(participant: TuningParticipant, method: MethodConfig, slots: Sequence[TrialSlot], folder: Path,
              prefix: str, *, foods: Mapping[str, FoodSpec] | None = None,
              params: ControllerParams | None = None) -> list[TrialRun]:
    """Run `method` on the participant's `slots`, each from its initial trust, writing
    folder/PREFIX_KK_FOOD.mcap; a complete file already there for the same trial is read back."""
    from study.trial.runner import TrialSpec, run_trial

    folder.mkdir(parents=True, exist_ok=True)
    recorded_method = json.loads(json.dumps(dataclasses.asdict(method)))
    runs = []
    for slot in slots:
        path = folder / f"{prefix}_{slot.index:02d}_{slot.food}.mcap"
        spec = TrialSpec(method.name, slot.food, slot.seed, participant_seed=participant.person_seed)
        status, meta = inspect_trial_file(path)
        if status == "valid":
            if meta["spec"] != dataclasses.asdict(spec) or meta["method"] != recorded_method:
                raise TuningError(f"{path} holds trial {meta['spec']} of method {meta['method']}, not the planned "
                                  f"{dataclasses.asdict(spec)} of {recorded_method}; move it out of {folder}")
            outcome = meta["outcome"]
            runs.append(TrialRun(slot, path, str(outcome["outcome"]), outcome.get("experience") or {}, False))
            continue
        if status == "corrupt":
            move_aside(path)
        # initial trust; the scene and face kept once beside the trials folder (as a study's assets/)
        result = run_trial(spec, path, methods={method.name: method}, foods=foods, params=params,
                           assets_dir=folder.parent / "assets")
        runs.append(TrialRun(slot, path, str(result.outcome.outcome), dict(result.experience), True))
    return runs


def evaluate(participant: TuningParticipant, method: MethodConfig, slots: Sequence[TrialSlot], folder: Path,
             prefix: str, priors: QuestionnairePriors | None = None, **kwargs) -> tuple[Score, list[TrialRun]]:
    """run_slots, then the participant's score of them."""
    runs = run_slots(participant, method, slots, folder, prefix, **kwargs)
    return score_runs(participant, runs, priors), runs


# ----------------------------------------------------------------------------------- the search
Objective = Callable[[int, dict[str, float]], tuple[float, dict]]  # (evaluation number, gains) -> (value, attrs)


def sampler_for(seed: int, evaluations_done: int, startup_trials: int) -> "optuna.samplers.TPESampler":
    """TPE seeded by (seed, evaluations done): what it asks depends on the history alone."""
    import optuna

    sub_seed = int(np.random.SeedSequence([seed, evaluations_done]).generate_state(1)[0])
    return optuna.samplers.TPESampler(seed=sub_seed, n_startup_trials=startup_trials, multivariate=True,
                                      constant_liar=False)


def completed(study: "optuna.Study") -> list["optuna.trial.FrozenTrial"]:
    from optuna.trial import TrialState

    return study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))


def optimise(study: "optuna.Study", objective: Objective, distributions: Mapping, *, seed: int, budget: int,
             startup_trials: int, on_evaluation: Callable[["optuna.trial.FrozenTrial"], None] | None = None) -> None:
    """Evaluate until `budget` evaluations are complete: first any a kill left running (their
    recorded gains), then the enqueued ones (the baseline), then what TPE asks for."""
    import optuna
    from optuna.trial import TrialState

    def tell(number: int, trial_id: int, params: dict[str, float]) -> None:
        value, attrs = objective(number, params)
        handle = optuna.trial.Trial(study, trial_id)
        for key, item in attrs.items():
            handle.set_user_attr(key, item)
        frozen = study.tell(number, value)
        if on_evaluation is not None:
            on_evaluation(frozen)

    for stale in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        tell(stale.number, stale._trial_id, stale.params)
    while len(completed(study)) < budget:
        study.sampler = sampler_for(seed, len(completed(study)), startup_trials)
        trial = study.ask(dict(distributions))
        tell(trial.number, trial._trial_id, trial.params)


def best(study: "optuna.Study") -> "optuna.trial.FrozenTrial":
    """The best complete evaluation (lowest value; the earliest of equals, so Ours wins ties)."""
    return min(completed(study), key=lambda t: (t.value, t.number))


def _storage(folder: Path) -> "optuna.storages.JournalStorage":
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return JournalStorage(JournalFileBackend(str(Path(folder) / HISTORY_FILE)))


def load_history(folder: Path) -> "optuna.Study":
    """The optuna study of a tuning folder, to read (its trials, their gains and scores)."""
    import optuna

    if not is_tuning_folder(folder):
        raise TuningError(f"{folder} holds no tuning run ({HISTORY_FILE} is missing)")
    return optuna.load_study(study_name=STUDY_NAME, storage=_storage(folder))


def open_history(folder: Path, config: dict, baseline: Mapping[str, float]) -> "optuna.Study":
    """The optuna study of `folder` (created with `baseline` enqueued first, or loaded); TuningError
    if it was made with another configuration."""
    import optuna

    storage = _storage(folder)
    if STUDY_NAME in {s.study_name for s in storage.get_all_studies()}:  # (loading appends nothing to the journal)
        study = optuna.load_study(study_name=STUDY_NAME, storage=storage)
    else:
        study = optuna.create_study(storage=storage, study_name=STUDY_NAME, direction="minimize")
    config = json.loads(json.dumps(config))
    if not study.trials:
        study.enqueue_trial(dict(baseline))
    stored = study.user_attrs.get("config")
    if stored is None:
        study.set_user_attr("config", config)
    elif stored != config:
        differ = sorted(k for k in set(stored) | set(config) if stored.get(k) != config.get(k))
        differ = [k for k in differ if k != "slots"] or differ  # (the slots follow from the participant)
        raise TuningError(f"{folder} holds a tuning run with other settings ({', '.join(f'{k}: {stored.get(k)!r}' for k in differ)}; "
                          f"now {', '.join(f'{k}: {config.get(k)!r}' for k in differ)}); continue it with those or "
                          f"use a new --out")
    return study


@contextmanager
def locked(folder: Path) -> Iterator[None]:
    """One tuning process per folder at a time."""
    with open(folder / LOCK_FILE, "a") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise TuningError(f"{folder} is being tuned by another process; wait for it or use a new --out") from None
        yield


def is_tuning_folder(folder: Path) -> bool:
    return (Path(folder) / HISTORY_FILE).exists()


# ------------------------------------------------------------------------------- one participant
class TuningResult(NamedTuple):
    method: MethodConfig  # the tuned method, named tuned_S
    score: Score  # its score on the tuning trials
    baseline: Score  # the base method's (Ours) on the same trials
    evaluation: int  # which evaluation it is
    evaluations: int  # complete evaluations in the history
    trials_run: int  # trials simulated by this call (0: everything was in the folder)
    methods_file: Path


def score_of(trial: "optuna.trial.FrozenTrial") -> Score:
    """The score an evaluation recorded."""
    return Score(*(trial.user_attrs[k] for k in Score._fields))


def tune(participant: TuningParticipant, folder: Path, *, budget: int | None = None, seed: int = 0,
         config: TuningConfig | None = None, methods: Mapping[str, MethodConfig] | None = None,
         on_progress: Callable[[int, Score | None, Score | None], None] | None = None) -> TuningResult:
    """Tune the participant's gains into `folder` (new, or a tuning folder of the same settings to
    continue). on_progress(evaluations done, the last one's score, the best score so far): once
    when the history is open (no last score; no best before the first evaluation), then after each."""
    from controller.config import load_controller_params, load_methods
    from sim.food import load_foods

    config = config or load_tuning_config()
    methods = methods or load_methods()
    if config.base_method not in methods:
        raise DataFileError(f"tuning.toml: base_method={config.base_method!r} is not a method; "
                            f"allowed: {', '.join(sorted(methods))}")
    base = methods[config.base_method]
    baseline = gains_of(base)
    outside = {p: v for p, v in baseline.items() if v not in config.bounds(p)}
    if outside:
        raise DataFileError(f"tuning.toml: the base method's gains {outside} lie outside the bounds "
                            f"(kP {[config.kP.low, config.kP.high]}, kI_Hz {[config.kI_Hz.low, config.kI_Hz.high]})")
    budget = config.budget if budget is None else budget
    foods, params = load_foods(), load_controller_params()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    trials_dir = folder / TRIALS_DIR
    slots = tuning_slots(participant, config.trials_per_food)
    priors = load_questionnaire_priors()
    settings = {"participant": dataclasses.asdict(participant), "sampler_seed": seed, "tuning": config.to_dict(),
                "base_method": base.to_table(), "slots": [s._asdict() for s in slots]}
    del settings["tuning"]["budget"]  # a later run may extend the budget
    ran = 0

    def objective(number: int, gains: dict[str, float]) -> tuple[float, dict]:
        nonlocal ran
        candidate = with_gains(base, gains, f"tune_{participant.seed}_e{number:03d}",
                               f"Tuning candidate {number} (participant seed {participant.seed})")
        score, runs = evaluate(participant, candidate, slots, trials_dir, f"E{number:03d}", priors,
                               foods=foods, params=params)
        ran += sum(r.ran for r in runs)
        attrs = {**score._asdict(), "outcomes": [str(r.outcome) for r in runs],
                 "files": [str(r.path.relative_to(folder)) for r in runs]}
        return score.value, attrs

    with locked(folder):
        remove_stale_temporaries(folder, trials_dir)
        study = open_history(folder, settings, baseline)

        def after(frozen) -> None:
            write_methods_file(folder, participant, base, study)
            if on_progress is not None:
                on_progress(len(completed(study)), score_of(frozen), score_of(best(study)))

        if on_progress is not None:
            done = completed(study)
            on_progress(len(done), None, score_of(best(study)) if done else None)
        optimise(study, objective, config.distributions(), seed=seed, budget=budget,
                 startup_trials=config.startup_trials, on_evaluation=after)
        path = write_methods_file(folder, participant, base, study)
    top = best(study)
    first = min(completed(study), key=lambda t: t.number)
    return TuningResult(tuned_method(participant, base, top.params), score_of(top), score_of(first), top.number,
                        len(completed(study)), ran, path)


def tuned_method(participant: TuningParticipant, base: MethodConfig, gains: Mapping[str, float]) -> MethodConfig:
    return with_gains(base, gains, tuned_name(participant.seed), f"Tuned (participant seed {participant.seed})")


def write_methods_file(folder: Path, participant: TuningParticipant, base: MethodConfig, study: "optuna.Study") -> Path:
    """folder/methods.toml: [method.tuned_S], the best evaluation so far, with where it came from."""
    import tomli_w

    top, evaluations = best(study), completed(study)
    baseline = min(evaluations, key=lambda t: t.number)
    method = tuned_method(participant, base, top.params)
    header = (f"# {method.label}: bitelab tune --participant-seed {participant.seed} (foods "
              f"{', '.join(participant.foods)}), the best of {len(evaluations)} evaluations in {HISTORY_FILE} beside "
              f"this file:\n# evaluation {top.number} ({score_of(top).describe()}; the baseline, the gains of {base.name}, "
              f"evaluation {baseline.number}: {score_of(baseline).describe()}),\n# its trials in {TRIALS_DIR}/"
              f"E{top.number:03d}_*.mcap. Comfort: the participant's mean comfort discomfort (lower is better).\n"
              f"# Use it with `bitelab trial --methods FILE --method {method.name}` or "
              f"`bitelab study run --methods FILE`.\n")
    body = tomli_w.dumps({"method": {method.name: method.to_table()}})
    path = folder / METHODS_FILE
    tmp = path.with_name(f".{path.name}.partial")
    tmp.write_text(header + body)
    os.replace(tmp, path)
    return path

