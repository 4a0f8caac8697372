"""The per-tick record, declared once: every field a tick leaves behind.

Each :class:`TickField` names one float of the record (frame and unit in the
name and in ``frame``/``unit``), the group (recording channel
``/ticks/<group>``) it belongs to, whether it must be stored exactly
(float64: :class:`~controller.core.metrics.SessionMetrics` reads it, so a
report recomputes a session bit for bit) and how to get it from one tick's
``(inputs, outputs, dt_s)`` as a Python expression over ``i``, ``o`` and
``dt`` (``NAN`` where the value is absent). :func:`row_builder` compiles the
expressions into one function that builds the row as a plain tuple (the hot
path: no per-field call), so the recorder's columns, their order, the
exact/approximate split and the row are all read from :data:`TICK_FIELDS`.
:func:`record_of` gives the same fields by name for the MQTT ``state``
payload (``record``), and so for the console's view model; replay reads the
recorded columns by the same names. A field added here appears in all of them.

Flags are 0/1; ``inject_kind`` is ``redirection.INJECT_*`` /
``step.INJECT_RESET``; ``dog_mode`` is the index in :data:`DOG_MODES`
(NaN without an object).

The structured output payloads are declared here too, in :data:`PAYLOAD_FIELDS`
(one :class:`PayloadField` per JSON member, in order) and
:data:`PAYLOAD_OBJECTS` (the objects that are ``null`` when absent): the MQTT
``state`` payload's ``outputs`` (each user's), ``vr/redirection``, ``vr/dog``
and ``vr/others`` (docs/mqtt.md), which the participant page's ``frame``
carries as they are. :func:`payload_of` builds one from a tick's outputs with a function
compiled from the declarations, as :func:`record_of` builds the record; a
member declared here appears in its payload with no other edit.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Final

__all__ = [
    "DOG_MODES",
    "PAYLOADS",
    "PAYLOAD_FIELDS",
    "PAYLOAD_OBJECTS",
    "TICK_FIELDS",
    "PayloadField",
    "PayloadObject",
    "TickField",
    "columns",
    "dict_builder",
    "field_units",
    "groups",
    "payload_builder",
    "payload_of",
    "record_of",
    "row_builder",
]

DOG_MODES: Final = ("follow", "distract")
"""``dog_mode`` codes: index in this tuple (other object modes record as 0)."""


@dataclass(frozen=True, slots=True)
class TickField:
    """One float of the per-tick record (see the module docstring)."""

    name: str
    group: str
    unit: str
    frame: str
    expr: str
    exact: bool = False
    doc: str = ""


def _pose(prefix: str, value: str, group: str, frame: str, doc: str) -> tuple[TickField, ...]:
    none = f"{value} is None"
    return (
        TickField(f"{prefix}_x_m", group, "m", frame, f"NAN if {none} else {value}.x_m", doc=doc),
        TickField(f"{prefix}_y_m", group, "m", frame, f"NAN if {none} else {value}.y_m", doc=doc),
        TickField(
            f"{prefix}_yaw_rad", group, "rad", frame, f"NAN if {none} else {value}.yaw_rad", doc=doc
        ),
    )


def _xy(prefix: str, value: str, group: str, frame: str, doc: str) -> tuple[TickField, ...]:
    none = f"{value} is None"
    return (
        TickField(f"{prefix}_x_m", group, "m", frame, f"NAN if {none} else {value}[0]", doc=doc),
        TickField(f"{prefix}_y_m", group, "m", frame, f"NAN if {none} else {value}[1]", doc=doc),
    )


def _exact(fields: tuple[TickField, ...], *names: str) -> tuple[TickField, ...]:
    return tuple(
        TickField(f.name, f.group, f.unit, f.frame, f.expr, True, f.doc) if f.name in names else f
        for f in fields
    )


_DOG = "o.dog"
TICK_FIELDS: tuple[TickField, ...] = (
    TickField("t_s", "user", "s", "", "o.t_s", True, "session time of the tick"),
    TickField("dt_s", "user", "s", "", "dt", True, "tick length"),
    *_exact(
        _pose("user_P", "o.user_P", "user", "P", "tracked user (head on the floor)"),
        "user_P_x_m",
        "user_P_y_m",
        "user_P_yaw_rad",
    ),
    *_exact(
        _pose("user_V", "o.user_V", "user", "V", "the user in the city"),
        "user_V_x_m",
        "user_V_y_m",
    ),
    TickField("tracking_ok", "user", "", "", "1.0 if i.tracking_ok else 0.0"),
    TickField("T_VP_yaw_rad", "redirection", "rad", "V<-P", "o.T_VP.yaw_rad"),
    TickField("T_VP_x_m", "redirection", "m", "V<-P", "o.T_VP.x_m"),
    TickField("T_VP_y_m", "redirection", "m", "V<-P", "o.T_VP.y_m"),
    TickField("injected_rad", "redirection", "rad", "", "o.injected_rad", True),
    TickField("inject_kind", "redirection", "", "", "float(o.inject_kind)"),
    TickField("distance_to_boundary_m", "redirection", "m", "P", "o.distance_to_boundary_m", True),
    TickField("resetting", "redirection", "", "", "0.0 if o.reset is None else 1.0"),
    TickField("reset_requested", "redirection", "", "", "1.0 if i.reset_requested else 0.0"),
    *_xy("s2c_target", "o.s2c_target_xy", "redirection", "P", "the redirector's target"),
    TickField("dog_x_m", "dog", "m", "V", f"NAN if {_DOG} is None else {_DOG}.x_m"),
    TickField("dog_y_m", "dog", "m", "V", f"NAN if {_DOG} is None else {_DOG}.y_m"),
    TickField("dog_yaw_rad", "dog", "rad", "V", f"NAN if {_DOG} is None else {_DOG}.yaw_rad"),
    TickField("dog_speed_mps", "dog", "m/s", "V", f"NAN if {_DOG} is None else {_DOG}.speed_mps"),
    TickField(
        "dog_mode",
        "dog",
        "",
        "",
        f"NAN if {_DOG} is None else (1.0 if {_DOG}.mode == 'distract' else 0.0)",
    ),
    TickField("guidance_active", "dog", "", "", "1.0 if o.guidance_active else 0.0"),
    *_exact(
        _pose("robot", "i.robot", "robot", "P", "tracked robot"),
        "robot_x_m",
        "robot_y_m",
    ),
    TickField("robot_ok", "robot", "", "", "1.0 if i.robot_ok else 0.0"),
    *_xy("r_star", "o.r_star_xy", "robot", "P", "RC target r* = T_VP^-1 o_V"),
    *_xy("robot_goal", "o.robot_goal_xy", "robot", "P", "the clamped goal driven to"),
    TickField("rc_error_m", "robot", "m", "P", "o.rc_error_m", True),
    TickField("drive_left_mps", "command", "m/s", "", "o.drive.left_mps"),
    TickField("drive_right_mps", "command", "m/s", "", "o.drive.right_mps"),
    TickField("drive_curvature_per_m", "command", "1/m", "", "o.drive.curvature_per_m"),
    TickField("estop", "command", "", "", "1.0 if i.estop else 0.0"),
    *_pose("leash", "i.leash", "leash", "P", "tracked leash handle"),
    TickField("leash_tension_n", "leash", "N", "", "o.leash.tension_n", True),
    TickField("leash_fx_n", "leash", "N", "P", "o.leash.fx_n"),
    TickField("leash_fy_n", "leash", "N", "P", "o.leash.fy_n"),
    TickField("leash_distance_m", "leash", "m", "P", "o.leash.distance_m"),
)


def columns() -> tuple[str, ...]:
    """The record's field names in order."""
    return tuple(f.name for f in TICK_FIELDS)


