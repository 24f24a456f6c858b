"""The transport-fault relay's core: what goes out, when, and how often."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rcm_control.exceptions import ConfigError
from rcm_control.faults.corrupt import Corruption, corrupt_image, corrupt_joints
from rcm_control.relay import Relay, RelayConfig, relay_config


def _cfg(**kw: object) -> RelayConfig:
    return relay_config(dict(kw), RelayConfig.from_yaml())


def _run(relay: Relay[int], n: int, period: float, t_end: float) -> list[tuple[float, int]]:
    """Send 0..n-1 every ``period`` s; poll every 0.1 ms until t_end; (release time, payload)."""
    out: list[tuple[float, int]] = []
    steps = round(t_end / 1e-4)
    for k in range(steps + 1):
        t = k * 1e-4
        i = round(t / period)
        if abs(t - i * period) < 5e-5 and i < n:
            relay.receive(i, t)
        out.extend((t, r.payload) for r in relay.due(t))
    return out


def test_inactive_relay_forwards_everything_in_order_at_once() -> None:
    relay: Relay[int] = Relay(_cfg(delay_s=0.05, drop_fraction=0.5, duplicate_fraction=0.5))
    out = _run(relay, 50, 0.01, 0.6)
    assert [p for _, p in out] == list(range(50))
    assert all(abs(t - p * 0.01) < 1e-9 for t, p in out)


def test_delay_shifts_every_message_by_the_configured_latency() -> None:
    relay: Relay[int] = Relay(_cfg(delay_s=0.05))
    relay.set_active(True)
    out = _run(relay, 20, 0.01, 0.5)
    assert [p for _, p in out] == list(range(20))
    lags = [t - p * 0.01 for t, p in out]
    assert min(lags) == pytest.approx(0.05, abs=1.1e-4) and max(lags) == pytest.approx(
        0.05, abs=1.1e-4
    )


def test_next_due_is_the_earliest_queued_release() -> None:
    relay: Relay[int] = Relay(_cfg(delay_s=0.05))
    assert relay.next_due() is None
    relay.set_active(True)
    relay.receive(0, 1.0)
    relay.receive(1, 1.01)
    assert relay.next_due() == pytest.approx(1.05)
    relay.due(1.05)
    assert relay.next_due() == pytest.approx(1.06)
    relay.due(1.06)
    assert relay.next_due() is None


def test_drop_and_duplicate_shares_match_their_fractions() -> None:
    n = 4000
    relay: Relay[int] = Relay(_cfg(drop_fraction=0.2, duplicate_fraction=0.1, seed=7))
    relay.set_active(True)
    sent = []
    for i in range(n):
        relay.receive(i, float(i))
        sent.extend(r.payload for r in relay.due(float(i)))
    kept = set(sent)
    # binomial std of the dropped share over 4000 draws: 0.0063; 5 sigma
    assert abs((n - len(kept)) / n - 0.2) < 0.032
    dup = len(sent) - len(kept)
    assert abs(dup / len(kept) - 0.1) < 0.025
    assert relay.counts.dropped == n - len(kept) and relay.counts.duplicated == dup


def test_reordered_message_goes_out_right_after_its_successor() -> None:
    relay: Relay[int] = Relay(_cfg(reorder_fraction=1.0))
    relay.set_active(True)
    sent = []
    for i in range(6):
        relay.receive(i, float(i))
        sent.extend(r.payload for r in relay.due(float(i)))
    assert sent == [1, 0, 3, 2, 5, 4]
    relay.receive(6, 6.0)  # held back; clearing the fault releases it
    relay.set_active(False)
    assert [r.payload for r in relay.due(6.0)] == [6]


def test_stop_sends_nothing_and_recovers_when_cleared() -> None:
    relay: Relay[int] = Relay(_cfg(mode="stop"))
    relay.set_active(True)
    for i in range(5):
        relay.receive(i, float(i))
    assert relay.due(10.0) == [] and relay.counts.dropped == 5
    relay.set_active(False)
    relay.receive(9, 11.0)
    assert [r.payload for r in relay.due(11.0)] == [9]


def test_freeze_repeats_the_last_payload_with_the_new_messages_stamps() -> None:
    relay: Relay[str] = Relay(_cfg(mode="freeze"))
    relay.receive("a", 0.0)
    relay.due(0.0)
    relay.set_active(True)
    relay.receive("b", 1.0)
    relay.receive("c", 2.0)
    out = relay.due(2.0)
    assert [(r.payload, r.stamp_from, r.frozen) for r in out] == [
        ("a", "b", True),
        ("a", "c", True),
    ]


def test_stamp_offset_applies_only_while_the_fault_is_active() -> None:
    relay: Relay[int] = Relay(_cfg(stamp_offset_s=-0.5))
    relay.receive(0, 0.0)
    relay.set_active(True)
    relay.receive(1, 1.0)
    assert [(r.payload, r.stamp_offset_s) for r in relay.due(1.0)] == [(0, 0.0), (1, -0.5)]


@pytest.mark.parametrize(
    ("key", "value"),
    [("mode", "explode"), ("drop_fraction", 1.5), ("delay_s", -0.1), ("colour", "red")],
)
def test_bad_settings_are_refused_naming_the_key(key: str, value: object) -> None:
    with pytest.raises(ConfigError, match=key):
        relay_config({key: value})


def test_shipped_relay_is_transparent() -> None:
    cfg = RelayConfig.from_yaml()
    assert cfg.mode == "disturb" and cfg.corrupt == "none"
    assert all(
        getattr(cfg, f.name) == 0.0
        for f in dataclasses.fields(cfg)
        if f.name not in ("mode", "seed", "corrupt")
    )


def test_corruption_applies_only_while_the_fault_is_active() -> None:
    relay: Relay[int] = Relay(_cfg(corrupt="black"))
    assert relay.corruption() is Corruption.NONE
    relay.set_active(True)
    assert relay.corruption() is Corruption.BLACK


def test_image_corruptions() -> None:
    img = np.random.default_rng(0).integers(0, 256, (40, 60, 3), dtype=np.uint8)
    assert not corrupt_image(img, Corruption.BLACK, 0).any()
    assert (corrupt_image(img, Corruption.SATURATED, 0) == 255).all()
    blurred = corrupt_image(img, Corruption.BLUR, 9).astype(float)
    assert blurred.std() < 0.5 * img.astype(float).std()  # a 9x9 box divides noise std by ~9
    assert corrupt_image(img, Corruption.NONE, 0) is img


def test_joint_corruptions() -> None:
    names = ["yaw", "pitch", "insertion"]
    q = np.array([0.1, 0.2, 0.1])
    n, v = corrupt_joints(names, q, Corruption.NAN, 1, 0.0)
    assert n == names and np.isnan(v[1]) and np.isfinite(v[[0, 2]]).all()
    n, v = corrupt_joints(names, q, Corruption.JUMP, 2, 0.01)
    assert v[2] == pytest.approx(0.11) and v[0] == q[0]
    n, v = corrupt_joints(names, q, Corruption.WRONG_NAMES, 0, 0.0)
    assert n == ["pitch", "yaw", "insertion"]
    n, v = corrupt_joints(names, q, Corruption.SHORT, 0, 0.0)
    assert n == names[:2] and len(v) == 2
    assert q.tolist() == [0.1, 0.2, 0.1]  # the input is never changed
