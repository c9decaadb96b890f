"""Re-simulate a trial from its log alone, and counterfactuals: the same person, another controller.

The trial record (metadata `bitelab.trial`) holds every input of `run_trial`: the method, food,
controller parameters and participant (as dataclass dicts), the spec with its seeds, and the
perception mode; the outcome record holds the person's trust when the trial began (it carries
over within a session). `replay` rebuilds those values, runs the trial again into a new file and compares
the new 1 kHz state with the recorded one, tick by tick and bit for bit.

What makes a counterfactual fair (docs/log-format.md, "Replay and counterfactuals"): the person's
behaviour is a deterministic function of its PersonParams, the time, and what it perceives; the
sway's frequencies and phases are PersonParams fields drawn once from the participant seed. A
counterfactual passes exactly the recorded PersonParams (it never draws them again) and keeps the
spec's seeds, so the person's exogenous inputs (its draws, intentions and sway) are unchanged and
only the controller, and what the person perceives of it, differ. The person's own per-trial
draws (whether it declines, whether it retracts early) come from a stream spawned from the trial
seed apart from the robot's, and its starting trust is the recorded one. The F/T bias and noise, the
food's lateral offset on the tines and the camera noise come from the trial seed's own stream, so
they are unchanged as well (sample k of the noise is the same in both runs).
"""

from __future__ import annotations

import dataclasses
import inspect
import tempfile
import time
from pathlib import Path
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from controller.types import AbortCause, Feeder, Perception
from study.log.reader import LogFileError, TrialInfo, read_trial
from study.log.schema import STATE_FIELDS, TOPIC_EVENT_FIELDS, TOPIC_EVENTS

HEAD_TRACK_ATTACHMENT = "head_track.csv"
# Fields of the trial record that are the person's exogenous inputs (a counterfactual keeps them).
PERSON_INPUT_KEYS = ("person", "food", "food_lateral_offset_m", "timestep_s")
PERSON_SPEC_KEYS = ("food", "seed", "participant_seed")
GAIN_FIELDS = ("kP", "kI_Hz")
IMAGE_TOPICS = ("/camera/wrist/image", "/camera/scan/image")


class TrialConfig(NamedTuple):
    """Everything run_trial needs, rebuilt from a trial record."""

    spec: object  # study.trial.runner.TrialSpec
    method: object  # controller.config.MethodConfig
    food: object  # sim.food.FoodSpec
    person: object  # sim.person.PersonParams
    params: object  # controller.config.ControllerParams
    perception: str
    declined: frozenset[str]  # confirmations the proctor declined ("scan", "approach")
    head_track: object | None  # sim.head_track.HeadTrack
    trust: float | None  # the person's trust at the start (carried over from the session's previous trial)


class Divergence(NamedTuple):
    """The first place two runs differ."""

    tick: int
    t_s: float
    field: str  # a STATE_FIELDS name, or "length" when one run ended earlier
    column: int
    recorded: float
    replayed: float

    def describe(self) -> str:
        if self.field == "length":
            return (f"the runs have different lengths: recorded {int(self.recorded)} ticks, replayed "
                    f"{int(self.replayed)} ticks (identical up to tick {self.tick})")
        return (f"first divergence at tick {self.tick} (t = {self.t_s:.3f} s): {self.field}[{self.column}] "
                f"recorded {self.recorded!r}, replayed {self.replayed!r}")