def groups() -> dict[str, tuple[str, ...]]:
    """Group -> its fields' names in order (``t_s`` belongs to no group: every
    batch carries it)."""
    out: dict[str, list[str]] = {}
    for f in TICK_FIELDS:
        if f.name != "t_s":
            out.setdefault(f.group, []).append(f.name)
    return {g: tuple(names) for g, names in out.items()}


def row_builder() -> Callable[[Any, Any, float], tuple[float, ...]]:
    """``row(inputs, outputs, dt_s) -> tuple`` of the fields, compiled from their expressions."""
    body = ",\n        ".join(f.expr for f in TICK_FIELDS)
    source = f"def tick_row(i, o, dt):\n    return (\n        {body},\n    )\n"
    namespace: dict[str, Any] = {"NAN": math.nan}
    exec(compile(source, "<controller.core.record_fields.row_builder>", "exec"), namespace)
    built: Callable[[Any, Any, float], tuple[float, ...]] = namespace["tick_row"]
    built.__doc__ = "One tick as the flat tuple of the record's fields (generated)."
    return built


def dict_builder() -> Callable[[Any, Any, float], dict[str, float]]:
    """``record(inputs, outputs, dt_s) -> {name: value}`` of the fields (compiled, as
    :func:`row_builder`)."""
    body = ",\n        ".join(f"{f.name!r}: {f.expr}" for f in TICK_FIELDS)
    source = f"def tick_record(i, o, dt):\n    return {{\n        {body},\n    }}\n"
    namespace: dict[str, Any] = {"NAN": math.nan}
    exec(compile(source, "<controller.core.record_fields.dict_builder>", "exec"), namespace)
    built: Callable[[Any, Any, float], dict[str, float]] = namespace["tick_record"]
    return built


