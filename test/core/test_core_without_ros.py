"""Every core module imports with rclpy unavailable (the core never imports ROS)."""

import pkgutil
import subprocess
import sys
from pathlib import Path

import rcm_control

#: The rclpy-using modules outside rcm_control.nodes (ROS tools, not core).
ROS_MODULES = {
    "rcm_control.bench.closed_loop",
    "rcm_control.bench.mock",
    "rcm_control.bench.nodes",
    "rcm_control.demo.runner",
    "rcm_control.faults.campaign",
    "rcm_control.faults.soak",
}
CORE = sorted(
    m.name
    for m in pkgutil.walk_packages([str(Path(rcm_control.__file__).parent)], "rcm_control.")
    if not m.name.startswith("rcm_control.nodes") and m.name not in ROS_MODULES
)


def test_core_modules_import_without_rclpy():
    assert len(CORE) >= 6
    code = (
        "import sys, importlib\n"
        "for m in ('rclpy', 'sensor_msgs', 'geometry_msgs', 'std_msgs', 'diagnostic_msgs'):\n"
        "    sys.modules[m] = None\n"
        f"for name in {CORE!r}:\n"
        "    importlib.import_module(name)\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"
