"""The bag tools on the real dVRK recordings of ``../shared/data/real-dvrk/`` (skipped without them).

Every feature used here is also tested on fixtures of the same shape (test_bag_formats.py,
test_bag_convert.py, test_kinematics_check.py); these tests only run where the real files are:
``RCM_REAL_DVRK_DIR``, or ``shared/data/real-dvrk`` beside the checkout or one of its parents.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from rcm_control.bag import cli, replay_cli
from rcm_control.bag.convert import convert
from rcm_control.bag.kinematics_check import KinematicsCheckConfig, run_check
from rcm_control.bag.reader import BagReader

BAGS = ("psm2_compliance_trajectory", "psm2_pitch_trajectory_01", "psm2_pitch_trajectory_02")
TOPICS = {"measured_js", "setpoint_js", "measured_cp", "setpoint_cp", "measured_cv"}


def _data_dir() -> Path | None:
    if os.environ.get("RCM_REAL_DVRK_DIR"):
        return Path(os.environ["RCM_REAL_DVRK_DIR"])
    here = Path(__file__).resolve()
    for parent in here.parents:
        cand = parent / "shared" / "data" / "real-dvrk"
        if cand.is_dir():
            return cand
    return None


DATA = _data_dir()
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        DATA is None or not (DATA / f"{BAGS[0]}.bag").is_file(),
        reason="real dVRK recordings not found (set RCM_REAL_DVRK_DIR or provide ../shared/data/real-dvrk)",
    ),
]


def _bag(name: str) -> Path:
    assert DATA is not None
    return DATA / f"{name}.bag"


@pytest.mark.parametrize("name", BAGS)
def test_info_check_and_convert(tmp_path, name, capsys):
    bag = _bag(name)
    assert cli.main(["info", str(bag)]) == 0
    out = capsys.readouterr().out
    assert "format:   rosbag1" in out and "arms:     PSM2" in out
    with BagReader(bag) as r:
        assert {t.split("/")[-1] for t in r.topics} == TOPICS
        count = r.message_count
    assert replay_cli.main(["rcm-replay", str(bag), "--check"]) == 0
    assert f"{count} messages" in capsys.readouterr().out
    rep = convert(bag, tmp_path / "mcap")
    assert rep.message_count == count
    decoded = 0
    for f in sorted((tmp_path / "mcap").glob("*.mcap")):
        with f.open("rb") as fh:
            for _, channel, _, msg in make_reader(
                fh, decoder_factories=[DecoderFactory()]
            ).iter_decoded_messages():
                decoded += 1
                assert channel.topic.startswith("/PSM2/") and msg.header.stamp.sec > 0
    assert decoded == count


@pytest.mark.parametrize("name", BAGS)
def test_console_poses_match_the_model(name):
    rep = run_check(_bag(name), arm_file="psm_classic", tool="lnd_400006")
    cfg = KinematicsCheckConfig.from_yaml()
    assert rep.frame_id == "ECM" and rep.arm == "PSM2"
    assert rep.measured.residuals.n > 1000
    assert not rep.wrong_model
    assert rep.measured.residuals.position_median_m < 0.1 * cfg.large_position_m


def test_csv_logs_name_their_tools():
    assert DATA is not None
    rep = run_check(DATA / "psm_lnd400006_fk.csv", arm_file="psm_classic", tool="lnd_400006")
    assert not rep.wrong_model
    rep = run_check(DATA / "psm_lnd420006_fk.csv", arm_file="psm_classic", tool="lnd_400006")
    assert rep.wrong_model
    assert rep.candidates[0].model == "psm_classic + lnd_420006"