_BUILT: dict[str, Any] = {}
"""The :func:`record_of` builder and the :data:`TICK_FIELDS` it was built from."""


def record_of(inputs: Any, outputs: Any, dt_s: float) -> dict[str, float]:
    """One tick's fields by name (built on first use from :data:`TICK_FIELDS` as it is
    then, and again if it was replaced)."""
    if _BUILT.get("fields") is not TICK_FIELDS:
        _BUILT["fields"] = TICK_FIELDS
        _BUILT["build"] = dict_builder()
    built: dict[str, float] = _BUILT["build"](inputs, outputs, dt_s)
    return built


def field_units() -> dict[str, str]:
    """Field name -> unit (``""`` for flags, codes and counts)."""
    return {f.name: f.unit for f in TICK_FIELDS}


# --- the output payloads (docs/mqtt.md) ----------------------------------------------------

PAYLOADS: Final = ("outputs", "vr/redirection", "vr/dog", "vr/others")
"""The payloads built from :data:`PAYLOAD_FIELDS`: ``state.outputs`` (and each
``state.users[k].outputs``), ``vr/redirection`` and ``vr/dog`` (from one tick's
outputs ``o``), and ``vr/others`` (``o`` is what one user is shown of the
others: a tuple of :class:`~controller.core.shared_view.ShownBody`)."""


@dataclass(frozen=True, slots=True)
class PayloadField:
    """One member of an output payload (see the module docstring).

    ``payload``: one of :data:`PAYLOADS`; ``path``: where the member sits in its JSON
    object (``("drive", "left_mps")``); ``expr``: a Python expression over the tick's
    outputs ``o`` and the payload's Unix time ``t`` giving a JSON value (number, bool,
    string, list or ``None``; ``math`` is in scope); ``when`` (optional): an expression
    without which the member is left out (``vr/dog``'s pose when there is no dog).
    ``unit`` and ``frame`` as in :class:`TickField`."""

    payload: str
    path: tuple[str, ...]
    expr: str
    unit: str = ""
    frame: str = ""
    when: str = ""
    doc: str = ""


@dataclass(frozen=True, slots=True)
class PayloadObject:
    """An object of a payload that is ``null`` unless ``when`` holds (``outputs.dog``
    without a dog); its members' expressions are only evaluated when it holds."""

    payload: str
    path: tuple[str, ...]
    when: str


def _members(
    payload: str, head: tuple[str, ...], names: str, value: str, **kw: str
) -> tuple[PayloadField, ...]:
    """``head + (name,)`` for each of ``names`` (space-separated), from ``value.<name>``."""
    return tuple(
        PayloadField(payload, (*head, name), f"{value}.{name}", **kw) for name in names.split()
    )


