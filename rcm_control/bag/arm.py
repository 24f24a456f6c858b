"""The dVRK arm a bag was recorded from: its topic namespace (``/PSM1``, ``/PSM2``, ...).

dVRK topics are ``/<arm>/<command>`` (``/PSM2/measured_js``). The project's configs name
``/PSM1/...``; :func:`retarget` moves such a topic to the arm a bag holds, and :func:`find_arm`
finds that arm from the bag's topics or checks the one given.
"""

from __future__ import annotations

import re
from collections.abc import Iterable

from rcm_control.exceptions import BagError

_ARM = re.compile(r"^/((?:PSM|ECM|MTM[LR]?)\d*)/")
#: The prefix pattern :func:`retarget` replaces (a PSM namespace).
_PSM_PREFIX = re.compile(r"^/PSM\d+/")


def arm_namespaces(topics: Iterable[str]) -> list[str]:
    """The PSM namespaces (``PSM1``, ``PSM2``, ...) of a list of topics, sorted."""
    found = {m.group(1) for t in topics if (m := _ARM.match(t))}
    return sorted(a for a in found if a.startswith("PSM"))


def find_arm(topics: Iterable[str], arm: str | None, path: str) -> str:
    """Return the PSM a bag holds: ``arm`` if given (and present), else the only one found.

    Raises:
        BagError: the given arm has no topic in the bag, or the bag holds no or several PSMs
            (then ``--arm`` must name one).
    """
    names = arm_namespaces(topics)
    if arm is not None:
        arm = arm.strip("/")
        if arm not in names:
            raise BagError(path, f"no /{arm}/ topics; PSM namespaces in the bag: {names}")
        return arm
    if len(names) != 1:
        raise BagError(path, f"PSM namespaces in the bag: {names}; give one with --arm")
    return names[0]


def retarget(topic: str, arm: str) -> str:
    """``/PSM1/measured_js`` -> ``/<arm>/measured_js``; other topics are returned unchanged."""
    return _PSM_PREFIX.sub(f"/{arm}/", topic, count=1)
