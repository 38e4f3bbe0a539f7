"""The project MAVLink dialect, generated from ``dialect/dualarm.xml`` (the single source) at first use.

pymavlink's ``mavgen`` turns the XML (which includes common.xml) into a Python module. The module is cached
as ``generated/dualarm_<hash>.py`` where the hash covers the XML text and the pymavlink version, so an edit of
the XML or an upgrade of pymavlink regenerates it; the cache is written atomically (temp file +
``os.replace``) so parallel processes never import a half-written file. If the package folder is read-only
the cache goes to ``$XDG_CACHE_HOME/dualarm-teleop``.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import io
import os
import shutil
import sys
import tempfile
import threading
from pathlib import Path
from types import ModuleType

os.environ.setdefault("MAVLINK20", "1")

DIALECT_XML = Path(__file__).resolve().parent / "dialect" / "dualarm.xml"
GENERATED_DIR = Path(__file__).resolve().parent / "generated"
MODULE_NAME = "dualarm_mavlink"

_lock = threading.Lock()
_module: ModuleType | None = None


class DialectGenerationError(RuntimeError):
    """mavgen could not turn the dialect XML into Python; the message holds mavgen's complaint."""


def _pymavlink_dir() -> Path:
    import pymavlink

    return Path(pymavlink.__file__).resolve().parent


def _source_hash(xml_path: Path) -> str:
    from importlib.metadata import version

    h = hashlib.sha256(xml_path.read_bytes())
    h.update(version("pymavlink").encode())
    return h.hexdigest()[:16]


def generate(xml_path: Path, out_py: Path) -> None:
    """Run mavgen (Python, wire protocol 2.0) on ``xml_path`` with pymavlink's own common.xml beside it."""
    from pymavlink.generator import mavgen

    std_dir = _pymavlink_dir() / "dialects" / "v20"
    with tempfile.TemporaryDirectory(prefix="dualarm-mavgen-") as tmp:
        tmpdir = Path(tmp)
        for name in ("common.xml", "standard.xml", "minimal.xml"):
            shutil.copy(std_dir / name, tmpdir / name)
        shutil.copy(xml_path, tmpdir / xml_path.name)
        opts = mavgen.Opts(str(tmpdir / "out"), wire_protocol="2.0", language="Python", validate=True)
        try:
            with contextlib.redirect_stdout(io.StringIO()) as log:
                ok = mavgen.mavgen(opts, [str(tmpdir / xml_path.name)])
        except Exception as e:  # mavgen raises bare exceptions on bad XML
            raise DialectGenerationError(f"mavgen failed on {xml_path}: {e}; fix the XML") from e
        if ok is False or not (tmpdir / "out.py").exists():
            raise DialectGenerationError(f"mavgen produced no output for {xml_path}: {log.getvalue()[-800:]}")
        out_py.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_out = tempfile.mkstemp(dir=out_py.parent, suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            f.write((tmpdir / "out.py").read_bytes())
        os.replace(tmp_out, out_py)


def _cache_path(digest: str) -> Path:
    candidate = GENERATED_DIR / f"dualarm_{digest}.py"
    if candidate.exists() or os.access(GENERATED_DIR, os.W_OK):
        return candidate
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "dualarm-teleop"
    return cache / f"dualarm_{digest}.py"


def load_dialect() -> ModuleType:
    """The generated dialect module (``MAVLink`` class, ``MAVLink_dualarm_*_message`` classes, enums)."""
    global _module
    with _lock:
        if _module is not None:
            return _module
        path = _cache_path(_source_hash(DIALECT_XML))
        if not path.exists():
            generate(DIALECT_XML, path)
        spec = importlib.util.spec_from_file_location(MODULE_NAME, path)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[MODULE_NAME] = module
        spec.loader.exec_module(module)
        _module = module
        return module
