"""The study's protocol (data/study.toml) and its plan: which foods each participant gets, which
methods feed them in which order, under which anonymous labels, with which seeds, and when the
questionnaires come.

Every random draw comes from the study seed through numpy's SeedSequence, keyed by
(participant index, stream, ...) so that any participant's plan, person, trial seeds and answers
are the same however many processes run the study and wherever it was resumed:

    SeedSequence(study_seed, spawn_key=(i, STREAM_PLAN))            foods, labels, orders, extras
    SeedSequence(population, spawn_key=(i, STREAM_PERSON))          the simulated person (PersonParams)
    SeedSequence(study_seed, spawn_key=(i, STREAM_TRIAL, k))        trial k's seed (TrialSpec.seed)
    SeedSequence(population, spawn_key=(i, STREAM_TRAITS))          the virtual participant's weights
    SeedSequence(study_seed, spawn_key=(i, STREAM_PERCEPT, k))      its perceptual noise on trial k
    SeedSequence(study_seed, spawn_key=(i, STREAM_JUDGEMENT, b))    its judgement noise, questionnaire b
    SeedSequence(study_seed)                                        study level: Latin-square conditions

`population` is the protocol's `population_seed` when it sets one, else the study seed: two studies
with the same population seed feed the same people (participant i is the same person, with the same
questionnaire weights, in both), with their own plans, trial seeds and noise; without it each
study draws its own people.

Participant i's tuning (`bitelab tune`, study/session/tuning.py) and its held-out check draw from streams
of their own, and its virtual participant perceives trial k of them as trial index
stream * 1000 + k (a study's trials are numbered from 1, well below that):

    SeedSequence(study_seed, spawn_key=(i, STREAM_TUNING, k))       tuning trial k's seed
    SeedSequence(study_seed, spawn_key=(i, STREAM_HELD_OUT, k))     held-out trial k's seed

Structure of one participant's session: for each of its foods, `repetitions` passes through all
methods (each pass a fresh random order, or the participant's Latin-square row), then the food's
questionnaire (rankings); after the last food, the extra trials (each method
`extra_trials_per_method` times, random order, each on a food drawn from the participant's foods);
then the final questionnaire (final rankings and one head-movement rating per method).
"""

from __future__ import annotations

import dataclasses
import re
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any

import numpy as np

from bitelab_data import DataFileError, data_path, load_toml, require_keys

ORDERS = ("random", "latin_square")
class Category(StrEnum):
    """What a ranking question asks about (the paper's three)."""

    SAFETY = "safety"
    COMFORT = "comfort"
    OVERALL = "overall"


CATEGORIES = tuple(c.value for c in Category)
HEAD_MOVEMENT = "head_movement"
HEAD_MOVEMENT_SCALE = (1, 5)  # 1: had to move the head more ... 5: less (the paper's appendix)
MAX_PARTICIPANTS = 9999
MAX_REPETITIONS = 10
MAX_EXTRA_TRIALS = 10
LABELS = "ABCDEFGHJKLMNPQRSTUVWXYZ"  # anonymous condition labels (no I, O: they read as 1, 0)

STREAM_PLAN, STREAM_PERSON, STREAM_TRIAL, STREAM_TRAITS, STREAM_PERCEPT, STREAM_JUDGEMENT, STREAM_TUNING, \
    STREAM_HELD_OUT = range(8)

_STUDY_KEYS = ("participants", "foods_per_participant", "repetitions", "extra_trials_per_method", "methods",
               "foods", "order")
_QUESTIONNAIRE_KEYS = ("food_categories", "final_categories", "head_movement")
PARTICIPANT_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,31}")
PARTICIPANT_ID_RULE = "1-32 characters: letters, digits, '_' or '-', starting with a letter or digit"


class ProtocolError(DataFileError):
    """A protocol value, participant id or plan request outside what is allowed."""


