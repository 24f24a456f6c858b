"""``rcm-replay BAG`` (offline): tracker over a synthetic recording, output bag and report."""

import numpy as np
import pytest
import yaml

from rcm_control.bag.offline import REPORT_FILE, OfflineSettings
from rcm_control.bag.reader import BagReader
from rcm_control.bag.replay_cli import main as replay_main
from rcm_control.bag.synthetic import SessionSpec, record_mock_session
from rcm_control.camera import StereoCamera, load_hand_eye
from rcm_control.config import from_mapping, load_yaml
from rcm_control.kinematics import PsmKinematics
from rcm_control.mock_psm import MockPsm, MockPsmConfig
from rcm_control.tracking.render import RenderConfig, StereoRenderer

pytestmark = [pytest.mark.ros, pytest.mark.slow]
SPEC = SessionSpec(1_700_000_000 * 10**9, 100, 10_000_000, 5, (0.05, 0.0, 0.0, 0.2, 0.0, 0.0))


def test_rcm_replay_offline_tracks_and_reports(tmp_path, capsys):
    kin = PsmKinematics.from_config()
    p = load_yaml("mock_psm", node="mock_psm")
    keys = (
        "initial_q", "initial_jaw", "reading_error", "jaw_reading_error", "command_timeout_s",
        "max_step_s",
    )  # fmt: skip
    T_c_b, T_c_bminus = load_hand_eye(p["camera_config"])
    arm = MockPsm(kin, from_mapping(MockPsmConfig, {k: p[k] for k in keys}, "mock_psm"), T_c_b)
    cam = StereoCamera.from_config(p["camera_config"])
    renderer = StereoRenderer(kin, cam, RenderConfig.from_yaml(p["camera_config"]))
    bag = tmp_path / "rec"
    s = OfflineSettings.from_config()
    record_mock_session(bag, arm, renderer, cam, T_c_bminus, s, SPEC, np.random.default_rng(0))
    assert replay_main(["rcm-replay", str(bag)]) == 0
    out = capsys.readouterr().out
    assert "vs ground truth (" in out and "x real time" in out
    report = yaml.safe_load((tmp_path / "rec_replay" / REPORT_FILE).read_text())
    assert report["frames"] == 20 and report["tracked"] > 0
    with BagReader(tmp_path / "rec_replay") as r:
        assert r.topics[s.tool_pose_topic].count == report["tracked"]
    assert replay_main(["rcm-replay", str(bag)]) == 1  # output exists: refuses to overwrite
    assert "exists" in capsys.readouterr().err
    out_ctl = tmp_path / "with_controller"
    assert replay_main(["rcm-replay", str(bag), "--controller", "--output", str(out_ctl)]) == 0
    assert "open-loop commands:" in capsys.readouterr().out
    report = yaml.safe_load((out_ctl / REPORT_FILE).read_text())
    assert report["commands"] > 0 and report["command_status"]["no_goal"] > 0  # no goal recorded
