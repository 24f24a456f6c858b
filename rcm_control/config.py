"""Finding and reading the YAML files in ``config/``.

Search order for the config directory: an explicit argument, ``$RCM_CONTROL_CONFIG_DIR``, the
source tree (``<repo>/config``, used by editable installs, which do not install data files),
``<prefix>/share/rcm_control/config`` for every prefix in ``$AMENT_PREFIX_PATH`` (colcon), and
``sys.prefix/share/rcm_control/config`` (``pip install .``).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

import yaml

from rcm_control.exceptions import ConfigError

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
