"""ROS parameters of the node: the estimator's fields plus the node's own settings.

Every :class:`~attitude_estimator.core.parameters.EstimatorParameters` field becomes a ROS parameter
of the same name whose descriptor (description with unit, FloatingPointRange/IntegerRange,
allowed choices) is built from the field metadata, so the two can never disagree. The node's
own parameters are listed in :data:`NODE_PARAMETERS` with the same kind of metadata.
``config/attitude_estimator.yaml`` lists all of them with their defaults (a test checks that).
A change at runtime is judged as a whole by :func:`refusal` before rclpy sets it.
"""

from __future__ import annotations

import math
import sys
import textwrap
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType

from attitude_estimator.core.parameters import EstimatorParameters

RELIABILITIES = ("best_effort", "reliable")


@dataclass(frozen=True)
class NodeParameter:
    """A node-level parameter: default, bounds (inclusive, None = open), choices, read-only."""

    name: str
    default: Any
    description: str
    unit: str = ""
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple[str, ...] | None = None
    read_only: bool = False


NODE_PARAMETERS: tuple[NodeParameter, ...] = (
    NodeParameter("frame_id", "", "frame_id of the outputs; empty = the input's frame_id"),
    NodeParameter("publish_imu", True, "Also publish imu/data (as imu_filter_madgwick does): "
                  "the input Imu with orientation and orientation_covariance from the filter, "
                  "rates and accelerations with their covariances copied"),
    NodeParameter("orientation_stddev", 0.0, "imu_filter_madgwick's name: added in quadrature "
                  "to the filter's attitude standard deviation on each axis of imu/data's "
                  "orientation_covariance (a floor for model errors the filter does not "
                  "know of); 0 = the filter's covariance alone", "rad", 0.0, math.pi),
    NodeParameter("publish_decimation", 1, "Publish every n-th accepted estimate (1 = all); "
                  "the filter still uses every sample", "", 1, 10000),
    NodeParameter("expected_frame_id", "", "frame_id of the one IMU to use; messages of any "
                  "other frame_id on the topic are rejected (other_source) and /diagnostics "
                  "say ERROR. Empty = lock onto the frame_id of the first accepted message"),
    NodeParameter("source_timeout", 1.0, "With expected_frame_id empty: when the locked IMU "
                  "has been silent this long, the next accepted message of another frame_id "
                  "takes over (the filter is reset first)", "s", 0.01, 3600.0),
    NodeParameter("stale_input_timeout", 1.0, "Diagnostics WARN when no IMU message arrived "
                  "for longer than this", "s", 0.01, 3600.0),
    NodeParameter("degradation_window", 10.0, "Window over which /diagnostics count "
                  "re-initialisations, rejections and degraded samples", "s", 0.5, 3600.0),
    NodeParameter("degradation_threshold", 3, "More than this many re-initialisations (time "
                  "reset, gap, re-alignment, source switch) in degradation_window → "
                  "/diagnostics ERROR; more than this many rejected or degraded samples → WARN",
                  "", 0, 1000000),
    NodeParameter("diagnostics_period", 1.0, "Period of the /diagnostics status", "s",
                  0.05, 60.0, read_only=True),
    NodeParameter("publish_tf", False, "Broadcast the orientation as a TF transform "
                  "fixed_frame → the IMU frame (needs tf2_ros, i.e. an apt ROS install; "
                  "without it a warning says so). Off by default, unlike imu_filter_madgwick: "
                  "on a drone the IMU frame usually has a parent already", read_only=True),
    NodeParameter("fixed_frame", "odom", "Parent frame of the TF transform (publish_tf)",
                  read_only=True),
    NodeParameter("qos_depth", 500, "History depth of the imu/data_raw and imu/mag "
                  "subscriptions (sensor-data profile otherwise): 0.5 s of a 1 kHz IMU, so a "
                  "scheduler stall "
                  "loses no sample (the filter needs every one; a gap > max_dt "
                  "re-initialises)", "", 1, 100000, read_only=True),
    NodeParameter("qos_reliability", "best_effort", "Reliability of the imu/data_raw and "
                  "imu/mag subscriptions; best_effort matches every publisher, reliable only "
                  "reliable ones", choices=RELIABILITIES, read_only=True),
    NodeParameter("attitude_qos_depth", 500, "History depth of the attitude and imu/data "
                  "publishers (reliable, keep last)", "", 1, 100000, read_only=True),
    NodeParameter("executor_period", 0.05, "Fast loop of the console script only: how often "
                  "timers (diagnostics), parameter services and QoS events are polled. Smaller "
                  "= quicker parameter/diagnostic response, more idle CPU; subscriptions "
                  "(imu/data_raw, imu/mag, /clock with use_sim_time) are waited on and served "
                  "on arrival", "s", 0.001, 1.0, read_only=True),
    NodeParameter("min_wake_interval", 0.002, "Fast loop of the console script only: "
                  "minimum time between wake-ups that take messages. Inputs slower than "
                  "1/min_wake_interval are processed on arrival; faster ones in batches (each "
                  "wake-up costs ~20 µs in rcl_wait plus context switches; a batch shares it), "
                  "each message delayed by less than this: at 2 ms, IMUs up to 500 Hz are "
                  "unaffected, 1 kHz goes in pairs, 4 kHz in batches of 8; 0 = every message "
                  "on arrival", "s", 0.0, 0.05, read_only=True),
)