class ReplayReport(NamedTuple):
    path: Path
    out: Path | None  # the new trial file (None: written to a temporary folder and removed)
    recorded_method: str
    replayed_method: str
    counterfactual: bool
    identical: bool  # the state columns are bit-for-bit equal (and so are the event logs and outcomes)
    divergence: Divergence | None
    physical_divergence: Divergence | None  # the same, ignoring the gain columns (a counterfactual's differ at once)
    n_recorded: int
    n_replayed: int
    events_equal: bool
    outcome_recorded: dict
    outcome_replayed: dict
    person_inputs_equal: bool  # the person's exogenous inputs of the two runs are the same
    person_input_differences: tuple[str, ...]
    seconds: float

    def summary(self) -> str:
        o1, o2 = self.outcome_recorded, self.outcome_replayed
        fmt = lambda o: o.get("outcome", "?") + (f" ({o['cause']})" if o.get("cause") else "")  # noqa: E731
        if not self.counterfactual:
            head = (f"replay of {self.path.name}: identical ({self.n_recorded} ticks, state, events and outcome "
                    f"bit for bit)" if self.identical else f"replay of {self.path.name}: DIVERGES")
            lines = [head]
            if not self.identical:
                if self.divergence is not None:
                    lines.append(self.divergence.describe())
                if not self.events_equal:
                    lines.append("the event logs differ")
                if o1 != o2:
                    lines.append(f"outcome recorded {fmt(o1)}, replayed {fmt(o2)}")
        else:
            lines = [f"counterfactual of {self.path.name}: {self.recorded_method} -> {self.replayed_method}",
                     f"outcome: recorded {fmt(o1)} after {o1.get('duration_s', float('nan')):.2f} s; "
                     f"counterfactual {fmt(o2)} after {o2.get('duration_s', float('nan')):.2f} s"]
            d = self.physical_divergence
            lines.append("the physical state (gains aside) " + (d.describe().replace("first divergence", "first differs")
                                                                if d else "is identical"))
            lines.append("person's recorded inputs (PersonParams, seeds, food and its placement): "
                         + ("unchanged" if self.person_inputs_equal else
                            "CHANGED: " + ", ".join(self.person_input_differences)))
        if self.out is not None:
            lines.append(f"wrote {self.out}")
        return "\n".join(lines)


# ------------------------------------------------------------------------------------------- config


def _tuples(cls, d: dict):
    """A frozen dataclass from its asdict() form: JSON lists back to tuples, nested dataclasses rebuilt."""
    kw = {}
    hints = {f.name: f for f in dataclasses.fields(cls)}
    for name, f in hints.items():
        if name not in d:
            if f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING:
                continue  # a field added after the file was written: its default is the old behaviour
            raise KeyError(name)
        v = d[name]
        sub = _dataclass_type(cls, name)
        if sub is not None and isinstance(v, dict):
            kw[name] = _tuples(sub, v)
        elif isinstance(v, list):
            kw[name] = tuple(tuple(x) if isinstance(x, list) else x for x in v)
        else:
            kw[name] = v
    return cls(**kw)


def _dataclass_type(cls, field_name: str):
    import typing

    try:
        hint = typing.get_type_hints(cls)[field_name]
    except Exception:
        return None
    return hint if dataclasses.is_dataclass(hint) else None


def config_from_record(info: TrialInfo, attachments: dict[str, bytes] | None = None,
                       events: Sequence = ()) -> TrialConfig:
    """Rebuild run_trial's inputs from a trial record and its events (study.log.reader.LogEvent:
    which confirmations the proctor declined); LogFileError if the record does not fit."""
    from controller.config import ControllerParams, MethodConfig
    from sim.food import FoodSpec
    from sim.person import PersonParams
    from study.trial.runner import TrialSpec

    t = info.trial
    built = {}
    for key, cls in (("spec", TrialSpec), ("method", MethodConfig), ("food", FoodSpec), ("person", PersonParams),
                     ("controller", ControllerParams)):
        try:
            built[key] = _tuples(cls, t[key])
        except KeyError as e:
            raise LogFileError(info.path, f"trial record {key!r} lacks field {e.args[0]!r}; this bitelab's "
                                          f"{cls.__name__} needs {[f.name for f in dataclasses.fields(cls)]}") from None
        except (TypeError, ValueError) as e:
            raise LogFileError(info.path, f"trial record {key!r} does not rebuild a {cls.__name__}: {e}") from None
    declined = frozenset(e.fields["stage"] for e in events
                         if e.kind == "aborted" and e.fields.get("cause") == AbortCause.PROCTOR_DECLINED.value)
    if info.outcome.get("outcome") == "aborted" and str(info.trial.get("schema_version")) == "1":
        raise LogFileError(info.path, "was written with log schema 1, which kept why the trial was aborted only as "
                                      "text; replay needs schema 2 (/events/fields)")
    head_track = None
    if attachments and HEAD_TRACK_ATTACHMENT in attachments:
        from sim.head_track import HeadTrack, HeadTrackError

        try:
            head_track = HeadTrack.from_csv_text(attachments[HEAD_TRACK_ATTACHMENT].decode(),
                                                 f"{info.path}:{HEAD_TRACK_ATTACHMENT}")
        except HeadTrackError as e:
            raise LogFileError(info.path, f"attachment {HEAD_TRACK_ATTACHMENT!r}: {e}") from None
    return TrialConfig(built["spec"], built["method"], built["food"], built["person"], built["controller"],
                       perception_mode(info), declined, head_track, trust_before(info))


