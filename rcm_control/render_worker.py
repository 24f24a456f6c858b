r"""The mock PSM's stereo renderer in a process of its own: poses in, images out.

Rendering a 30 Hz stereo pair costs about a third of a core, most of it Python holding the GIL;
in the node's process it delays the arm's 100 Hz ``measured_js``. :class:`RenderWorker` runs
:class:`rcm_control.tracking.render.StereoRenderer` in a child process that imports only the core
(``python -m rcm_control.render_worker``; a ``multiprocessing`` "spawn" child would import the
node's ``__main__`` module, and with it rclpy, and a fork of a process running rclpy's threads
is unsafe). Requests (pose time ``t`` [s], true joints (n,), jaw [rad], ``T_c_b`` (4, 4)) go
through a socket pair as pickles; the two images come back in a shared anonymous memory file
(``memfd``), ``2 x H x W x 3`` bytes, the left then the right image, RGB (``rgb8``) and
optionally JPEG bytes of both through the socket. At most one request is in flight: the caller
submits the newest pose when the worker is idle, so a slow frame is never queued behind.

Shutdown: the worker exits on a ``stop`` request, when its socket closes (the parent exited,
even by SIGKILL) or on SIGTERM; it ignores SIGINT, which a terminal sends to the whole process
group, and leaves the parent to stop it.
"""

from __future__ import annotations

import argparse
import json
import mmap
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from multiprocessing.connection import Connection
from typing import Any

import numpy as np
import numpy.typing as npt

from rcm_control.exceptions import RcmError

Image = npt.NDArray[np.uint8]
#: ``format`` of a JPEG of an rgb8 image, as image_transport's compressed plugin writes it.
JPEG_FORMAT_RGB8 = "rgb8; jpeg compressed bgr8"
#: Colour channels of the images in the shared memory.
CHANNELS = 3


class RenderWorkerError(RcmError):
    """The render process could not start or died; carries its exit code (None if running)."""

    def __init__(self, reason: str, exit_code: int | None) -> None:
        super().__init__(f"render worker: {reason} (exit code {exit_code})")
        self.exit_code = exit_code


@dataclass(frozen=True)
class RenderJob:
    """What the worker builds its renderer from (the mock node's parameters)."""

    arm: str  # config/arm/<arm>.yaml
    tool: str  # config/tool/<tool>.yaml
    camera_config: str  # cameras and renderer look
    seed: int  # [-] seed of the per-frame noise
    width: int  # [px] image width per eye
    height: int  # [px] image height per eye
    jpeg_quality: int  # [1-100] JPEG quality of the compressed copies; 0 = none


@dataclass(frozen=True)
class Frame:
    """One rendered stereo pair; ``left``/``right`` are views valid until the next submit."""

    t: float  # [s] time of the pose it shows
    left: Image  # (H, W, 3) RGB
    right: Image  # (H, W, 3) RGB
    jpeg: tuple[bytes, bytes] | None  # JPEG of left and right, if asked for
    render_s: float  # [s] time the worker spent on it