_DOG_HERE = "o.dog is not None"
PAYLOAD_FIELDS: tuple[PayloadField, ...] = (
    # state.outputs: what a console draws, each user's
    *_members("outputs", ("user_P",), "x_m y_m yaw_rad", "o.user_P", frame="P"),
    *_members("outputs", ("user_V",), "x_m y_m yaw_rad", "o.user_V", frame="V"),
    PayloadField("outputs", ("distance_to_boundary_m",), "o.distance_to_boundary_m", "m", "P"),
    PayloadField("outputs", ("reset_active",), "o.reset is not None"),
    PayloadField("outputs", ("guidance_active",), "o.guidance_active"),
    PayloadField("outputs", ("r_star_xy",), "o.r_star_xy", "m", "P", doc="RC target r*"),
    PayloadField("outputs", ("robot_goal_xy",), "o.robot_goal_xy", "m", "P"),
    PayloadField("outputs", ("rc_error_m",), "o.rc_error_m", "m", "P"),
    *_members("outputs", ("drive",), "left_mps right_mps", "o.drive", unit="m/s"),
    PayloadField("outputs", ("drive", "curvature_per_m"), "o.drive.curvature_per_m", "1/m"),
    PayloadField("outputs", ("drive", "turning_in_place"), "o.drive.turning_in_place"),
    PayloadField("outputs", ("T_VP", "yaw_rad"), "o.T_VP.yaw_rad", "rad", "V<-P"),
    *_members("outputs", ("T_VP",), "x_m y_m", "o.T_VP", unit="m", frame="V<-P"),
    PayloadField("outputs", ("injected_rad",), "o.injected_rad", "rad"),
    *_members("outputs", ("dog",), "x_m y_m yaw_rad mode", "o.dog", frame="V"),
    PayloadField("outputs", ("dog", "target_xy"), "[o.dog.target_x_m, o.dog.target_y_m]", "m", "V"),
    PayloadField("outputs", ("dog", "goal_name"), "o.dog.goal_name"),
    *_members("outputs", ("leash",), "tension_n fx_n fy_n", "o.leash", unit="N"),
    PayloadField("outputs", ("leash", "distance_m"), "o.leash.distance_m", "m"),
    # vr/redirection: T_VP for the renderer, and the active reset's turn prompt
    PayloadField("vr/redirection", ("t",), "round(t, 6)", "s"),
    PayloadField("vr/redirection", ("yaw_rad",), "o.T_VP.yaw_rad", "rad", "V<-P"),
    PayloadField(
        "vr/redirection", ("translation_m",), "[o.T_VP.x_m, o.T_VP.y_m, 0.0]", "m", "V<-P"
    ),
    PayloadField("vr/redirection", ("matrix",), "o.T_VP.matrix4()", "", "V<-P", doc="row-major"),
    *_members(
        "vr/redirection",
        ("reset",),
        "kind manual target_yaw_rad direction required_rad progress_rad",
        "o.reset",
    ),
    PayloadField("vr/redirection", ("injected_rad",), "o.injected_rad", "rad"),
    # vr/dog: the dog's pose in V and its mode (present: false and nothing else without one)
    PayloadField("vr/dog", ("t",), "round(t, 6)", "s"),
    PayloadField("vr/dog", ("present",), _DOG_HERE),
    PayloadField("vr/dog", ("position",), "[o.dog.x_m, o.dog.y_m, 0.0]", "m", "V", _DOG_HERE),
    PayloadField(
        "vr/dog",
        ("wxyz",),
        "[math.cos(0.5 * o.dog.yaw_rad), 0.0, 0.0, math.sin(0.5 * o.dog.yaw_rad)]",
        "",
        "V",
        _DOG_HERE,
    ),
    PayloadField("vr/dog", ("yaw_rad",), "o.dog.yaw_rad", "rad", "V", _DOG_HERE),
    PayloadField("vr/dog", ("speed_mps",), "o.dog.speed_mps", "m/s", "V", _DOG_HERE),
    PayloadField("vr/dog", ("mode",), "o.dog.mode", when=_DOG_HERE),
    PayloadField(
        "vr/dog", ("target",), "[o.dog.target_x_m, o.dog.target_y_m, 0.0]", "m", "V", _DOG_HERE
    ),
    PayloadField("vr/dog", ("goal", "name"), "o.dog.goal_name", when=_DOG_HERE),
    PayloadField("vr/dog", ("goal", "kind"), "o.dog.goal_kind", when=_DOG_HERE),
    # vr/others: every other user as an avatar and their robot as their dog, co-located
    # (controller/core/shared_view.py): the body's place in P through the viewer's T_VP
    PayloadField("vr/others", ("t",), "round(t, 6)", "s"),
    PayloadField(
        "vr/others",
        ("bodies",),
        "[{'user': b.user_id, 'kind': b.kind, 'position': [b.x_m, b.y_m, 0.0],"
        " 'yaw_rad': b.yaw_rad, 'velocity_mps': [b.vx_mps, b.vy_mps, 0.0]} for b in o]",
        "m, rad, m/s",
        "V",
        doc="kind 'avatar' (a user, at their head's floor point) or 'dog' (their robot)",
    ),
)
"""Every member of the output payloads, in their JSON order."""