def _default_perception(method) -> str:
    """run_trial's default: the robot's cameras, or a caregiver's eye for a caregiver feeder."""
    return (Perception.CAREGIVER if getattr(method, "feeder", Feeder.ROBOT) == Feeder.CAREGIVER else Perception.CAMERA).value


def perception_mode(info: TrialInfo) -> str:
    """The trial record's `perception`; for files written before it was recorded: "camera" when the
    file holds camera images, "caregiver" for a caregiver feeder, else "ground_truth"."""
    if "perception" in info.trial:
        return str(info.trial["perception"])
    if any(t in info.channels for t in IMAGE_TOPICS):
        return Perception.CAMERA.value
    caregiver = info.trial.get("method", {}).get("feeder") == Feeder.CAREGIVER
    return (Perception.CAREGIVER if caregiver else Perception.GROUND_TRUTH).value


def trust_before(info: TrialInfo) -> float | None:
    """The person's trust when the trial began (outcome record, experience.trust_before), if recorded."""
    value = (info.outcome.get("experience") or {}).get("trust_before")
    return float(value) if isinstance(value, (int, float)) else None


# ------------------------------------------------------------------------------------------- comparing


def first_divergence(recorded: dict[str, np.ndarray], replayed: dict[str, np.ndarray],
                     ignore: tuple[str, ...] = ()) -> Divergence | None:
    """The first tick (and, at that tick, the first field in STATE_FIELDS order and its first column)
    where two state logs differ bit for bit; NaN equals NaN; fields in `ignore`, and fields one of
    them lacks (a file of an older log schema), are skipped. None if they are identical."""
    n_a, n_b = len(recorded["t_s"]), len(replayed["t_s"])
    n = min(n_a, n_b)
    best: tuple[int, int, str, int] | None = None  # (tick, field order, name, column)
    for order, (name, _, _, _) in enumerate(STATE_FIELDS):
        if name in ignore or name not in recorded or name not in replayed:
            continue
        a, b = recorded[name][:n], replayed[name][:n]
        differ = a != b
        if np.issubdtype(a.dtype, np.floating):
            differ &= ~(np.isnan(a) & np.isnan(b))
        rows = np.flatnonzero(differ.any(axis=1))
        if len(rows) and (best is None or (rows[0], order) < best[:2]):
            best = (int(rows[0]), order, name, int(np.flatnonzero(differ[rows[0]])[0]))
    if best is not None:
        tick, _, name, col = best
        return Divergence(tick, float(recorded["t_s"][tick, 0]), name, col,
                          recorded[name][tick, col].item(), replayed[name][tick, col].item())
    if n_a != n_b:
        t = float((recorded if n_a > n else replayed)["t_s"][n, 0])
        return Divergence(n, t, "length", 0, float(n_a), float(n_b))
    return None