class RenderWorker:
    """Parent side of the render process; see the module docstring.

    Args:
        job: what to render with.
        python: interpreter of the child (this one by default).
    """

    def __init__(self, job: RenderJob, python: str = sys.executable) -> None:
        self.job = job
        self.shape = (job.height, job.width, CHANNELS)
        size = 2 * int(np.prod(self.shape))
        self._fd = os.memfd_create("mock_psm_frames")
        os.ftruncate(self._fd, size)
        self._mem = mmap.mmap(self._fd, size)
        pair = np.frombuffer(self._mem, dtype=np.uint8).reshape(2, *self.shape)
        self._left, self._right = pair[0], pair[1]
        parent, child = socket.socketpair()
        self._conn = Connection(parent.detach())
        child_fd = child.detach()
        cmd = [python, "-m", __name__, str(child_fd), str(self._fd), json.dumps(asdict(job))]
        try:
            self.proc = subprocess.Popen(cmd, pass_fds=(child_fd, self._fd))
        finally:
            os.close(child_fd)
        self.ready = False
        self.busy = False
        self._t_request = 0.0
        self.last_error = ""
        self.frames = 0

    # ------------------------------------------------------------------ requests
    def submit(
        self, t: float, q_true: Any, jaw_true: float, T_c_b: Any, tool_visible: bool = True
    ) -> bool:
        """Ask for the frame of this pose if the worker is ready and idle; True if sent.

        ``tool_visible`` False renders the scene without the tool (it left the view).

        Raises:
            RenderWorkerError: the worker has exited.
        """
        if not self.ready or self.busy:
            return False
        msg = (
            "render",
            float(t),
            np.asarray(q_true, float),
            float(jaw_true),
            np.asarray(T_c_b),
            bool(tool_visible),
        )
        try:
            self._conn.send(msg)
        except OSError as err:
            raise RenderWorkerError(f"cannot send a request: {err}", self.proc.poll()) from err
        self.busy, self._t_request = True, float(t)
        return True

    def poll(self, timeout_s: float = 0.0) -> Frame | None:
        """Handle the worker's messages for up to ``timeout_s`` [s]; the frame if one finished.

        A render error (bad pose) is kept in :attr:`last_error` and the worker stays usable.

        Raises:
            RenderWorkerError: the worker has exited.
        """
        deadline = time.monotonic() + max(0.0, timeout_s)
        while True:
            remaining = max(0.0, deadline - time.monotonic())
            try:
                if not self._conn.poll(remaining):
                    return None
                msg = self._conn.recv()
            except (EOFError, OSError) as err:
                self.busy = False
                raise RenderWorkerError("exited", self._wait_exit()) from err
            kind = msg[0]
            if kind == "ready":
                self.ready = True
            elif kind == "error":
                self.busy, self.last_error = False, str(msg[1])
            elif kind == "frame":
                _, t, render_s, jpeg = msg
                self.busy = False
                self.frames += 1
                return Frame(float(t), self._left, self._right, jpeg, float(render_s))
            if remaining <= 0.0:
                return None

    def _wait_exit(self) -> int | None:
        try:
            return self.proc.wait(1.0)
        except subprocess.TimeoutExpired:
            return None

    # ------------------------------------------------------------------ shutdown
    def close(self, timeout_s: float = 2.0) -> int | None:
        """Stop the worker (stop request, then SIGTERM, then SIGKILL); returns its exit code."""
        if self.proc.poll() is None:
            try:
                self._conn.send(("stop",))
            except OSError:
                pass
            for sig in (None, signal.SIGTERM, signal.SIGKILL):
                if sig is not None:
                    self.proc.send_signal(sig)
                try:
                    self.proc.wait(timeout_s)
                    break
                except subprocess.TimeoutExpired:
                    continue
        self._conn.close()
        self._left = self._right = np.zeros((0, 0, CHANNELS), np.uint8)
        try:
            self._mem.close()
        except BufferError:  # a caller still holds a Frame view; the OS frees it at exit
            pass
        os.close(self._fd)
        return self.proc.poll()


# ---------------------------------------------------------------------- the child process
def serve(conn: Connection, mem: mmap.mmap, job: RenderJob) -> int:
    """The worker's loop: render the newest requested pose until ``stop`` or a closed socket."""
    # imported here: the parent needs none of the renderer
    from rcm_control.bag.images import encode_jpeg
    from rcm_control.camera import StereoCamera
    from rcm_control.kinematics import PsmKinematics
    from rcm_control.tracking.render import RenderConfig, StereoRenderer

    kin = PsmKinematics.from_config(job.arm, job.tool)
    cam = StereoCamera.from_config(job.camera_config)
    if (cam.height, cam.width) != (job.height, job.width):
        raise RenderWorkerError(
            f"camera {cam.width}x{cam.height} is not the {job.width}x{job.height} asked", None
        )
    renderer = StereoRenderer(kin, cam, RenderConfig.from_yaml(job.camera_config))
    rng = np.random.default_rng(job.seed)
    pair = np.frombuffer(mem, dtype=np.uint8).reshape(2, job.height, job.width, CHANNELS)
    conn.send(("ready",))
    while True:
        try:
            msg = conn.recv()
            while conn.poll(0.0):  # newest pose wins
                msg = conn.recv()
        except (EOFError, OSError):
            return 0
        if msg[0] == "stop":
            return 0
        _, t, q, jaw, T_c_b, visible = msg
        t0 = time.perf_counter()
        try:
            left, right = renderer.render(q, jaw, T_c_b, rng, tool_visible=visible)
        except RcmError as err:
            reply: tuple[Any, ...] = ("error", f"frame at t={t:.6f} s not rendered: {err}")
        else:
            pair[0] = left[:, :, ::-1]  # BGR -> RGB
            pair[1] = right[:, :, ::-1]
            jpeg = None
            if job.jpeg_quality > 0:
                jpeg = (encode_jpeg(left, job.jpeg_quality), encode_jpeg(right, job.jpeg_quality))
            reply = ("frame", t, time.perf_counter() - t0, jpeg)
        try:
            conn.send(reply)
        except OSError:
            return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="the mock PSM's render worker (started by the node)")
    ap.add_argument("socket_fd", type=int)
    ap.add_argument("memory_fd", type=int)
    ap.add_argument("job", help="RenderJob as JSON")
    args = ap.parse_args(argv)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops the worker
    job = RenderJob(**json.loads(args.job))
    size = 2 * job.height * job.width * CHANNELS
    conn = Connection(args.socket_fd)
    mem = mmap.mmap(args.memory_fd, size)
    os.close(args.memory_fd)
    try:
        return serve(conn, mem, job)
    except RcmError as err:
        print(f"[render_worker] {err}", file=sys.stderr)
        return 2
    finally:
        conn.close()


if __name__ == "__main__":
    raise SystemExit(main())
