"""The mock PSM's render process: the same frames as in-process, one request in flight, clean exits."""

import os
import signal
import subprocess
import sys
import time
from types import SimpleNamespace

import numpy as np
import pytest

from rcm_control.bag.images import decode_compressed
from rcm_control.camera import StereoCamera, load_hand_eye
from rcm_control.kinematics import PsmKinematics
from rcm_control.render_worker import JPEG_FORMAT_RGB8, RenderJob, RenderWorker
from rcm_control.tracking.render import RenderConfig, StereoRenderer

pytestmark = pytest.mark.slow  # starts processes (a second or more each)
#: [s] generous: a loaded 2-core machine may take long to start a Python process.
STARTUP_S = 60.0
Q = np.array([0.0, 0.0873, 0.128, 0.2618, 0.0524, -0.0349])
JAW = 0.38


def job(jpeg_quality=0, seed=3):
    cam = StereoCamera.from_config("camera")
    return RenderJob(
        "psm_classic", "lnd_400006", "camera", seed, cam.width, cam.height, jpeg_quality
    )


def started(j):
    w = RenderWorker(j)
    deadline = time.monotonic() + STARTUP_S
    while not w.ready and time.monotonic() < deadline:
        w.poll(0.1)
    assert w.ready, "the render worker did not start"
    return w


def gone(pid, timeout_s=STARTUP_S):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        try:  # our own child: reap it
            os.waitpid(pid, os.WNOHANG)
        except ChildProcessError:
            pass
        time.sleep(0.05)
    return False


def test_frames_equal_the_in_process_renderer_and_carry_the_pose_time():
    T_c_b = load_hand_eye("camera")[0]
    kin = PsmKinematics.from_config("psm_classic", "lnd_400006")
    cam = StereoCamera.from_config("camera")
    here = StereoRenderer(kin, cam, RenderConfig.from_yaml("camera"))
    rng = np.random.default_rng(3)  # the worker's seed: same noise sequence
    w = started(job(jpeg_quality=90))
    try:
        for k, q in enumerate((Q, Q + np.array([0.05, -0.02, 0.004, 0.3, 0.1, -0.1]))):
            assert w.submit(10.0 + k, q, JAW, T_c_b)
            assert not w.submit(99.0, q, JAW, T_c_b), "a second request while one is in flight"
            f = w.poll(STARTUP_S)
            assert f is not None and f.t == 10.0 + k
            left, right = here.render(q, JAW, T_c_b, rng)
            np.testing.assert_array_equal(f.left, left[:, :, ::-1])  # RGB
            np.testing.assert_array_equal(f.right, right[:, :, ::-1])
            assert not np.array_equal(f.left, f.right)
            jpeg_left = decode_compressed(SimpleNamespace(format=JPEG_FORMAT_RGB8, data=f.jpeg[0]))
            assert np.abs(jpeg_left.astype(int) - left.astype(int)).mean() < 4.0  # BGR, lossy
    finally:
        assert w.close() == 0


def test_a_hidden_tool_is_not_drawn_and_shows_again_when_visible():
    """The mock's "tool leaves the view" fault: the frame without the tool, then with it."""
    T_c_b = load_hand_eye("camera")[0]
    kin = PsmKinematics.from_config("psm_classic", "lnd_400006")
    cam = StereoCamera.from_config("camera")
    here = StereoRenderer(kin, cam, RenderConfig.from_yaml("camera"))
    rng = np.random.default_rng(3)
    w = started(job())
    try:
        frames = []
        for k, visible in enumerate((False, True)):
            assert w.submit(1.0 + k, Q, JAW, T_c_b, visible)
            f = w.poll(STARTUP_S)
            assert f is not None
            frames.append(f.left.copy())  # a view of the shared frame buffer
            left, _ = here.render(Q, JAW, T_c_b, rng, tool_visible=visible)
            np.testing.assert_array_equal(f.left, left[:, :, ::-1])
        # the tool (dark shaft, blue markers) changes a good part of the image
        changed = np.abs(frames[1].astype(int) - frames[0].astype(int)).max(axis=2) > 30
        assert changed.mean() > 0.01
    finally:
        assert w.close() == 0


def test_a_bad_pose_is_reported_and_the_worker_keeps_rendering():
    T_c_b = load_hand_eye("camera")[0]
    w = started(job())
    try:
        assert w.submit(1.0, np.full(6, np.nan), JAW, T_c_b)
        assert w.poll(STARTUP_S) is None
        deadline = time.monotonic() + STARTUP_S
        while w.busy and time.monotonic() < deadline:
            w.poll(0.1)
        assert "q_true" in w.last_error and "t=1.000000" in w.last_error
        assert w.submit(2.0, Q, JAW, T_c_b)
        f = w.poll(STARTUP_S)
        assert f is not None and f.t == 2.0 and f.jpeg is None
    finally:
        assert w.close() == 0
    assert w.proc.poll() == 0


PARENT = """
import sys, time
from rcm_control.render_worker import RenderJob, RenderWorker
w = RenderWorker(RenderJob("psm_classic", "lnd_400006", "camera", 0, {w}, {h}, 0))
while not w.ready:
    w.poll(0.1)
print(w.proc.pid, flush=True)
time.sleep(600)
"""


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_the_worker_exits_when_its_parent_dies(sig, tmp_path):
    cam = StereoCamera.from_config("camera")
    script = tmp_path / "parent.py"
    script.write_text(PARENT.format(w=cam.width, h=cam.height))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, env=env)
    try:
        line = parent.stdout.readline()
        assert line, "the parent script printed no worker pid"
        child = int(line)
        os.kill(child, 0)  # running
        parent.send_signal(sig)
        parent.wait(STARTUP_S)
        assert gone(child), f"render worker {child} outlived its parent ({sig.name})"
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()


def test_sigint_to_the_process_group_leaves_the_worker_to_its_parent():
    T_c_b = load_hand_eye("camera")[0]
    w = started(job())
    try:
        w.proc.send_signal(signal.SIGINT)  # what a terminal's Ctrl+C sends to every process
        time.sleep(0.5)
        assert w.proc.poll() is None
        assert w.submit(3.0, Q, JAW, T_c_b)
        assert w.poll(STARTUP_S) is not None
    finally:
        assert w.close() == 0
