"""Finding and reading the YAML files in ``config/``.

Search order for the config directory: an explicit argument, ``$RCM_CONTROL_CONFIG_DIR``, the
source tree (``<repo>/config``, used by editable installs, which do not install data files),
``<prefix>/share/rcm_control/config`` for every prefix in ``$AMENT_PREFIX_PATH`` (colcon), and
``sys.prefix/share/rcm_control/config`` (``pip install .``).
"""

from __future__ import annotations

import dataclasses
import os
import sys
import typing
from pathlib import Path
from typing import Any

import yaml

from rcm_control.exceptions import ConfigError
from rcm_control.validation import require_range

PACKAGE = "rcm_control"
ENV_CONFIG_DIR = "RCM_CONTROL_CONFIG_DIR"


def config_dir(explicit: str | os.PathLike[str] | None = None) -> Path:
    """Return the directory holding the package's YAML files.

    Raises:
        ConfigError: no candidate directory exists.
    """
    candidates: list[Path] = []
    if explicit is not None:
        candidates.append(Path(explicit))
    if os.environ.get(ENV_CONFIG_DIR):
        candidates.append(Path(os.environ[ENV_CONFIG_DIR]))
    candidates.append(Path(__file__).resolve().parent.parent / "config")
    for prefix in filter(None, os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)):
        candidates.append(Path(prefix) / "share" / PACKAGE / "config")
    candidates.append(Path(sys.prefix) / "share" / PACKAGE / "config")
    for c in candidates:
        if (c / "kinematics.yaml").is_file():
            return c
    raise ConfigError(
        "config_dir", [str(c) for c in candidates], "no directory holds kinematics.yaml"
    )


def resolve(name: str | os.PathLike[str], subdir: str = "", directory: Path | None = None) -> Path:
    """Turn a config name (``psm_classic``) or a path (``/x/y.yaml``) into an existing file path.

    Raises:
        ConfigError: the file does not exist.
    """
    p = Path(name)
    if p.suffix in (".yaml", ".yml") and p.is_file():
        return p
    base = (directory or config_dir()) / subdir
    for cand in (base / f"{name}.yaml", base / str(name)):
        if cand.is_file():
            return cand
    raise ConfigError(f"{subdir or 'config'} file", str(name), f"not found under {base}")


def load_yaml(
    name: str | os.PathLike[str], subdir: str = "", node: str | None = None
) -> dict[str, Any]:
    """Read a YAML file into a dict.

    If ``node`` is given, and the file has the ROS 2 ``<node>: {ros__parameters: ...}`` layout,
    return the parameters of that node.

    Raises:
        ConfigError: missing file, unparsable YAML, not a mapping, or no such node section.
    """
    path = resolve(name, subdir)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise ConfigError(str(path), None, f"invalid YAML: {err}") from err
    if not isinstance(data, dict):
        raise ConfigError(str(path), data, "top level must be a mapping")
    if node is None:
        return data
    section = data.get(node, data.get("/**"))
    if not isinstance(section, dict) or not isinstance(section.get("ros__parameters"), dict):
        raise ConfigError(f"{path}:{node}", section, "no '<node>: ros__parameters:' section")
    return dict(section["ros__parameters"])


def require(data: dict[str, Any], key: str, where: str) -> Any:
    """Return ``data[key]``, or raise :class:`ConfigError` naming ``where.key`` when missing."""
    if key not in data or data[key] is None:
        raise ConfigError(f"{where}.{key}", None, "missing")
    return data[key]


# ---------------------------------------------------------------------- typed config dataclasses
#: Key of the per-field metadata read by :func:`from_mapping` and by ``nodes/params.py``.
PARAM_META = "rcm_param"


def param(description: str, lo: float | None = None, hi: float | None = None) -> Any:
    """A dataclass field carrying its description (with unit) and an allowed closed range.

    The field has no default: its one home is the YAML file in ``config/``.
    """
    return dataclasses.field(
        metadata={PARAM_META: {"description": description, "lo": lo, "hi": hi}}
    )


def _coerce(key: str, value: Any, kind: Any) -> Any:
    origin = typing.get_origin(kind)
    if kind is float or kind == "float":
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(key, value, "must be a number")
        return float(value)
    if kind is int or kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(key, value, "must be an integer")
        return int(value)
    if kind is bool or kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(key, value, "must be true or false")
        return value
    if kind is str or kind == "str":
        if not isinstance(value, str) or not value:
            raise ConfigError(key, value, "must be a non-empty string")
        return value
    if origin in (tuple, list):
        (inner, *_) = typing.get_args(kind) or (float,)
        if not isinstance(value, list | tuple):
            raise ConfigError(key, value, "must be a list")
        return tuple(_coerce(f"{key}[{i}]", v, inner) for i, v in enumerate(value))
    return value


def group(cls: type, description: str) -> dict[str, Any]:
    """Metadata of a dataclass field holding a nested config dataclass ``cls`` (a sub-mapping).

    Use as ``dataclasses.field(metadata=group(cls, description))``. Its keys are
    ``<field>.<key>`` in errors and, in ``nodes/params.py``, in ROS parameter names.
    """
    return {PARAM_META: {"description": description, "group": cls}}


def is_group(f: dataclasses.Field[Any]) -> bool:
    """Whether a dataclass field is a nested group (:func:`group`)."""
    return "group" in f.metadata.get(PARAM_META, {})


def from_mapping(cls: type, data: dict[str, Any], where: str) -> Any:
    """Build a config dataclass from a mapping, checking types, ranges, missing and unknown keys.

    Range checks apply to numbers and to every element of numeric tuples. A :func:`group` field
    takes a nested mapping, built recursively (errors name ``where.group.key``).

    Raises:
        ConfigError: naming ``where.key`` and the bad value.
    """
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(
            f"{where}.{unknown[0]}", data[unknown[0]], f"unknown key (known: {sorted(fields)})"
        )
    values: dict[str, Any] = {}
    for name, f in fields.items():
        key = f"{where}.{name}"
        if name not in data or data[name] is None:
            if f.default is not dataclasses.MISSING:
                continue
            raise ConfigError(key, None, "missing")
        meta = f.metadata.get(PARAM_META, {})
        if is_group(f):
            if not isinstance(data[name], dict):
                raise ConfigError(key, data[name], "must be a mapping (a group of settings)")
            values[name] = from_mapping(meta["group"], data[name], key)
            continue
        value = _coerce(key, data[name], hints[name])
        for i, x in enumerate(value if isinstance(value, tuple) else (value,)):
            if isinstance(x, float | int) and not isinstance(x, bool):
                k = f"{key}[{i}]" if isinstance(value, tuple) else key
                require_range(k, x, meta.get("lo"), meta.get("hi"))
        values[name] = value
    return cls(**values)


def from_node_yaml(cls: type, name: str, node: str, **overrides: Any) -> Any:
    """``cls`` built from the keys of ``config/<name>.yaml`` (node ``node``) that are its fields.

    For the config objects a node assembles from its parameters (e.g. the supervisor's keys of
    config/controller_node.yaml); ``overrides`` replace single values (tests, tools).

    Raises:
        ConfigError: as :func:`from_mapping`.
    """
    data = load_yaml(name, node=node)
    names = {f.name for f in dataclasses.fields(cls)}
    picked = {k: v for k, v in data.items() if k in names} | overrides
    return from_mapping(cls, picked, f"{name}.{node}")
