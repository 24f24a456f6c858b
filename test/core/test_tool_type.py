"""The console tool-name table and the check against the configured tool."""

import pytest

from rcm_control.config import resolve
from rcm_control.tool_type import (
    ToolMismatchError,
    UnknownToolError,
    check_tool,
    normalise,
    tool_for,
    tool_table,
)


def test_every_entry_names_an_existing_tool_file():
    table = tool_table()
    assert table["LARGE_NEEDLE_DRIVER:400006"] == "lnd_400006"
    for tool in table.values():
        assert resolve(tool, "tool").is_file()


def test_matching_tool_passes_with_or_without_revision_suffix():
    check_tool("LARGE_NEEDLE_DRIVER:400006", "lnd_400006")
    check_tool("LARGE_NEEDLE_DRIVER:400006[..] ", "lnd_400006")
    check_tool("LARGE_NEEDLE_DRIVER:420006", "config/tool/lnd_420006.yaml")
    assert normalise(" LARGE_NEEDLE_DRIVER:420006[03]") == "LARGE_NEEDLE_DRIVER:420006"


def test_mismatch_names_both():
    with pytest.raises(ToolMismatchError) as err:
        check_tool("LARGE_NEEDLE_DRIVER:420006", "lnd_400006")
    assert err.value.console_name == "LARGE_NEEDLE_DRIVER:420006"
    assert err.value.configured_tool == "lnd_400006"
    assert err.value.expected_tool == "lnd_420006"
    assert "LARGE_NEEDLE_DRIVER:420006" in str(err.value) and "lnd_400006" in str(err.value)


def test_unknown_console_name_lists_the_known_ones():
    with pytest.raises(UnknownToolError) as err:
        tool_for("PROGRASP_FORCEPS:420093")
    assert err.value.console_name == "PROGRASP_FORCEPS:420093"
    assert "LARGE_NEEDLE_DRIVER:400006" in err.value.known
    assert "LARGE_NEEDLE_DRIVER:400006" in str(err.value)
    with pytest.raises(UnknownToolError):
        check_tool("", "lnd_400006")
