"""ROS parameters of the node: the estimator's fields plus the node's own settings.

Every :class:`~attitude_estimator.core.parameters.EstimatorParameters` field becomes a ROS parameter
of the same name whose descriptor (description with unit, FloatingPointRange/IntegerRange,
allowed choices) is built from the field metadata, so the two can never disagree. The node's
own parameters are listed in :data:`NODE_PARAMETERS` with the same kind of metadata.
``config/attitude_estimator.yaml`` lists all of them with their defaults (a test checks that).
"""

from __future__ import annotations

import sys
import textwrap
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
    NodeParameter("publish_imu", False, "Also publish imu/data: the input Imu with orientation "
                  "and orientation_covariance from the filter"),
    NodeParameter("publish_decimation", 1, "Publish every n-th accepted estimate (1 = all); "
                  "the filter still uses every sample", "", 1, 10000),
    NodeParameter("stale_input_timeout", 1.0, "Diagnostics WARN when no IMU message arrived "
                  "for longer than this", "s", 0.01, 3600.0),
    NodeParameter("diagnostics_period", 1.0, "Period of the /diagnostics status", "s",
                  0.05, 60.0, read_only=True),
    NodeParameter("qos_depth", 500, "History depth of the imu/data_raw subscription "
                  "(sensor-data profile otherwise): 0.5 s of a 1 kHz IMU, so a scheduler stall "
                  "loses no sample (the filter needs every one; a gap > max_dt "
                  "re-initialises)", "", 1, 100000, read_only=True),
    NodeParameter("qos_reliability", "best_effort", "Reliability of the imu/data_raw "
                  "subscription; best_effort matches every publisher, reliable only reliable "
                  "ones", choices=RELIABILITIES, read_only=True),
    NodeParameter("attitude_qos_depth", 500, "History depth of the attitude and imu/data "
                  "publishers (reliable, keep last)", "", 1, 100000, read_only=True),
    NodeParameter("executor_period", 0.05, "Fast loop of main() only: how often timers "
                  "(diagnostics), parameter services and QoS events are polled. Smaller = "
                  "quicker parameter/diagnostic response, more idle CPU; subscriptions "
                  "(imu/data_raw, /clock with use_sim_time) are waited on and served on "
                  "arrival", "s", 0.001, 1.0, read_only=True),
    NodeParameter("min_wake_interval", 0.0, "Fast loop of main() only: minimum time between "
                  "wake-ups. > 0 batches IMU messages (less CPU per message at high rates) and "
                  "adds up to this much latency; 0 = process every message on arrival", "s",
                  0.0, 0.05, read_only=True),
)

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


def validate_node_value(name: str, value: Any) -> str | None:
    """Why ``value`` is not acceptable for the node parameter ``name`` (None = fine).

    Ranges and types are already enforced by the descriptors; this checks choices.
    """
    spec = _NODE_BY_NAME.get(name)
    if spec is not None and spec.choices is not None and value not in spec.choices:
        return f"{name}: {value!r} is not one of {', '.join(spec.choices)}"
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
