"""Config dataclass <-> ROS parameters.

Each field of a node's config dataclass (see :func:`rcm_control.config.param`) becomes a read-only
ROS parameter with its description and range; the shipped ``config/<node>.yaml`` provides the
defaults and ``--ros-args --params-file`` / ``-p`` override them. A value out of its range makes
start-up fail with ``InvalidParameterValueException``; other defects raise
:class:`~rcm_control.exceptions.ConfigError` from the dataclass.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Any, TypeVar

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter

from rcm_control.config import PARAM_META, from_mapping, is_group, load_yaml
from rcm_control.exceptions import ConfigError

C = TypeVar("C")

_TYPES = {
    float: Parameter.Type.DOUBLE,
    int: Parameter.Type.INTEGER,
    bool: Parameter.Type.BOOL,
    str: Parameter.Type.STRING,
}
_ARRAY_TYPES = {
    float: Parameter.Type.DOUBLE_ARRAY,
    int: Parameter.Type.INTEGER_ARRAY,
    str: Parameter.Type.STRING_ARRAY,
    bool: Parameter.Type.BOOL_ARRAY,
}


def shipped_defaults(file: str, node_name: str) -> dict[str, Any]:
    """Parameters of ``node_name`` in the shipped ``config/<file>.yaml``."""
    return load_yaml(file, node=node_name)


def declare_config(node: Node, cls: type[C], defaults: dict[str, Any]) -> C:
    """Declare every field of ``cls`` as a parameter of ``node`` and build the validated config.

    A nested group (:func:`rcm_control.config.group`) is declared with dotted names
    (``detection.marker_min_area``), as ROS 2 reads nested mappings of a parameters file.

    Raises:
        rclpy.exceptions.InvalidParameterValueException: a value outside its declared range.
        ConfigError: a missing, mistyped or otherwise invalid value.
    """
    values = _declare_fields(node, cls, defaults, "")
    return from_mapping(cls, values, node.get_name())


def _declare_fields(
    node: Node, cls: type, defaults: dict[str, Any], prefix: str
) -> dict[str, Any]:
    """Declare the fields of ``cls`` under ``prefix``; their values as a (nested) mapping."""
    hints = typing.get_type_hints(cls)
    values: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        name = f"{prefix}{f.name}"
        meta = f.metadata.get(PARAM_META, {})
        if is_group(f):
            sub = defaults.get(f.name)
            if not isinstance(sub, dict):
                raise ConfigError(
                    f"{node.get_name()}.{name}", sub, "missing group in the shipped defaults"
                )
            values[f.name] = _declare_fields(node, meta["group"], sub, f"{name}.")
            continue
        kind = hints[f.name]
        origin = typing.get_origin(kind)
        inner = (typing.get_args(kind) or (float,))[0] if origin in (tuple, list) else None
        ptype = _ARRAY_TYPES[inner] if inner is not None else _TYPES.get(kind)
        if ptype is None:
            raise ConfigError(f"{node.get_name()}.{name}", kind, "unsupported parameter type")
        # dynamic typing: an int written for a float ("rate_hz: 200") is coerced by
        # from_mapping instead of failing on a type mismatch
        desc = ParameterDescriptor(
            name=name,
            read_only=True,
            dynamic_typing=True,
            description=str(meta.get("description", "")),
        )
        lo, hi = meta.get("lo"), meta.get("hi")
        if inner is None and kind is float and lo is not None and hi is not None:
            desc.floating_point_range = [
                FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)
            ]
        elif inner is None and kind is int and lo is not None and hi is not None:
            desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        default = defaults.get(f.name)
        if default is None:
            raise ConfigError(
                f"{node.get_name()}.{name}", None, "missing from the shipped defaults"
            )
        if kind is float and isinstance(default, int) and not isinstance(default, bool):
            default = float(default)
        if inner is float and isinstance(default, list):
            default = [float(x) for x in default]
        node.declare_parameter(name, default, desc)
        value = node.get_parameter(name).value
        values[f.name] = (
            value if isinstance(value, str) or not hasattr(value, "__len__") else list(value)
        )
    return values