def person_input_differences(a: TrialInfo, b: TrialInfo) -> tuple[str, ...]:
    """Which of the person's exogenous inputs differ between two trial records (empty: none)."""
    diffs = [k for k in PERSON_INPUT_KEYS if a.trial.get(k) != b.trial.get(k)]
    diffs += [f"spec.{k}" for k in PERSON_SPEC_KEYS if a.spec.get(k) != b.spec.get(k)]
    if a.trial.get("head_track") != b.trial.get("head_track"):
        diffs.append("head_track")
    if trust_before(a) != trust_before(b):
        diffs.append("trust_before")
    return tuple(diffs)


# ------------------------------------------------------------------------------------------- replay


def run_from_config(config: TrialConfig, out: Path, *, method=None):
    """run_trial with the recorded inputs (and optionally another MethodConfig)."""
    from study.trial.runner import run_trial

    m = method or config.method
    spec = dataclasses.replace(config.spec, method=m.name)
    kwargs = {}
    if config.head_track is not None:
        if "head_track" not in inspect.signature(run_trial).parameters:
            raise RuntimeError("this trial was driven by a head track, but this bitelab's run_trial has no "
                               "head_track argument (see sim/head_track.py)")
        kwargs["head_track"] = config.head_track
    parameters = inspect.signature(run_trial).parameters
    if config.trust is not None and "trust" in parameters:
        kwargs["trust"] = config.trust
    perception = config.perception
    if m is not config.method and perception == _default_perception(config.method):
        perception = _default_perception(m)  # the other method's own default (a caregiver has no cameras)
    declined = config.declined
    return run_trial(spec, out, confirm=lambda what: what not in declined, methods={m.name: m},
                     foods={config.food.name: config.food}, params=config.params, person=config.person,
                     perception=perception, **kwargs)


def replay(path: Path | str, *, method: str | None = None, out: Path | str | None = None,
           methods: dict | None = None) -> ReplayReport:
    """Re-simulate `path` (method None) or run a counterfactual with `method` (a key of
    data/methods.toml, or of `methods`). The new trial is written to `out` (or a temporary file).
    Raises LogFileError for a bad trial file, KeyError for an unknown method."""
    t0 = time.perf_counter()
    path = Path(path)
    recorded = read_trial(path, topics=[TOPIC_EVENTS, TOPIC_EVENT_FIELDS])
    config = config_from_record(recorded, recorded.attachments, recorded.events)
    new_method = None
    if method is not None and method != config.method.name:
        if methods is None:
            from controller.config import load_methods

            methods = load_methods()
        if method not in methods:
            raise KeyError(f"method {method!r} is not known; allowed: {', '.join(sorted(methods))}")
        new_method = methods[method]
    with tempfile.TemporaryDirectory(prefix="bitelab-replay-") as tmp:
        target = Path(out) if out is not None else Path(tmp) / f"replay_{path.name}"
        run_from_config(config, target, method=new_method)
        replayed = read_trial(target, topics=[TOPIC_EVENTS, TOPIC_EVENT_FIELDS])
    divergence = first_divergence(recorded.state, replayed.state)
    if str(recorded.trial.get("schema_version")) == "1":  # (no /events/fields in the recording)
        events_equal = [e._replace(fields={}) for e in recorded.events] == [e._replace(fields={}) for e in replayed.events]
    else:
        events_equal = recorded.events == replayed.events
    diffs = person_input_differences(recorded, replayed)
    return ReplayReport(
        path=path, out=Path(out) if out is not None else None, recorded_method=config.method.name,
        replayed_method=(new_method or config.method).name, counterfactual=new_method is not None,
        identical=divergence is None and events_equal and recorded.outcome == replayed.outcome,
        divergence=divergence, physical_divergence=first_divergence(recorded.state, replayed.state, GAIN_FIELDS),
        n_recorded=recorded.n_ticks, n_replayed=replayed.n_ticks,
        events_equal=events_equal, outcome_recorded=recorded.outcome, outcome_replayed=replayed.outcome,
        person_inputs_equal=not diffs, person_input_differences=diffs, seconds=time.perf_counter() - t0,
    )
