"""Config search, typed config dataclasses (missing, unknown, mistyped, out-of-range values)."""

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from rcm_control.config import from_mapping, group, load_yaml, param
from rcm_control.exceptions import ConfigError
from rcm_control.linalg import exp3, matrix_to_quat, quat_to_matrix


@dataclass(frozen=True)
class Example:
    rate_hz: float = param("rate [Hz]", 1.0, 1000.0)
    cycles: int = param("cycles [-]", 1, 10)
    topic: str = param("topic name")
    gains: tuple[float, ...] = param("gains [1/s]", 0.0, 5.0)
    enabled: bool = param("switch")


GOOD = {"rate_hz": 200, "cycles": 3, "topic": "servo_jv", "gains": [1, 2.5], "enabled": True}


def test_from_mapping_coerces_and_builds():
    cfg = from_mapping(Example, GOOD, "ex")
    assert cfg.rate_hz == 200.0 and isinstance(cfg.rate_hz, float)
    assert cfg.gains == (1.0, 2.5)


@pytest.mark.parametrize(
    ("change", "key", "match"),
    [
        ({"rate_hz": 0.5}, "ex.rate_hz", ">= 1.0"),
        ({"rate_hz": "fast"}, "ex.rate_hz", "number"),
        ({"rate_hz": float("nan")}, "ex.rate_hz", "finite"),
        ({"cycles": 2.5}, "ex.cycles", "integer"),
        ({"gains": [1.0, 9.0]}, "ex.gains[1]", "<= 5.0"),
        ({"topic": ""}, "ex.topic", "non-empty"),
        ({"enabled": "yes"}, "ex.enabled", "true or false"),
        ({"typo_hz": 3}, "ex.typo_hz", "unknown key"),
        ({"cycles": None}, "ex.cycles", "missing"),
    ],
)
def test_from_mapping_rejects_bad_values(change, key, match):
    with pytest.raises(ConfigError, match=match) as err:
        from_mapping(Example, {**GOOD, **change}, "ex")
    assert err.value.key == key


@dataclass(frozen=True)
class Nested:
    name: str = param("name")
    inner: Example = field(metadata=group(Example, "a group"))


def test_nested_groups_build_and_name_their_keys():
    cfg = from_mapping(Nested, {"name": "n", "inner": GOOD}, "node")
    assert cfg.inner.rate_hz == 200.0 and cfg.inner.gains == (1.0, 2.5)
    with pytest.raises(ConfigError, match=r">= 1\.0") as err:
        from_mapping(Nested, {"name": "n", "inner": {**GOOD, "rate_hz": 0.5}}, "node")
    assert err.value.key == "node.inner.rate_hz"
    with pytest.raises(ConfigError, match="unknown key") as err:
        from_mapping(Nested, {"name": "n", "inner": {**GOOD, "typo": 1}}, "node")
    assert err.value.key == "node.inner.typo"
    with pytest.raises(ConfigError, match="mapping") as err:
        from_mapping(Nested, {"name": "n", "inner": 3}, "node")
    assert err.value.key == "node.inner"
    with pytest.raises(ConfigError, match="missing") as err:
        from_mapping(Nested, {"name": "n"}, "node")
    assert err.value.key == "node.inner"


def test_shipped_tracker_config_is_grouped():
    """config/tracker.yaml: every group on one screen, errors name rcm_tracker.<group>.<key>."""
    from rcm_control.tracking.config import TRACKER_NODE, TrackerConfig

    data = load_yaml("tracker", node=TRACKER_NODE)
    cfg = TrackerConfig.from_yaml()
    for name, section in data.items():
        assert isinstance(section, dict) and len(section) <= 30, name
        assert set(section) == set(vars(getattr(cfg, name))), name
    data["detection"]["marker_min_area"] = -1.0
    with pytest.raises(ConfigError) as err:
        from_mapping(TrackerConfig, data, TRACKER_NODE)
    assert err.value.key == "rcm_tracker.detection.marker_min_area"


def test_load_yaml_node_section(tmp_path):
    p = tmp_path / "n.yaml"
    p.write_text("my_node:\n  ros__parameters:\n    rate_hz: 5.0\n")
    assert load_yaml(p, node="my_node") == {"rate_hz": 5.0}
    with pytest.raises(ConfigError, match="ros__parameters"):
        load_yaml(p, node="other_node")
    p.write_text("a: [1, 2\n")
    with pytest.raises(ConfigError, match="invalid YAML"):
        load_yaml(p)


def test_quaternion_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(20):
        R = exp3(rng.normal(size=3))
        q = matrix_to_quat(R)
        assert abs(np.linalg.norm(q) - 1.0) < 1e-12
        np.testing.assert_allclose(quat_to_matrix(q), R, atol=1e-12)
    # ROS order is (x, y, z, w): 90 deg about z
    np.testing.assert_allclose(
        quat_to_matrix([0, 0, np.sqrt(0.5), np.sqrt(0.5)]),
        [[0, -1, 0], [1, 0, 0], [0, 0, 1]],
        atol=1e-12,
    )


def _rss_mb():
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return None


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs Linux /proc")
def test_matrix_to_quat_keeps_no_memory():
    # eigenpy's Quaternion(R) leaked ~80 B per row-major R (the mock's 4 poses per 100 Hz step:
    # 1.8 MB/min); 100000 calls on such a view leaked ~7.6 MB, allowed here: 2 MB
    T = np.eye(4)
    for _ in range(1000):
        matrix_to_quat(T[:3, :3])
    before = _rss_mb()
    for _ in range(100_000):
        matrix_to_quat(T[:3, :3])
    grown = _rss_mb() - before
    assert grown < 2.0, f"matrix_to_quat: resident memory grew {grown:.1f} MB in 100000 calls"
