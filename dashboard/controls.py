"""Parameter controls generated from the services' parameter models (schemas/params.py).

``control_specs`` turns a model's JSON schema into a list of plain specs (pure, tested alone);
``ParamPanel`` renders them as viser widgets in one folder per service. Widgets send a change
request to the service, which alone decides: an accepted change comes back as the new values, a
refused one shows the service's reason and the widget snaps back. Changes made elsewhere (another
browser, ``wallfollow params``) arrive on params_state and move the widgets.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

from schemas.params import Params, parse_assignment  # noqa: F401  (re-exported for the panel and its tests)

SLIDER_MAX_INT_RANGE = 1000
"""Integer fields with a wider range get a number field instead of a slider."""


@dataclass(frozen=True)
class ControlSpec:
    name: str
    kind: str
    """"slider", "number", "dropdown", "checkbox" or "text"."""
    label: str
    doc: str = ""
    unit: str = ""
    minimum: float | None = None
    maximum: float | None = None
    step: float | None = None
    options: tuple[str, ...] = ()
    integer: bool = False
    default: Any = None
    only_for: tuple[str, tuple[str, ...]] | None = None
    """(selector field, its values) when the doc says "method_a / method_b: ..." — the widget is
    shown only while the selector (e.g. the controller law) has one of those values."""


ALL_METHODS = ("both", "all")
"""Selector values that use every method's parameters ("a+b" uses those of a and of b)."""


def method_scope(doc: str, selectors: dict[str, tuple[str, ...]]) -> tuple[str, tuple[str, ...]] | None:
    """"ransac: inlier distance" -> ("method", ("ransac",)) when "ransac" is a value of the selector."""
    head, sep, _ = doc.partition(":")
    if not sep:
        return None
    tokens = tuple(t.strip() for t in head.replace("/", ",").split(",") if t.strip())
    for name, options in selectors.items():
        if tokens and all(t in options for t in tokens):
            return name, tokens
    return None


def nice_step(lo: float, hi: float, divisions: int = 200) -> float:
    """A 1/2/5 x 10^k step giving about ``divisions`` steps over [lo, hi]."""
    span = hi - lo
    if not span > 0 or not math.isfinite(span):
        return 0.01
    raw = span / divisions
    exp = math.floor(math.log10(raw))
    for m in (1, 2, 5, 10):
        if m * 10**exp >= raw:
            return float(m * 10**exp)
    return float(10 ** (exp + 1))


def _bounds(prop: dict) -> tuple[float | None, float | None]:
    lo = prop.get("minimum", prop.get("exclusiveMinimum"))
    hi = prop.get("maximum", prop.get("exclusiveMaximum"))
    return lo, hi


def control_specs(model: type[Params], skip: tuple[str, ...] = (), choices: dict[str, list[str]] | None = None) -> list[ControlSpec]:
    """One spec per scalar field of ``model`` (lists and objects are left to the raw "set" box)."""
    schema = model.model_json_schema()
    choices = choices or {}
    specs: list[ControlSpec] = []
    for name, prop in schema.get("properties", {}).items():
        if name in skip:
            continue
        unit = str(prop.get("unit", "") or "")
        label = f"{name} [{unit}]" if unit else name
        common = dict(name=name, label=label, doc=str(prop.get("description", "")), unit=unit, default=prop.get("default"))
        kind = prop.get("type")
        if "enum" in prop or "const" in prop:
            options = tuple(str(o) for o in prop.get("enum", [prop.get("const")]))
            specs.append(ControlSpec(kind="dropdown", options=options, **common))
        elif name in choices:
            specs.append(ControlSpec(kind="dropdown", options=tuple(choices[name]), **common))
        elif kind == "boolean":
            specs.append(ControlSpec(kind="checkbox", **common))
        elif kind in ("number", "integer"):
            lo, hi = _bounds(prop)
            integer = kind == "integer"
            bounded = lo is not None and hi is not None
            if bounded and (not integer or hi - lo <= SLIDER_MAX_INT_RANGE):
                step = 1.0 if integer else nice_step(lo, hi)
                specs.append(ControlSpec(kind="slider", minimum=lo, maximum=hi, step=step, integer=integer, **common))
            else:
                specs.append(ControlSpec(kind="number", minimum=lo, maximum=hi, step=1.0 if integer else None, integer=integer, **common))
        elif kind == "string":
            specs.append(ControlSpec(kind="text", **common))
        # arrays / objects (e.g. the mux inputs): edited through the "set" box as JSON.
    selectors = {s.name: s.options for s in specs if s.kind == "dropdown" and len(s.options) > 1}
    return [
        ControlSpec(**{**s.__dict__, "only_for": method_scope(s.doc, {k: v for k, v in selectors.items() if k != s.name})})
        for s in specs
    ]