UNUSED_HINTS: dict[str, str] = {
    "gain": "imu_filter_madgwick's filter gain; this EKF weighs the accelerometer by "
            "gyro_noise_density and gravity_direction_noise instead",
    "zeta": "imu_filter_madgwick's gyro drift gain; this EKF estimates the gyro bias itself "
            "(gyro_bias_random_walk, gyro_bias_initial_sigma)",
    "constant_dt": "Δt always comes from the header stamps (a constant Δt hides lost samples)",
    "stateless": "no stateless mode: the filter state is what makes it accurate",
    "remove_gravity_vector": "imu/data carries the measured specific force, gravity included",
    "publish_debug_topics": "no debug topics; /diagnostics carry roll, pitch, yaw and more",
    "reverse_tf": "TF goes fixed_frame → IMU frame only",
}
"""Why a parameter imu_filter_madgwick knows is not used here (the start-up warning says it)."""

_NODE_BY_NAME = {p.name: p for p in NODE_PARAMETERS}


def _type_of(default: Any) -> int:
    if isinstance(default, bool):
        return ParameterType.PARAMETER_BOOL
    if isinstance(default, int):
        return ParameterType.PARAMETER_INTEGER
    if isinstance(default, float):
        return ParameterType.PARAMETER_DOUBLE
    if isinstance(default, str):
        return ParameterType.PARAMETER_STRING
    raise TypeError(f"unsupported parameter default {default!r}")


def _descriptor(
    name: str, default: Any, description: str, unit: str, minimum: float | None,
    maximum: float | None, choices: tuple[str, ...] | None, read_only: bool,
) -> ParameterDescriptor:
    kind = _type_of(default)
    text = description + (f" [{unit}]" if unit else "")
    constraints = ""
    if choices:
        constraints = "one of: " + ", ".join(choices)
    d = ParameterDescriptor(name=name, type=kind, description=text, read_only=read_only,
                            additional_constraints=constraints)
    if minimum is not None or maximum is not None:
        if kind == ParameterType.PARAMETER_DOUBLE:
            lo = -sys.float_info.max if minimum is None else float(minimum)
            hi = sys.float_info.max if maximum is None else float(maximum)
            d.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
            d.additional_constraints = f"{lo:g} ≤ value ≤ {hi:g}" + (f" {unit}" if unit else "")
        elif kind == ParameterType.PARAMETER_INTEGER:
            lo = -(2**63) if minimum is None else int(minimum)
            hi = 2**63 - 1 if maximum is None else int(maximum)
            d.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=1)]
            d.additional_constraints = f"{lo} ≤ value ≤ {hi}"
    return d


def estimator_field_names() -> tuple[str, ...]:
    """Names of the parameters that belong to :class:`EstimatorParameters`."""
    return tuple(EstimatorParameters.field_metadata())


