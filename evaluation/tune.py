"""The pure core of ``wallfollow tune``: the search space, the objective from evaluation results,
the ranking of trials, the preset file and pushing a preset to a running stack.

Search space. Every dimension is one live parameter ``service.name`` of ``schemas/params.py``:

- ``--param controller.pursuit_lookahead``: the range is the field's own bounds (``ge``/``le``);
  a ``Literal`` or ``bool`` field is a categorical over its values;
- ``--law pursuit``: the fields ``LAW_PARAMS["pursuit"]`` declares for that law (and
  ``controller.controller`` fixed to it);
- ``--space FILE`` (YAML or JSON) for explicit ranges inside those bounds::

      controller.pursuit_lookahead: [0.3, 1.2]                  # low, high (ints stay ints)
      controller.distance_kp: {low: 0.1, high: 10, log: true}
      perception.method: {choices: [downsample, split_merge]}

Objective. A trial runs every scenario of the tuned suites with its parameters. It *fails* unless
every run passes (the suite's verdict: reached its end or the expected stop, no collision, no
error, score at least the floor, ...); a failed trial is kept in the study with the reasons in its
``failures`` user attribute (the runs after the first failing one are not run). A passing trial's
value is the mean score (to maximise); trials are ranked by that value to ``TIE_DIGITS`` decimals,
then by the mean simulated time to the end (faster first).

Preset file (``best_preset.json``): a JSON object ``{service: {param: value}}`` with the parameter
names and units of ``schemas/params.py``, e.g. ``{"controller": {"controller": "pursuit",
"pursuit_lookahead": 0.62}}``. It holds what the study chose (the law and the tuned values), not
the defaults; loading it means sending each ``{param: value}`` to ``params/<service>`` (the
validated parameter path, as ``wallfollow params`` and the dashboard's controls do), in file order.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

import yaml

from schemas.params import LAW_PARAMS, SERVICE_PARAMS, ParamError
from schemas.results import ScenarioScore

SAMPLERS = ("tpe", "cmaes")
"""Optuna samplers ``wallfollow tune --sampler`` offers (here, not in tune_cli, so that building
the command line does not import optuna, numba and the simulator into every service process)."""

TIE_DIGITS = 4
"""Mean scores equal to this many decimals (the tables' precision) are a tie, broken by time."""


class SpaceError(ValueError):
    """A search space that cannot be built; the text says why."""


@dataclass(frozen=True)
class Dim:
    """One dimension of the search space: a parameter of a service with its range or choices."""

    service: str
    name: str
    kind: str  # "float", "int" or "categorical"
    low: float | None = None
    high: float | None = None
    log: bool = False
    choices: tuple = ()

    @property
    def key(self) -> str:
        return f"{self.service}.{self.name}"

    def describe(self) -> str:
        if self.kind == "categorical":
            return f"{self.key} in {list(self.choices)}"
        return f"{self.key} in [{self.low:g}, {self.high:g}]" + (" (log)" if self.log else "")


def _split_key(key: str) -> tuple[str, str]:
    service, dot, name = key.partition(".")
    if not dot or service not in SERVICE_PARAMS:
        raise SpaceError(f"{key!r}: expected service.param with service one of {', '.join(SERVICE_PARAMS)}")
    fields = SERVICE_PARAMS[service].model_fields
    if name not in fields:
        raise SpaceError(f"{key!r}: {service} has no parameter {name!r} (known: {', '.join(fields)})")
    return service, name


def _schema(service: str, name: str) -> dict:
    return SERVICE_PARAMS[service].model_json_schema()["properties"][name]


def dim_from_bounds(key: str) -> Dim:
    """The dimension of ``service.param`` over the parameter model's own bounds."""
    service, name = _split_key(key)
    s = _schema(service, name)
    if "enum" in s:
        return Dim(service, name, "categorical", choices=tuple(s["enum"]))
    kind = s.get("type")
    if kind == "boolean":
        return Dim(service, name, "categorical", choices=(True, False))
    if kind in ("number", "integer"):
        lo, hi = s.get("minimum"), s.get("maximum")
        if lo is None or hi is None:
            raise SpaceError(f"{key}: schemas/params.py gives it no bounds{'' if lo is None and hi is None else ' on one side'}; "
                             "give its range with --space FILE")
        if lo >= hi:
            raise SpaceError(f"{key}: its bounds [{lo}, {hi}] leave nothing to search")
        return Dim(service, name, "int" if kind == "integer" else "float", float(lo), float(hi))
    raise SpaceError(f"{key}: a {kind or 'structured'} parameter cannot be searched")


def law_dims(law: str) -> list[Dim]:
    """The dimensions of one control law: the fields ``LAW_PARAMS`` declares for it, over their bounds."""
    if law not in LAW_PARAMS:
        raise SpaceError(f"no control law {law!r}; known: {', '.join(LAW_PARAMS)}")
    return [dim_from_bounds(f"controller.{name}") for name in LAW_PARAMS[law]]


def _valid(service: str, name: str, value: Any) -> Any:
    try:
        return getattr(SERVICE_PARAMS[service]().merged({name: value}), name)
    except ParamError as exc:
        raise SpaceError(f"{service}.{name}={value!r} is refused by schemas/params.py: {exc}") from None


def dim_from_spec(key: str, spec: Any) -> Dim:
    """An explicit range (``[low, high]``, ``{low, high, log}``) or choice list (``{choices: [...]}``
    or a list of non-numbers), checked against the model: every value it can take must be accepted."""
    service, name = _split_key(key)
    bounded = dim_from_bounds(key) if _schema(service, name).get("type") in ("number", "integer") else None
    if isinstance(spec, dict) and "choices" in spec:
        choices = spec["choices"]
        if set(spec) - {"choices"} or not isinstance(choices, list) or not choices:
            raise SpaceError(f"{key}: choices must be a non-empty list and nothing else, got {spec!r}")
        return Dim(service, name, "categorical", choices=tuple(_valid(service, name, c) for c in choices))
    if isinstance(spec, list) and spec and not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in spec):
        return Dim(service, name, "categorical", choices=tuple(_valid(service, name, c) for c in spec))
    if isinstance(spec, list) and len(spec) == 2:
        low, high, log = spec[0], spec[1], False
    elif isinstance(spec, dict) and {"low", "high"} <= set(spec) and set(spec) <= {"low", "high", "log"}:
        low, high, log = spec["low"], spec["high"], bool(spec.get("log", False))
    else:
        raise SpaceError(f"{key}: expected [low, high], {{low, high, log}} or {{choices: [...]}}, got {spec!r}")
    if bounded is None:
        raise SpaceError(f"{key}: not a number; give its values as {{choices: [...]}}")
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (low, high)) or not low < high:
        raise SpaceError(f"{key}: the range needs two numbers low < high, got [{low!r}, {high!r}]")
    if low < bounded.low or high > bounded.high:
        raise SpaceError(f"{key}: [{low:g}, {high:g}] leaves the parameter's bounds [{bounded.low:g}, {bounded.high:g}]")
    if log and low <= 0:
        raise SpaceError(f"{key}: a log range needs low > 0, got {low:g}")
    if bounded.kind == "int" and (low != int(low) or high != int(high)):
        raise SpaceError(f"{key}: an integer parameter needs integer bounds, got [{low}, {high}]")
    return Dim(service, name, bounded.kind, float(low), float(high), log)


