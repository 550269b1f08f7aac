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

from schemas.params import USED_BY_SELECTOR, Params, parse_assignment  # noqa: F401  (re-exported for the panel and its tests)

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
    """(selector field, its values): from the field's ``used_by`` (schemas/params.py) or, for models
    without one, a doc that says "method_a / method_b: ...". The widget is shown among the active
    parameters while the selector (e.g. the controller law) has one of those values, and in the
    folded "unused" folder otherwise."""


LABELS = {
    # controller
    "controller": "Control law", "side": "Followed side", "desired_distance": "Wall distance", "speed": "Speed",
    "mode_threshold": "Mode switch at", "distance_kp": "Distance Kp", "distance_kd": "Distance Kd", "distance_ki": "Distance Ki",
    "angle_kp": "Angle Kp", "angle_kd": "Angle Kd", "angle_ki": "Angle Ki", "integral_limit": "Integral limit",
    "pid_kp": "PID Kp", "pid_ki": "PID Ki", "pid_kd": "PID Kd", "lookahead_k": "Corner look-ahead k",
    "arc_radius": "Arc radius", "arc_kp": "Arc Kp", "arc_kd": "Arc Kd",
    "pursuit_lookahead": "Look-ahead", "pursuit_lookahead_time": "Look-ahead per speed", "pursuit_lookahead_max": "Look-ahead max",
    "pursuit_corner_lookahead": "Corner look-ahead", "pursuit_angle_kp": "Heading Kp", "door_gap": "Doorway gap", "jog_depth": "Wall step depth",
    "convex_range": "Convex corner range", "turn_room": "Room to turn into", "avoid_shift": "Sidestep clutter by", "step_slope": "Wall step slope", "corner_speed": "Corner speed", "max_steering": "Steering limit",
    "wheelbase": "Wheelbase", "corner_turn": "Hard turn at corners", "walls_timeout": "No-walls timeout",
    # perception
    "method": "Method", "scale_to_sensor": "Scale counts to sensor", "downsample_n": "Keep every n-th beam",
    "regression_window": "Window width", "max_residual": "Max line residual", "hough_n": "Smoothing window",
    "hough_theta_res": "θ cell", "hough_r_res": "r cell", "hough_merge_angle": "Merge lines within", "hough_min_votes": "Min votes",
    "recursion_r2": "Straightness", "split_distance": "Split distance", "split_min_points": "Min points per wall",
    "split_min_length": "Min wall length", "ransac_threshold": "Inlier distance", "ransac_hypotheses": "Hypotheses per line",
    "ransac_max_lines": "Max lines", "ransac_seed": "Sampler seed",
    "wall_end_beams": "Wall-end gap", "merge_angle": "Merge angle",
    "max_gap": "Max point gap", "max_range": "Max range", "front_width": "Front corridor width", "side_window": "Side window",
    # safety
    "rule": "Box length rule", "width": "Box width", "margin": "Box margin", "c": "Turn rule c", "mu": "Friction μ",
    "min_length": "Min box length", "threshold": "Stop share", "box_min_points": "Box min returns", "hold_time": "Hold stop for",
    "scan_timeout": "Scan timeout", "ttc_threshold": "Time to collision", "ttc_min_points": "TTC min returns",
    "min_valid_share": "Min valid share", "range_accuracy": "LiDAR accuracy ±", "sensor_latency": "Scan delivery delay",
    # mux, sim, dashboard
    "output_rate": "Output rate", "estop_latched": "E-stop latched", "map": "Map", "start_x": "Start x", "start_y": "Start y",
    "start_yaw": "Start yaw", "clock": "Clock", "lidar_rate": "LiDAR rate", "noise_std": "Range noise σ",
    "command_timeout": "Command timeout", "lockstep_timeout": "Lockstep timeout", "seed": "Seed", "lidar_profile": "LiDAR",
    "dropout": "Beam dropout", "realism": "Realistic vehicle", "max_accel": "Max accel", "max_steering_rate": "Max steering rate",
    "command_latency": "Command latency", "lidar_latency": "Scan delivery delay", "auto_reset": "Auto reset after", "rate": "Scene refresh",
}
"""Short human labels (the unit is appended in brackets); other fields get their name in words."""


def human_label(name: str, unit: str = "") -> str:
    text = LABELS.get(name) or name.replace("_", " ").capitalize()
    return f"{text} [{unit}]" if unit else text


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
    selector = USED_BY_SELECTOR.get(model.__name__)
    declared: dict[str, tuple[str, tuple[str, ...]]] = {}
    specs: list[ControlSpec] = []
    for name, prop in schema.get("properties", {}).items():
        if name in skip:
            continue
        unit = str(prop.get("unit", "") or "")
        label = human_label(name, unit)
        if selector is not None and "used_by" in prop:
            declared[name] = (selector, tuple(prop["used_by"]))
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
    if selector is not None:  # the model declares its scopes: trust only those
        return [ControlSpec(**{**s.__dict__, "only_for": declared.get(s.name)}) for s in specs]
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