def parameter_declarations() -> list[tuple[str, Any, ParameterDescriptor]]:
    """``(name, default, descriptor)`` for every parameter: estimator fields, then the node's."""
    out = []
    for name, meta in EstimatorParameters.field_metadata().items():
        out.append((name, meta["default"], _descriptor(
            name, meta["default"], meta["description"], meta["unit"], meta["min"],
            meta["max"], meta["choices"], False)))
    for p in NODE_PARAMETERS:
        out.append((p.name, p.default, _descriptor(
            p.name, p.default, p.description, p.unit, p.minimum, p.maximum, p.choices,
            p.read_only)))
    return out


_TYPE_NAMES = {
    ParameterType.PARAMETER_NOT_SET: "nothing", ParameterType.PARAMETER_BOOL: "bool",
    ParameterType.PARAMETER_INTEGER: "integer", ParameterType.PARAMETER_DOUBLE: "double",
    ParameterType.PARAMETER_STRING: "string", ParameterType.PARAMETER_BYTE_ARRAY: "byte array",
    ParameterType.PARAMETER_BOOL_ARRAY: "bool array",
    ParameterType.PARAMETER_INTEGER_ARRAY: "integer array",
    ParameterType.PARAMETER_DOUBLE_ARRAY: "double array",
    ParameterType.PARAMETER_STRING_ARRAY: "string array",
}
_EXAMPLES = {ParameterType.PARAMETER_BOOL: "true or false",
             ParameterType.PARAMETER_INTEGER: "a whole number, e.g. 3",
             ParameterType.PARAMETER_STRING: "text"}


def _a(noun: str) -> str:
    return ("an " if noun[0] in "aeiou" else "a ") + noun


