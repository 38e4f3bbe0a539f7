"""Build and load the C++ validity kernel (``validity_kernel.cpp``) against the ``pin`` wheel's coal.

The wheel ships coal's headers and ``libcoal.so`` under ``site-packages/cmeel.prefix``; Eigen's headers come
from the ``cmeel-eigen`` wheel (a project dependency). The library is compiled once per source, compiler and
coal version into ``<venv>/share/dualarm-teleop/`` (``./run`` does it at install; ``load_kernel`` does it on
first use if it is missing) and loaded with ctypes. No compiler: ``load_kernel`` returns None and the model
layer uses its pure-Python check.

    python -m onboard.model.native.build      # build (or say why not); exit 0 either way
"""

from __future__ import annotations

import ctypes
import fcntl
import hashlib
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

SOURCE = Path(__file__).with_name("validity_kernel.cpp")
FLAGS = ["-O2", "-std=c++17", "-fPIC", "-shared", "-Wno-deprecated-declarations"]


def cmeel_prefix() -> Path:
    return Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix"


def compiler() -> str | None:
    return shutil.which("c++") or shutil.which("g++") or shutil.which("clang++")


def _target() -> Path:
    prefix = cmeel_prefix()
    coal_lib = prefix / "lib" / "libcoal.so"
    h = hashlib.sha256(SOURCE.read_bytes())
    h.update(" ".join(FLAGS).encode())
    h.update(str(coal_lib.resolve() if coal_lib.exists() else "").encode())
    return Path(sys.prefix) / "share" / "dualarm-teleop" / f"validity_kernel-{h.hexdigest()[:16]}.so"


def build(verbose: bool = False) -> tuple[Path | None, str]:
    """(path of the built library, or None; what happened)."""
    target = _target()
    if target.exists():
        return target, f"up to date: {target}"
    cxx = compiler()
    if cxx is None:
        return None, "no C++ compiler (c++/g++/clang++) found: install g++ (e.g. apt-get install g++)"
    prefix = cmeel_prefix()
    inc, lib = prefix / "include", prefix / "lib"
    if not (inc / "coal" / "collision.h").exists() or not (lib / "libcoal.so").exists():
        return None, f"coal headers or library missing under {prefix} (the pin wheel ships them): reinstall pin"
    if not (inc / "eigen3" / "Eigen" / "Core").exists():
        return None, f"Eigen headers missing under {inc / 'eigen3'}: pip install cmeel-eigen"
    target.parent.mkdir(parents=True, exist_ok=True)
    with open(target.parent / ".build.lock", "w") as lock:   # parallel test workers build once
        fcntl.flock(lock, fcntl.LOCK_EX)
        if target.exists():
            return target, f"built by another process: {target}"
        tmp = target.with_suffix(".tmp.so")
        cmd = [cxx, *FLAGS, f"-I{inc}", f"-I{inc / 'eigen3'}", str(SOURCE), f"-L{lib}", "-lcoal",
               f"-Wl,-rpath,{lib}", "-o", str(tmp)]
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            return None, f"compiling {SOURCE.name} failed ({' '.join(cmd)}):\n{r.stderr[-2000:]}"
        tmp.replace(target)
    return target, f"built {target}"


_LIB: list = []


def load_kernel(build_if_missing: bool = True) -> ctypes.CDLL | None:
    """The kernel library with its function signatures set, or None if it cannot be built here."""
    if _LIB:
        return _LIB[0]
    path = _target()
    if not path.exists() and build_if_missing:
        path, _ = build()
    if path is None or not path.exists():
        return None
    lib = ctypes.PyDLL(str(path))   # keeps the GIL: no hand-over to other threads per state
    vp, ci, cd = ctypes.c_void_p, ctypes.c_int, ctypes.c_double
    lib.vk_new.restype = vp
    lib.vk_new.argtypes = [ci, vp, vp, vp, vp, vp, ci, vp, vp, vp, vp, ci, vp, vp, vp,
                           ci, vp, vp, vp, vp, vp, ci, vp, vp, vp, vp, vp, vp, vp, ci, vp, vp]
    lib.vk_set_margins.argtypes = [vp, vp, cd]
    lib.vk_set_template.argtypes = [vp, vp, ci, vp]
    lib.vk_check.argtypes = [vp, vp]
    lib.vk_check.restype = ci
    lib.vk_check_free.argtypes = [vp, vp]
    lib.vk_check_free.restype = ci
    lib.vk_check_motion_free.argtypes = [vp, vp, vp, cd]
    lib.vk_check_motion_free.restype = ci
    lib.vk_set_capsules.argtypes = [vp, vp, vp, vp, vp]
    lib.vk_set_convex.argtypes = [vp, ci, ci, vp]
    lib.vk_set_convex.restype = ci
    lib.vk_set_coherence.argtypes = [vp, ci, vp]
    lib.vk_exact_queries.argtypes = [vp]
    lib.vk_exact_queries.restype = ctypes.c_longlong
    lib.vk_free.argtypes = [vp]
    _LIB.append(lib)
    return lib


if __name__ == "__main__":
    _path, what = build()
    print(f"[validity kernel] {what}" + ("" if _path else "; the planner uses the pure-Python check"))