PAYLOAD_OBJECTS: tuple[PayloadObject, ...] = (
    PayloadObject("outputs", ("user_P",), "o.user_P is not None"),
    PayloadObject("outputs", ("user_V",), "o.user_V is not None"),
    PayloadObject("outputs", ("dog",), _DOG_HERE),
    PayloadObject("vr/redirection", ("reset",), "o.reset is not None"),
    PayloadObject("vr/dog", ("goal",), "o.dog.goal_name is not None"),
)
"""The payloads' objects that are ``null`` when absent."""


def _payload_source(payload: str) -> str:
    """The Python expression building ``payload`` as a dict (see :func:`payload_builder`)."""
    tree: dict[str, Any] = {}
    whens: dict[tuple[str, ...], str] = {}
    for f in PAYLOAD_FIELDS:
        if f.payload != payload:
            continue
        node = tree
        for k, key in enumerate(f.path[:-1]):
            child: Any = node.setdefault(key, {})
            if not isinstance(child, dict):
                raise ValueError(f"{payload}: {'.'.join(f.path[: k + 1])} is a value and an object")
            node = child
            whens.setdefault(f.path[: k + 1], f.when)
        if f.path[-1] in node:
            raise ValueError(f"{payload}: {'.'.join(f.path)} is declared twice")
        node[f.path[-1]] = f
        whens[f.path] = f.when
    nullable = {o.path: o.when for o in PAYLOAD_OBJECTS if o.payload == payload}

    def build(node: dict[str, Any], path: tuple[str, ...]) -> str:
        parts: list[str] = []
        group: list[str] = []
        group_when = ""
        for key, child in node.items():
            here = (*path, key)
            value = child.expr if isinstance(child, PayloadField) else build(child, here)
            if here in nullable:
                value = f"(None if not ({nullable[here]}) else {value})"
            when = whens.get(here, "")
            if when != group_when and group:
                parts.append(f"**({{{', '.join(group)}}} if ({group_when}) else {{}})")
                group = []
            group_when = when
            item = f"{key!r}: {value}"
            (group if when else parts).append(item)
        if group:
            parts.append(f"**({{{', '.join(group)}}} if ({group_when}) else {{}})")
        return "{" + ", ".join(parts) + "}"

    return build(tree, ())


def payload_builder(payload: str) -> Callable[[Any, float], dict[str, Any]]:
    """``build(outputs, t_unix_s) -> dict``: ``payload`` (one of :data:`PAYLOADS`) compiled
    from :data:`PAYLOAD_FIELDS` and :data:`PAYLOAD_OBJECTS`."""
    if payload not in PAYLOADS:
        raise ValueError(f"unknown payload {payload!r}; expected one of {list(PAYLOADS)}")
    name = "build_" + payload.replace("/", "_")
    source = f"def {name}(o, t):\n    return {_payload_source(payload)}\n"
    namespace: dict[str, Any] = {"math": math}
    where = f"<controller.core.record_fields.payload_builder {payload}>"
    exec(compile(source, where, "exec"), namespace)
    built: Callable[[Any, float], dict[str, Any]] = namespace[name]
    built.__doc__ = f"The {payload} payload of one tick's outputs (generated)."
    return built


_PAYLOAD_BUILT: dict[str, Any] = {}
"""The :func:`payload_of` builders and the declarations they were built from."""


def payload_of(payload: str, outputs: Any, t_unix_s: float = 0.0) -> dict[str, Any]:
    """``payload`` of one tick's ``outputs`` (built on first use from the declarations as
    they are then, and again if they were replaced)."""
    if _PAYLOAD_BUILT.get("fields") is not PAYLOAD_FIELDS or (
        _PAYLOAD_BUILT.get("objects") is not PAYLOAD_OBJECTS
    ):
        _PAYLOAD_BUILT.clear()
        _PAYLOAD_BUILT["fields"] = PAYLOAD_FIELDS
        _PAYLOAD_BUILT["objects"] = PAYLOAD_OBJECTS
    build = _PAYLOAD_BUILT.get(payload)
    if build is None:
        build = _PAYLOAD_BUILT[payload] = payload_builder(payload)
    built: dict[str, Any] = build(outputs, t_unix_s)
    return built
