"""The console's tool names and the tool files that model them (``config/tool_types.yaml``).

The dVRK console publishes the tool it drives on ``/<arm>/tool_type`` (``std_msgs/String``), as
``<NAME>:<model>`` (e.g. ``LARGE_NEEDLE_DRIVER:400006``), sometimes with a revision suffix in
brackets (``LARGE_NEEDLE_DRIVER:400006[..]``). A tool file other than the one of the console's tool
means wrong kinematics: :func:`check_tool` refuses it.
"""

from __future__ import annotations

import re

from rcm_control.config import load_yaml, require
from rcm_control.exceptions import ConfigError, RcmError

_SUFFIX = re.compile(r"\[[^\]]*\]$")


class ToolMismatchError(RcmError):
    """The console's tool is not the configured one.

    Attributes:
        console_name: the console's tool name (as received).
        configured_tool: the configured tool file (``config/tool/<name>.yaml``).
        expected_tool: the tool file that models the console's tool.
    """

    def __init__(self, console_name: str, configured_tool: str, expected_tool: str) -> None:
        self.console_name, self.configured_tool = console_name, configured_tool
        self.expected_tool = expected_tool
        super().__init__(
            f"the console uses tool {console_name!r} (config/tool/{expected_tool}.yaml) but "
            f"the configured tool is {configured_tool!r}"
        )


class UnknownToolError(RcmError):
    """The console's tool name is not in the table.

    Attributes:
        console_name: the name received.
        known: the console names the table knows.
    """

    def __init__(self, console_name: str, known: list[str]) -> None:
        self.console_name, self.known = console_name, sorted(known)
        super().__init__(
            f"unknown console tool {console_name!r}; known: {self.known} "
            "(add it to config/tool_types.yaml with a tool file that models it)"
        )


def normalise(console_name: str) -> str:
    """The table key of a console name: whitespace and a ``[..]`` revision suffix removed."""
    return _SUFFIX.sub("", console_name.strip()).strip()


def tool_table(name: str = "tool_types") -> dict[str, str]:
    """Console name -> tool file name, from ``config/<name>.yaml``.

    Raises:
        ConfigError: missing section or a value that is not a non-empty string.
    """
    table = require(load_yaml(name), "tool_types", name)
    if not isinstance(table, dict) or not table:
        raise ConfigError(f"{name}.tool_types", table, "must be a non-empty mapping")
    for k, v in table.items():
        if not isinstance(v, str) or not v:
            raise ConfigError(f"{name}.tool_types.{k}", v, "must be a tool file name")
    return {str(k): str(v) for k, v in table.items()}


def tool_for(console_name: str, table: dict[str, str] | None = None) -> str:
    """The tool file that models ``console_name``.

    Raises:
        UnknownToolError: not in the table (the error lists the known names).
    """
    table = tool_table() if table is None else table
    key = normalise(console_name)
    if key not in table:
        raise UnknownToolError(console_name, list(table))
    return table[key]


def check_tool(
    console_name: str, configured_tool: str, table: dict[str, str] | None = None
) -> None:
    """Raise unless ``configured_tool`` (a config/tool name or path) models the console's tool.

    Raises:
        UnknownToolError: the console name is not in the table.
        ToolMismatchError: naming both tools.
    """
    expected = tool_for(console_name, table)
    configured = re.sub(r"\.ya?ml$", "", configured_tool.rsplit("/", 1)[-1])
    if configured != expected:
        raise ToolMismatchError(console_name, configured_tool, expected)