def _shown(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return repr(value)
    return str(list(value) if isinstance(value, (tuple, list)) or hasattr(value, "tolist")
               else value)


def _choices(name: str) -> tuple[str, ...] | None:
    spec = _NODE_BY_NAME.get(name)
    if spec is not None:
        return spec.choices
    meta = EstimatorParameters.field_metadata().get(name)
    return None if meta is None else meta["choices"]


def check_override(name: str, type_id: int, value: Any,
                   descriptor: ParameterDescriptor) -> str | None:
    """Why the start-up value ``value`` (ROS type ``type_id``, from a params file or ``-p``) of
    the declared parameter ``name`` is refused: one line naming the parameter, the expected
    type or range and the value given; None if it is fine."""
    expected = descriptor.type
    if type_id != expected:
        if expected == ParameterType.PARAMETER_DOUBLE and type_id == \
                ParameterType.PARAMETER_INTEGER:
            hint = f"write {value}.0"
        else:
            hint = _EXAMPLES.get(expected, "a number with a decimal point, e.g. 0.5")
        return (f"parameter {name}: expected {_a(_TYPE_NAMES[expected])} ({hint}), got "
                f"{_a(_TYPE_NAMES.get(type_id, 'value'))}: {_shown(value)}")
    ranges = list(descriptor.floating_point_range) + list(descriptor.integer_range)
    if ranges and not ranges[0].from_value <= value <= ranges[0].to_value:
        return (f"parameter {name}: {_shown(value)} is outside "
                f"{descriptor.additional_constraints}")
    choices = _choices(name)
    if choices is not None and value not in choices:
        return f"parameter {name}: {_shown(value)} is not one of {', '.join(choices)}"
    return None


def declare_parameters(node: Any, overrides: Mapping[str, Any]) -> None:
    """Declare every parameter on the rclpy ``node``, checking each start-up value of
    ``overrides`` (name → rclpy Parameter) first: ``ValueError`` with :func:`check_override`'s
    one line instead of rclpy's exception."""
    for name, default, descriptor in parameter_declarations():
        given = overrides.get(name)
        if given is not None:
            reason = check_override(name, given.type_.value, given.value, descriptor)
            if reason:
                raise ValueError(reason)
        node.declare_parameter(name, default, descriptor)


def unused_parameters(given: Iterable[str], declared: Iterable[str]) -> list[str]:
    """One warning line per parameter ``given`` at start-up that the node does not declare
    (imu_filter_madgwick's names say why), sorted by name."""
    known = set(declared)
    lines = []
    for name in sorted(set(given) - known):
        hint = UNUSED_HINTS.get(name, "not a parameter of this node (misspelt?)")
        lines.append(f"parameter {name} is not used by attitude_estimator: {hint}; ignored")
    return lines


def validate_node_value(name: str, value: Any) -> str | None:
    """Why ``value`` is not acceptable for the node parameter ``name`` (None = fine).

    Ranges and types are already enforced by the descriptors; this checks choices.
    """
    spec = _NODE_BY_NAME.get(name)
    if spec is not None and spec.choices is not None and value not in spec.choices:
        return f"{name}: {value!r} is not one of {', '.join(spec.choices)}"
    return None


def split_changes(parameters: Sequence[Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(estimator fields, node fields)`` of the rclpy ``parameters`` of one change, each
    name → value (the last one given of a name wins)."""
    fields = EstimatorParameters.field_metadata()
    core: dict[str, Any] = {}
    node: dict[str, Any] = {}
    for param in parameters:
        (core if param.name in fields else node)[param.name] = param.value
    return core, node


def refusal(parameters: Sequence[Any], current: EstimatorParameters) -> str | None:
    """Why the change of the rclpy ``parameters`` (set together) is refused, in one line;
    None if it is accepted. Node fields are checked by :func:`validate_node_value` (ranges and
    types by the descriptors, before this is asked), the first refused one's reason wins;
    estimator fields by building the new :class:`EstimatorParameters` from ``current`` with
    ``replace``, whose validation is the authority."""
    fields = EstimatorParameters.field_metadata()
    for param in parameters:
        reason = None if param.name in fields else validate_node_value(param.name, param.value)
        if reason:
            return reason
    try:
        current.replace(**split_changes(parameters)[0])
    except (ValueError, TypeError) as error:
        return str(error)
    return None


def parameters_table() -> str:
    """Markdown table of every parameter (name, default, range, description) for the README."""
    rows = ["| name | default | range | description |", "|---|---|---|---|"]
    for name, default, d in parameter_declarations():
        rng = d.additional_constraints or ""
        ro = " (read-only)" if d.read_only else ""
        text = (d.description + ro).replace("|", "\\|")
        rows.append(f"| `{name}` | `{default!r}` | {rng} | {text} |")
    return "\n".join(rows)


def _yaml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, float):
        text = repr(value)
        mantissa, _, exponent = text.partition("e")
        if exponent and "." not in mantissa:  # YAML 1.1 reads "2e-05" as a string
            text = f"{mantissa}.0e{exponent}"
        return text
    return str(value)


def config_yaml() -> str:
    """``config/attitude_estimator.yaml``: every parameter with its default and a comment.

    Keyed ``/**`` so it applies whatever the node is renamed or namespaced to.
    """
    core = set(estimator_field_names())
    lines = [
        "# Parameters of the attitude_estimator node, every one with its default value.",
        "# Generated by `python -m attitude_estimator.ros.node_parameters --yaml`; keep in sync.",
        "# Use: ros2 run attitude_estimator attitude_estimator --ros-args --params-file <file>",
        "# Ranges are enforced at start and on change; read-only ones are fixed at start.",
        "# At runtime: ros2 param set /attitude_estimator use_ekf false",
        "/**:",
        "  ros__parameters:",
    ]
    section = None
    for name, default, d in parameter_declarations():
        kind = "estimator (EstimatorParameters)" if name in core else "node"
        if kind != section:
            lines.append(f"    # ---- {kind} " + "-" * (86 - len(kind)))
            section = kind
        text = d.description
        if d.additional_constraints:
            text += f"; {d.additional_constraints}"
        if d.read_only:
            text += " (read-only)"
        lines += [f"    # {line}" for line in textwrap.wrap(text, 94)]
        lines.append(f"    {name}: {_yaml_value(default)}")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(parameters_table() if "--table" in sys.argv else config_yaml(), end="")