# --------------------------------------------------------------------------------- protocol
@dataclass(frozen=True)
class Protocol:
    """A validated study protocol. `methods` and `foods` are resolved (never empty)."""

    participants: int
    foods_per_participant: int
    repetitions: int
    extra_trials_per_method: int
    methods: tuple[str, ...]
    foods: tuple[str, ...]
    order: str
    food_categories: tuple[str, ...] = CATEGORIES
    final_categories: tuple[str, ...] = ("overall",)
    head_movement: bool = True
    population_seed: int | None = None  # who the participants are (see the module doc); None: the study seed

    def __post_init__(self) -> None:
        _int_in(self.participants, "participants", 1, MAX_PARTICIPANTS)
        if self.population_seed is not None:
            _int_in(self.population_seed, "population_seed", 0, 2**63 - 1)
        _int_in(self.repetitions, "repetitions", 1, MAX_REPETITIONS)
        _int_in(self.extra_trials_per_method, "extra_trials_per_method", 0, MAX_EXTRA_TRIALS)
        for name in ("methods", "foods"):
            values = getattr(self, name)
            if not values:
                raise ProtocolError(f"{name} is empty; list at least one")
            dup = sorted({v for v in values if values.count(v) > 1})
            if dup:
                raise ProtocolError(f"{name} lists {dup} more than once")
        if len(self.methods) > len(LABELS):
            raise ProtocolError(f"methods: {len(self.methods)} methods; at most {len(LABELS)} can be labelled")
        _int_in(self.foods_per_participant, "foods_per_participant", 1, len(self.foods))
        if self.order not in ORDERS:
            raise ProtocolError(f"order={self.order!r} is not allowed; use one of {list(ORDERS)}")
        for name in ("food_categories", "final_categories"):
            values = getattr(self, name)
            bad = [v for v in values if v not in CATEGORIES]
            if bad or len(set(values)) != len(values):
                raise ProtocolError(f"{name}={list(values)}: use distinct values from {list(CATEGORIES)}")
        if not isinstance(self.head_movement, bool):
            raise ProtocolError(f"head_movement={self.head_movement!r} must be true or false")

    @property
    def trials_per_participant(self) -> int:
        n = len(self.methods)
        return n * (self.repetitions * self.foods_per_participant + self.extra_trials_per_method)

    def with_participants(self, n: int) -> "Protocol":
        return dataclasses.replace(self, participants=n)

    def to_tables(self) -> dict[str, dict[str, Any]]:
        """The protocol as the [study] and [questionnaire] tables of a study.toml."""
        population = {} if self.population_seed is None else {"population_seed": self.population_seed}
        return {
            "study": {"participants": self.participants, "foods_per_participant": self.foods_per_participant,
                      "repetitions": self.repetitions, "extra_trials_per_method": self.extra_trials_per_method,
                      "methods": list(self.methods), "foods": list(self.foods), "order": self.order, **population},
            "questionnaire": {"food_categories": list(self.food_categories),
                              "final_categories": list(self.final_categories),
                              "head_movement": self.head_movement},
        }