def in_use(spec: ControlSpec, values: dict[str, Any]) -> bool:
    """Whether the selector's current value uses this field ("a+b" uses those of a and of b)."""
    scope = spec.only_for
    if scope is None or scope[0] not in values:
        return True
    selected = str(values[scope[0]])
    return selected in ALL_METHODS or any(part in scope[1] for part in selected.split("+"))


@dataclass
class ParamPanel:
    """The widgets of one service. ``request(service, change)`` is called (on viser's thread) when a
    person changes a widget; ``sync(values, error)`` moves the widgets to the service's values.

    Layout: the status line, the selector(s), the parameters the active choice uses (scoped ones
    first), then a folded folder with the fields the active choice does not use (the same values,
    labelled so). A refusal is shown right under the widget that asked for it and cleared when a
    later change of the service is accepted."""

    gui: Any
    service: str
    specs: list[ControlSpec]
    request: Callable[[str, dict], None]
    widgets: dict[str, Any] = field(default_factory=dict)
    folded: dict[str, Any] = field(default_factory=dict)
    """name -> the widget in the "unused" folder (scoped fields only)."""
    errors: dict[str, Any] = field(default_factory=dict)
    """name -> markdown under the widget showing its refusal (hidden when none)."""

    def build(self, defaults: dict[str, Any]) -> None:
        gui = self.gui
        self.status = gui.add_markdown(f"_{self.service}: waiting for its parameters…_")
        selectors = {s.only_for[0] for s in self.specs if s.only_for is not None}
        order = ([s for s in self.specs if s.name in selectors] + [s for s in self.specs if s.only_for is not None]
                 + [s for s in self.specs if s.only_for is None and s.name not in selectors])
        for spec in order:
            self._add(spec, defaults, self.widgets)
        scoped = [s for s in self.specs if s.only_for is not None]
        if scoped:
            what = {"controller": "control law", "method": "method"}.get(scoped[0].only_for[0], scoped[0].only_for[0])
            self.unused_folder = gui.add_folder(f"Unused by the active {what}", expand_by_default=False)
            with self.unused_folder:
                self.unused_note = gui.add_markdown(f"<small>these do nothing under the {what} selected above</small>")
                for spec in scoped:
                    self._add(spec, defaults, self.folded)
        self.raw = gui.add_text(f"set {self.service}", initial_value="", hint="name = value (JSON), Enter or Apply; the service validates it")
        self.apply = gui.add_button(f"Apply to {self.service}")
        self.apply.on_click(lambda event: self._apply_raw(event))

    def _add(self, spec: ControlSpec, defaults: dict[str, Any], into: dict[str, Any]) -> None:
        value = defaults.get(spec.name, spec.default)
        w = self._widget(spec, value)
        if w is None:
            return
        into[spec.name] = w
        w.on_update(lambda event, spec=spec: self._changed(event, spec))
        if into is self.widgets:
            self.errors[spec.name] = self.gui.add_markdown("", visible=False)

    def remove(self) -> None:
        """Take every widget of the panel off the page (logout)."""
        for handle in [self.status, *self.widgets.values(), *self.folded.values(), *self.errors.values(), self.raw, self.apply,
                       getattr(self, "unused_folder", None)]:
            if handle is not None:
                try:
                    handle.remove()
                except Exception:
                    pass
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

    def sync(self, values: dict[str, Any] | None, error: str = "", alive: bool = True, error_fields: tuple[str, ...] = ()) -> None:
        if values is None:
            self._status(f"_{self.service}: no answer yet (not running?)_")
            return
        for name, w in [*self.widgets.items(), *self.folded.items()]:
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
            shown = in_use(specs[name], values)
            if w.visible != shown:
                w.visible = shown
            if name in self.folded and self.folded[name].visible == shown:
                self.folded[name].visible = not shown
        at_widget = [f for f in error_fields if f in self.errors and self.widgets[f].visible] if error else []
        for name, md in self.errors.items():
            text = f"**⚠ refused:** {error}" if name in at_widget else ""
            if md.content != text:
                md.content = text
            if md.visible != bool(text):
                md.visible = bool(text)
        if error and not at_widget:
            self._status(f"**⚠ {self.service} refused:** {error}")
        elif error:
            self._status(f"_{self.service}: a change was refused (reason at the widget)_")
        elif not alive:
            self._status(f"_{self.service}: not alive (showing its last values)_")
        else:
            self._status(f"✓ {self.service}: live")

    def _status(self, text: str) -> None:
        """The status line (every sync comes by here)."""
        show(self.status, text)


def show(md: Any, text: str) -> None:
    """Set a markdown widget's text only when it changes: each assignment is a redraw in every
    browser, whose main thread an E-STOP click waits behind."""
    if md.content != text:
        md.content = text
