"""Control software for the Pneu-WREX pneumatic arm orthosis.

Subpackages
-----------
laws
    The paper's control laws as pure functions (no clock, thread or I/O).
params
    Every physical constant, geometry value and gain, with units and sources.
rig
    The only code that knows what a rig is: the Rig interface, the simulated rig,
    the UDP driver for a real rig and its emulator.
"""

import hashlib as _hashlib
import os as _os
from pathlib import Path as _Path

__version__ = "0.1.0"


def _numba_cache_dir() -> str:
    """A numba cache folder keyed by the source of the whole package.

    numba's own cache checks only the file of the function it caches, but our compiled
    functions call compiled functions of other modules (the controller step calls the
    kinematics): after an edit there, a cached caller would keep the old code. Keying
    the folder by a hash of every module that uses numba makes such an edit start a
    fresh cache.
    """
    root = _Path(__file__).resolve().parent
    h = _hashlib.sha1(__version__.encode())
    for path in sorted(root.rglob("*.py")):
        text = path.read_bytes()
        if b"numba" in text:  # only modules with compiled code can make a cache stale
            h.update(path.relative_to(root).as_posix().encode())
            h.update(text)
    base = _Path(_os.environ.get("XDG_CACHE_HOME", _Path.home() / ".cache"))
    return str(base / "pneuwrex" / f"numba-{h.hexdigest()[:16]}")


if "NUMBA_CACHE_DIR" not in _os.environ:
    _os.environ["NUMBA_CACHE_DIR"] = _numba_cache_dir()