def _int_in(value: Any, name: str, low: int, high: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ProtocolError(f"{name}={value!r} is not allowed; use an integer {low}..{high}")


def _names(value: Any, name: str, allowed: Sequence[str]) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ProtocolError(f"{name}={value!r} must be a list of names")
    unknown = [v for v in value if v not in allowed]
    if unknown:
        raise ProtocolError(f"{name}: {unknown} not known; allowed: {list(allowed)}")
    return tuple(value) if value else tuple(allowed)


def protocol_from_tables(tables: dict[str, Any], *, methods_available: Sequence[str],
                         foods_available: Sequence[str], where: str = "protocol") -> Protocol:
    """Validate the [study] and [questionnaire] tables; empty method/food lists mean all available."""
    study = tables.get("study")
    if not isinstance(study, dict):
        raise ProtocolError(f"{where}: needs a [study] table with {list(_STUDY_KEYS)}")
    questionnaire = tables.get("questionnaire", {})
    if not isinstance(questionnaire, dict):
        raise ProtocolError(f"{where}: [questionnaire] must be a table with {list(_QUESTIONNAIRE_KEYS)}")
    try:
        study = {"population_seed": None, **study}  # optional: absent, the study seed draws the participants
        require_keys(study, (*_STUDY_KEYS, "population_seed"), f"{where}: [study]")
        q = {"food_categories": list(CATEGORIES), "final_categories": ["overall"], "head_movement": True,
             **questionnaire}
        require_keys(q, _QUESTIONNAIRE_KEYS, f"{where}: [questionnaire]")
        for key in ("food_categories", "final_categories"):
            if not isinstance(q[key], list):
                raise ProtocolError(f"{key}={q[key]!r} must be a list of names from {list(CATEGORIES)}")
        return Protocol(
            participants=study["participants"], foods_per_participant=study["foods_per_participant"],
            repetitions=study["repetitions"], extra_trials_per_method=study["extra_trials_per_method"],
            methods=_names(study["methods"], "methods", methods_available),
            foods=_names(study["foods"], "foods", foods_available), order=study["order"],
            food_categories=tuple(q["food_categories"]), final_categories=tuple(q["final_categories"]),
            head_movement=q["head_movement"], population_seed=study["population_seed"])
    except DataFileError as e:
        msg = str(e)
        raise ProtocolError(msg if msg.startswith(where) else f"{where}: {msg}") from None


def load_protocol(path: Path | str | None = None, *, methods_available: Sequence[str] | None = None,
                  foods_available: Sequence[str] | None = None) -> Protocol:
    """data/study.toml (or `path`), validated against the methods and foods that exist."""
    path = Path(path) if path is not None else data_path("study.toml")
    if methods_available is None:
        from controller.config import load_methods

        methods_available = list(load_methods())
    if foods_available is None:
        from sim.food import load_foods

        foods_available = list(load_foods())
    return protocol_from_tables(load_toml(path), methods_available=methods_available,
                                foods_available=foods_available, where=str(path))


# --------------------------------------------------------------------------- participant ids
def check_participant_id(pid: str) -> str:
    """A participant id names a folder inside the study: no separators, dots or escapes."""
    if not isinstance(pid, str) or not PARTICIPANT_ID.fullmatch(pid):
        raise ProtocolError(f"participant id {pid!r} is not allowed; use {PARTICIPANT_ID_RULE}")
    return pid


def default_participant_ids(n: int) -> tuple[str, ...]:
    """P01, P02, ... (three digits from 100 participants on)."""
    width = max(2, len(str(n)))
    return tuple(f"P{i:0{width}d}" for i in range(1, n + 1))


def check_participant_ids(ids: Sequence[str], n: int) -> tuple[str, ...]:
    ids = tuple(ids)
    for pid in ids:
        check_participant_id(pid)
    if len(ids) != n:
        raise ProtocolError(f"{len(ids)} participant ids {list(ids)} given for {n} participants; give exactly {n}")
    folded = Counter(p.lower() for p in ids)
    dup = sorted({p for p in ids if folded[p.lower()] > 1})
    if dup:
        raise ProtocolError(f"participant ids {dup} are not distinct (ids are compared ignoring case)")
    return ids


# ------------------------------------------------------------------------------ Latin square
def balanced_latin_square(n: int) -> tuple[tuple[int, ...], ...]:
    """Rows of a balanced Latin square (Williams 1949) over conditions 0..n-1.

    Every condition appears once per row and equally often at every position, and every ordered
    pair of different conditions is adjacent equally often (once for even n; n rows). For odd n
    the square needs its mirror image too: 2n rows, each ordered pair adjacent twice.
    """
    if n < 1:
        raise ValueError(f"n={n} must be >= 1")
    first, low, high = [], 0, n - 1
    for i in range(n):
        if i < 2 or i % 2 == 1:
            first.append(low)
            low += 1
        else:
            first.append(high)
            high -= 1
    rows_n = n if n % 2 == 0 else 2 * n
    rows = []
    for r in range(rows_n):
        row = [(c + r) % n for c in first]
        if n % 2 == 1 and r % 2 == 1:
            row.reverse()
        rows.append(tuple(row))
    return tuple(rows)


# -------------------------------------------------------------------------------------- plan
@dataclass(frozen=True)
class PlannedTrial:
    index: int  # 1-based position in the participant's session
    method: str
    label: str  # what the participant knows the method as
    food: str
    repetition: int  # 1..repetitions (extras: 1..extra_trials_per_method)
    extra: bool  # kept out of success rates
    seed: int  # TrialSpec.seed

    @property
    def file_name(self) -> str:
        return f"T{self.index:03d}_{self.method}_{self.food}{'_extra' if self.extra else ''}.mcap"


@dataclass(frozen=True)
class Question:
    key: str  # unique within a participant: "food:tofu:safety", "final:overall", "final:head_movement:B"
    kind: str  # "ranking" (all labels, 1 best .. n worst) or "rating" (one label, HEAD_MOVEMENT_SCALE)
    scope: str  # "food" (after a food) or "final" (at the end)
    food: str | None
    category: str  # safety, comfort, overall, or head_movement
    label: str | None = None  # the condition a rating is about


@dataclass(frozen=True)
class Questionnaire:
    key: str  # "food:tofu" or "final"
    index: int  # 0-based among the participant's questionnaires (judgement-noise stream)
    scope: str
    food: str | None
    questions: tuple[Question, ...]


Step = PlannedTrial | Questionnaire


@dataclass(frozen=True)
class ParticipantPlan:
    participant: str
    index: int  # 0-based position in the study (seed streams)
    person_seed: int  # TrialSpec.participant_seed: the simulated person
    foods: tuple[str, ...]
    labels: tuple[tuple[str, str], ...]  # (method, label) in the protocol's method order
    latin_row: int | None
    steps: tuple[Step, ...]
    population_seed: int | None = None  # the protocol's; None: the person and traits come from the study seed

    @property
    def trials(self) -> tuple[PlannedTrial, ...]:
        return tuple(s for s in self.steps if isinstance(s, PlannedTrial))

    @property
    def questionnaires(self) -> tuple[Questionnaire, ...]:
        return tuple(s for s in self.steps if isinstance(s, Questionnaire))

    @property
    def method_of(self) -> dict[str, str]:
        return {label: method for method, label in self.labels}

    @property
    def sorted_labels(self) -> tuple[str, ...]:
        return tuple(sorted(label for _, label in self.labels))

    def to_dict(self) -> dict[str, Any]:
        steps = []
        for s in self.steps:
            if isinstance(s, PlannedTrial):
                steps.append({"step": "trial", **dataclasses.asdict(s), "file": f"trials/{s.file_name}"})
            else:
                steps.append({"step": "questionnaire", "key": s.key, "index": s.index, "scope": s.scope,
                              "food": s.food, "questions": [dataclasses.asdict(q) for q in s.questions]})
        population = {} if self.population_seed is None else {"population_seed": self.population_seed}
        return {"participant": self.participant, "index": self.index, "person_seed": self.person_seed,
                "foods": list(self.foods), "labels": {m: lab for m, lab in self.labels},
                "latin_row": self.latin_row, "steps": steps, **population}


@dataclass(frozen=True)
class StudyPlan:
    protocol: Protocol
    seed: int
    participants: tuple[ParticipantPlan, ...]
    _by_id: dict[str, ParticipantPlan] = dataclasses.field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_by_id", {p.participant: p for p in self.participants})

    def participant(self, pid: str) -> ParticipantPlan:
        found = self._by_id.get(pid)
        if found is not None:
            return found
        raise ProtocolError(f"participant {pid!r} is not in this study; its participants: "
                            f"{[p.participant for p in self.participants]}")

    @property
    def n_trials(self) -> int:
        return sum(len(p.trials) for p in self.participants)

    def to_dict(self) -> dict[str, Any]:
        return {"seed": self.seed, "protocol": self.protocol.to_tables(),
                "participants": [p.to_dict() for p in self.participants]}


def seed_sequence(study_seed: int, *key: int) -> np.random.SeedSequence:
    return np.random.SeedSequence(study_seed, spawn_key=tuple(key))


def seed_int(study_seed: int, *key: int) -> int:
    """A 63-bit integer seed from the stream `key` of the study seed."""
    return int(seed_sequence(study_seed, *key).generate_state(1, np.uint64)[0] >> np.uint64(1))


def make_plan(protocol: Protocol, seed: int, participant_ids: Sequence[str] | None = None) -> StudyPlan:
    """The whole study's plan, a pure function of the protocol, the seed and the ids."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ProtocolError(f"seed={seed!r} is not allowed; seeds are integers >= 0")
    ids = check_participant_ids(participant_ids or default_participant_ids(protocol.participants),
                                protocol.participants)
    return StudyPlan(protocol, seed, tuple(participant_plan(protocol, seed, i, pid) for i, pid in enumerate(ids)))


def participant_plan(protocol: Protocol, seed: int, i: int, pid: str) -> ParticipantPlan:
    """Participant i's plan alone (what make_plan gives it), without the others'."""
    methods = protocol.methods
    square = balanced_latin_square(len(methods)) if protocol.order == "latin_square" else ()
    # Which method is condition 0..n-1 of the square: drawn once for the study.
    conditions = [methods[j] for j in np.random.default_rng(seed_sequence(seed)).permutation(len(methods))]
    rng = np.random.default_rng(seed_sequence(seed, i, STREAM_PLAN))
    methods = protocol.methods
    foods = tuple(str(protocol.foods[j]) for j in rng.choice(len(protocol.foods), protocol.foods_per_participant,
                                                             replace=False))
    label_perm = rng.permutation(len(methods))
    label = {m: LABELS[int(label_perm[j])] for j, m in enumerate(methods)}
    latin_row = i % len(square) if square else None
    steps: list[Step] = []

    n_trials = 0

    def add_trial(method: str, food: str, repetition: int, extra: bool) -> None:
        nonlocal n_trials
        n_trials += 1
        steps.append(PlannedTrial(n_trials, method, label[method], food, repetition, extra,
                                  seed_int(seed, i, STREAM_TRIAL, n_trials)))

    n_questionnaires = 0
    for food in foods:
        for rep in range(1, protocol.repetitions + 1):
            if latin_row is not None:
                order = [conditions[c] for c in square[latin_row]]
            else:
                order = [methods[j] for j in rng.permutation(len(methods))]
            for m in order:
                add_trial(m, food, rep, False)
        if protocol.food_categories:
            questions = tuple(Question(f"food:{food}:{c}", "ranking", "food", food, c) for c in protocol.food_categories)
            steps.append(Questionnaire(f"food:{food}", n_questionnaires, "food", food, questions))
            n_questionnaires += 1
    for rep in range(1, protocol.extra_trials_per_method + 1):
        for j in rng.permutation(len(methods)):
            add_trial(methods[j], foods[int(rng.integers(len(foods)))], rep, True)
    final = [Question(f"final:{c}", "ranking", "final", None, c) for c in protocol.final_categories]
    if protocol.head_movement:
        final += [Question(f"final:{HEAD_MOVEMENT}:{lab}", "rating", "final", None, HEAD_MOVEMENT, lab)
                  for lab in sorted(label.values())]
    if final:
        steps.append(Questionnaire("final", n_questionnaires, "final", None, tuple(final)))
    population = seed if protocol.population_seed is None else protocol.population_seed
    return ParticipantPlan(pid, i, seed_int(population, i, STREAM_PERSON), foods,
                           tuple((m, label[m]) for m in methods), latin_row, tuple(steps), protocol.population_seed)