def load_space(path: str | Path) -> list[Dim]:
    """The dimensions of a ``--space`` file (YAML or JSON: ``{service.param: range or choices}``)."""
    try:
        data = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise SpaceError(f"{path}: cannot read the space file: {exc}") from None
    if not isinstance(data, dict) or not data:
        raise SpaceError(f"{path}: expected a mapping of service.param to a range or choices")
    out = []
    for key, spec in data.items():
        try:
            out.append(dim_from_spec(str(key), spec))
        except SpaceError as exc:
            raise SpaceError(f"{path}: {exc}") from None
    return out


def build_space(params: Iterable[str] = (), law: str | None = None, space_file: str | None = None) -> tuple[list[Dim], dict[str, dict]]:
    """The dimensions (``--space`` ranges win over ``--param`` and ``--law`` bounds for the same key)
    and the fixed parameters (the law, with ``--law``)."""
    dims: dict[str, Dim] = {}
    fixed: dict[str, dict] = {}
    if law:
        fixed = {"controller": {"controller": law}}
        dims.update({d.key: d for d in law_dims(law)})
    for key in params:
        d = dim_from_bounds(key)
        dims[d.key] = d
    if space_file:
        dims.update({d.key: d for d in load_space(space_file)})
    if not dims:
        raise SpaceError("nothing to search: give --param service.name, --law LAW or --space FILE")
    if law and "controller.controller" in dims:
        raise SpaceError("--law fixes controller.controller; do not search it as well")
    return list(dims.values()), fixed


def dims_to_json(dims: list[Dim]) -> list[dict]:
    return [{**asdict(d), "choices": list(d.choices)} for d in dims]


def dims_from_json(data: list[dict]) -> list[Dim]:
    return [Dim(**{**d, "choices": tuple(d["choices"])}) for d in data]


def suggest(trial: Any, dims: list[Dim]) -> dict[str, Any]:
    """Ask an Optuna trial for a value of every dimension: {service.param: value}."""
    out = {}
    for d in dims:
        if d.kind == "categorical":
            out[d.key] = trial.suggest_categorical(d.key, list(d.choices))
        elif d.kind == "int":
            out[d.key] = trial.suggest_int(d.key, int(d.low), int(d.high), log=d.log)
        else:
            out[d.key] = trial.suggest_float(d.key, d.low, d.high, log=d.log)
    return out


def defaults_point(dims: list[Dim], base: dict[str, dict]) -> dict[str, Any]:
    """The values the runs have without tuning (the models' defaults under ``base``, e.g. the --set
    values and the law), for every dimension whose range holds its default: the study's first trial,
    so the best trial is never worse than the defaults on the tuned runs."""
    out = {}
    for d in dims:
        value = getattr(SERVICE_PARAMS[d.service]().merged(base.get(d.service, {})), d.name)
        if (d.kind == "categorical" and value in d.choices) or (d.kind != "categorical" and d.low <= value <= d.high):
            out[d.key] = value
    return out


