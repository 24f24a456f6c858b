r"""Build the project's interface packages (``crtk_msgs``) into the running venv.

``python -m rcm_control.interfaces.build`` (the ``make venv`` install step). Plain CMake with the
``ros-jazzy-*`` rosidl/ament wheels (the ``interfaces`` extra of setup.py) installs into the venv
prefix itself: the Python package into site-packages, the type support libraries into
``<venv>/lib``, where the wheels' start-up hook puts ``LD_LIBRARY_PATH``. Idempotent: a package
whose installed sources equal the ones here is not rebuilt, so the step is harmless in a venv that
other checkouts share; it adds files and never reinstalls a Python distribution.

Pitfalls handled (docs: ros2-python-wheels reference): the wheels' ``*__rosidl_generator_pyExport
.cmake`` files name the wheel builder's Python and NumPy include folders, which CMake rejects as
missing; they are pointed at this venv's. A failed ``find_package(ament_cmake QUIET)`` builds
nothing and "succeeds", so the installed files are checked, and the messages are imported in a
fresh interpreter.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import re
import subprocess
import sys
import sysconfig
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

#: package -> the messages it must provide (checked after the build).
PACKAGES = {"crtk_msgs": ("OperatingState", "StringStamped")}

#: CMake packages the build needs (from the ``interfaces`` extra of setup.py).
CMAKE_DEPS = ("ament_cmake", "rosidl_default_generators", "std_msgs", "python_cmake_module")

_FOREIGN_PY_INCLUDE = re.compile(r"/opt/python/cp3\d+-cp3\d+/include/python3\.\d+")
_FOREIGN_NP_INCLUDE = re.compile(
    r"/opt/python/cp3\d+-cp3\d+/lib/python3\.\d+/site-packages/numpy/(?:_core|core)/include"
)
STAMP = ".rcm_control_sources"


class InterfaceBuildError(RuntimeError):
    """The interface build failed; the message names the package and what is missing."""


def sources_digest(pkg_dir: Path) -> str:
    """SHA-256 over the package's definition files (names and contents)."""
    h = hashlib.sha256()
    for f in sorted(p for p in pkg_dir.rglob("*") if p.is_file()):
        h.update(str(f.relative_to(pkg_dir)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def site_packages(prefix: Path) -> Path:
    return Path(sysconfig.get_path("purelib", vars={"base": str(prefix)}))


def installed_files(prefix: Path, pkg: str) -> list[Path]:
    """The files a working install must have (Python messages, C extension, libraries)."""
    sp = site_packages(prefix) / pkg
    need = [prefix / "share" / pkg / "package.xml", sp / "msg" / "__init__.py"]
    need += [prefix / "lib" / f"lib{pkg}__rosidl_typesupport_c.so"]
    need += [prefix / "lib" / f"lib{pkg}__rosidl_typesupport_fastrtps_c.so"]
    return need


def is_current(prefix: Path, pkg: str) -> bool:
    stamp = prefix / "share" / pkg / STAMP
    return (
        all(f.exists() for f in installed_files(prefix, pkg))
        and stamp.exists()
        and stamp.read_text().strip() == sources_digest(HERE / pkg)
    )


def rewrite_foreign_includes(prefix: Path) -> list[Path]:
    """Point the wheels' exported include folders at this interpreter's; returns the files changed."""
    import numpy

    py_inc = sysconfig.get_paths()["include"]
    np_inc = numpy.get_include()
    changed = []
    for f in (prefix / "share").rglob("*.cmake"):
        text = f.read_text(errors="replace")
        if "/opt/python/" not in text:
            continue
        new = _FOREIGN_NP_INCLUDE.sub(np_inc, _FOREIGN_PY_INCLUDE.sub(py_inc, text))
        if new != text:
            f.write_text(new)
            changed.append(f)
    return changed


def check_cmake_deps(prefix: Path) -> None:
    missing = [d for d in CMAKE_DEPS if not (prefix / "share" / d / "cmake").is_dir()]
    if missing:
        raise InterfaceBuildError(
            f"CMake packages {missing} are not in {prefix}/share: install the build "
            "dependencies first (pip install -c constraints.txt -e '.[interfaces]')"
        )


def build(pkg: str, prefix: Path, build_root: Path, jobs: int) -> None:
    env = dict(os.environ)
    env["AMENT_PREFIX_PATH"] = str(prefix)
    env["CMAKE_PREFIX_PATH"] = str(prefix)
    bdir = build_root / pkg
    cmake = [
        "cmake",
        "-S",
        str(HERE / pkg),
        "-B",
        str(bdir),
        f"-DCMAKE_PREFIX_PATH={prefix}",
        f"-DCMAKE_INSTALL_PREFIX={prefix}",
        f"-DPython3_EXECUTABLE={sys.executable}",
        "-DBUILD_TESTING=OFF",
        "-DCMAKE_BUILD_TYPE=Release",
    ]
    for cmd in (
        cmake,
        ["cmake", "--build", str(bdir), "-j", str(jobs)],
        ["cmake", "--install", str(bdir)],
    ):
        subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL)
    missing = [str(f) for f in installed_files(prefix, pkg) if not f.exists()]
    if missing:
        raise InterfaceBuildError(f"{pkg}: the build succeeded but did not install {missing}")
    names = ", ".join(PACKAGES[pkg])
    probe = f"from {pkg}.msg import {names}; print({PACKAGES[pkg][0]}())"
    res = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    if res.returncode != 0:
        raise InterfaceBuildError(f"{pkg}: import failed after install: {res.stderr.strip()}")
    (prefix / "share" / pkg / STAMP).write_text(sources_digest(HERE / pkg) + "\n")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--build-dir", default="build/interfaces", help="CMake build folder")
    ap.add_argument("--jobs", type=int, default=2, help="parallel compile jobs")
    ap.add_argument("--force", action="store_true", help="rebuild even if up to date")
    a = ap.parse_args(argv)
    prefix = Path(sys.prefix)
    for pkg in PACKAGES:
        if not a.force and is_current(prefix, pkg):
            print(f"{pkg}: up to date in {prefix}")
            continue
        check_cmake_deps(prefix)
        changed = rewrite_foreign_includes(prefix)
        if changed:
            print(f"pointed {len(changed)} exported CMake files at this venv's include folders")
        t0 = time.monotonic()
        build(pkg, prefix, Path(a.build_dir).resolve(), a.jobs)
        print(f"{pkg}: built and installed into {prefix} in {time.monotonic() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