def same_value(a: Any, b: Any) -> bool:
    """Equal as parameter values: floats within rounding, bools never equal to numbers."""
    if isinstance(a, bool) or isinstance(b, bool):
        return type(a) is type(b) and a == b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool) and not isinstance(b, bool):
        return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12)
    return a == b


@dataclass
class ParamPanel:
    """The widgets of one service. ``request(service, change)`` is called (on viser's thread) when a
    person changes a widget; ``sync(values, error)`` moves the widgets to the service's values."""

    gui: Any
    service: str
    specs: list[ControlSpec]
    request: Callable[[str, dict], None]
    widgets: dict[str, Any] = field(default_factory=dict)

    def build(self, defaults: dict[str, Any]) -> None:
        gui = self.gui
        self.status = gui.add_markdown(f"_{self.service}: waiting for its parameters…_")
        for spec in self.specs:
            value = defaults.get(spec.name, spec.default)
            w = self._widget(spec, value)
            if w is None:
                continue
            self.widgets[spec.name] = w
            w.on_update(lambda event, spec=spec: self._changed(event, spec))
        self.raw = gui.add_text(f"set {self.service}", initial_value="", hint="name = value (JSON), Enter or Apply; the service validates it")
        self.apply = gui.add_button(f"Apply to {self.service}")
        self.apply.on_click(lambda event: self._apply_raw(event))

    def _widget(self, spec: ControlSpec, value: Any) -> Any:
        gui, hint = self.gui, spec.doc or None
        if spec.kind == "slider":
            v = value if value is not None else spec.minimum
            v = min(max(v, spec.minimum), spec.maximum)
            if spec.integer:
                return gui.add_slider(spec.label, min=int(spec.minimum), max=int(spec.maximum), step=1, initial_value=int(v), hint=hint)
            return gui.add_slider(spec.label, min=float(spec.minimum), max=float(spec.maximum), step=spec.step, initial_value=float(v), hint=hint)
        if spec.kind == "number":
            v = value if value is not None else 0
            return gui.add_number(spec.label, initial_value=int(v) if spec.integer else float(v), min=spec.minimum, max=spec.maximum, step=spec.step, hint=hint)
        if spec.kind == "dropdown":
            options = list(spec.options)
            if value is not None and str(value) not in options:
                options.append(str(value))
            return gui.add_dropdown(spec.label, options=options, initial_value=str(value) if value is not None else options[0], hint=hint)
        if spec.kind == "checkbox":
            return gui.add_checkbox(spec.label, initial_value=bool(value), hint=hint)
        if spec.kind == "text":
            return gui.add_text(spec.label, initial_value=str(value if value is not None else ""), hint=hint)
        return None

    def _changed(self, event: Any, spec: ControlSpec) -> None:
        if event.client is None:
            return  # our own sync moved the widget, not a person
        value = event.target.value
        if spec.kind in ("slider", "number"):
            value = int(round(value)) if spec.integer else float(value)
        self.request(self.service, {spec.name: value})

    def _apply_raw(self, event: Any) -> None:
        text = self.raw.value
        try:
            change = parse_assignment(text)
        except ValueError as exc:
            self.status.content = f"**⚠ {self.service}:** {exc}"
            return
        self.request(self.service, change)

    def sync(self, values: dict[str, Any] | None, error: str = "", alive: bool = True) -> None:
        if values is None:
            self.status.content = f"_{self.service}: no answer yet (not running?)_"
            return
        for name, w in self.widgets.items():
            if name not in values:
                continue
            v = values[name]
            if isinstance(w.value, str) and not isinstance(v, str):
                v = str(v)
            if not same_value(w.value, v):
                if isinstance(w.value, float) and isinstance(v, (int, float)):
                    v = float(v)
                try:
                    w.value = v
                except Exception:
                    pass
        specs = {s.name: s for s in self.specs}
        for name, w in self.widgets.items():
            scope = specs[name].only_for
            if scope is not None and scope[0] in values:
                selected = str(values[scope[0]])
                shown = selected in ALL_METHODS or any(part in scope[1] for part in selected.split("+"))
                if w.visible != shown:
                    w.visible = shown
        if error:
            self.status.content = f"**⚠ {self.service} refused:** {error}"
        elif not alive:
            self.status.content = f"_{self.service}: not alive (showing its last values)_"
        else:
            self.status.content = f"✓ {self.service}: live"