def to_overrides(values: dict[str, Any], *layers: dict[str, dict]) -> dict[str, dict]:
    """``layers`` ({service: {param: value}}) merged in order, then the flat {service.param: value}."""
    out: dict[str, dict] = {}
    for layer in layers:
        for service, change in layer.items():
            out.setdefault(service, {}).update(change)
    for key, value in values.items():
        service, _, name = key.partition(".")
        out.setdefault(service, {})[name] = value
    return out


@dataclass
class Outcome:
    """What a trial's runs say: passed (every run passed), why not, the mean score and time."""

    passed: bool
    failures: list[str] = field(default_factory=list)
    mean_score: float = math.nan
    mean_time: float = math.nan
    scores: dict[str, float] = field(default_factory=dict)


def outcome(scores: list[ScenarioScore]) -> Outcome:
    """The objective from a trial's evaluation results: every run must pass (``passed`` is the
    suite's verdict), then the mean score and the mean simulated time to the end."""
    if not scores:
        return Outcome(False, ["no runs"])
    failures = [f"{s.suite}/{s.scenario}: {'; '.join(s.failures) or 'not judged'}" for s in scores if s.passed is not True]
    return Outcome(not failures, failures, sum(s.score for s in scores) / len(scores), sum(s.sim_time for s in scores) / len(scores),
                   {f"{s.suite}/{s.scenario}": s.score for s in scores})


def rank_key(value: float, mean_time: float) -> tuple[float, float]:
    return (-round(value, TIE_DIGITS), mean_time if math.isfinite(mean_time) else math.inf)


def rank(trials: Iterable[Any]) -> list[Any]:
    """Passing (COMPLETE) Optuna trials best first: mean score to ``TIE_DIGITS`` decimals, then time."""
    done = [t for t in trials if t.state.name == "COMPLETE" and t.value is not None]
    return sorted(done, key=lambda t: (*rank_key(t.value, t.user_attrs.get("mean_time", math.inf)), t.number))


def counted(trials: Iterable[Any]) -> list[Any]:
    """Trials that count toward ``--trials``: passed, or failed by the objective (with its reasons).
    A trial that failed because it was interrupted (Ctrl-C, a dead worker) does not count."""
    return [t for t in trials if t.state.name == "COMPLETE" or (t.state.name == "FAIL" and "failures" in t.user_attrs)]


def interrupted(trials: Iterable[Any]) -> list[Any]:
    """Trials stopped before their objective finished (no value, no reasons), to run again."""
    return [t for t in trials if t.state.name == "FAIL" and "failures" not in t.user_attrs]


# --- the preset -------------------------------------------------------------------------------


def preset(values: dict[str, Any], fixed: dict[str, dict]) -> dict[str, dict]:
    """The preset of a trial: the fixed parameters (the law) then the tuned values, {service: {param: value}}."""
    return to_overrides(values, fixed)


def check_preset(data: Any, source: str = "preset") -> dict[str, dict]:
    """The shape of a preset: {service: {param: value}} with known services. The values themselves
    are judged by the services when the preset is applied."""
    if not isinstance(data, dict) or not data or not all(isinstance(v, dict) for v in data.values()):
        raise SpaceError(f"{source}: a preset is a JSON object {{service: {{param: value}}}}")
    unknown = sorted(set(data) - set(SERVICE_PARAMS))
    if unknown:
        raise SpaceError(f"{source}: unknown services {unknown} (known: {', '.join(SERVICE_PARAMS)})")
    return data


def load_preset(path: str | Path) -> dict[str, dict]:
    p = Path(path)
    if p.is_dir():
        p = p / "best_preset.json"
    try:
        data = json.loads(p.read_text())
    except (OSError, ValueError) as exc:
        raise SpaceError(f"{p}: not a preset file: {exc}") from None
    return check_preset(data, str(p))


def set_lines(p: dict[str, dict]) -> list[str]:
    """The preset as ``--set service.param=value`` arguments (values as JSON, as ``--set`` reads them)."""
    return [f"--set {service}.{name}={json.dumps(value)}" for service, change in p.items() for name, value in change.items()]


@dataclass
class ApplyResult:
    applied: list[str] = field(default_factory=list)
    refused: str = ""
    """``service.param=value: reason`` of the first refused value; empty when everything was applied."""


def apply_preset(set_params: Callable[[str, dict], Any], p: dict[str, dict]) -> ApplyResult:
    """Send the preset one value at a time through ``set_params(service, {param: value})`` (e.g.
    ``StackClient.set_params``, whose reply has ``ok`` and ``reason``); stop at the first refusal."""
    result = ApplyResult()
    for service, change in p.items():
        for name, value in change.items():
            reply = set_params(service, {name: value})
            item = f"{service}.{name}={json.dumps(value)}"
            if not reply.ok:
                result.refused = f"{item}: {reply.reason}"
                return result
            result.applied.append(item)
    return result
