"""Where the numba-compiled code caches itself, so that a second process starts in seconds.

The first process that runs a kernel compiles it (once; README "Performance" gives the cost) and
numba writes the machine code to ``~/.cache/space-manipulator/numba/<digest>`` (or under
``$XDG_CACHE_HOME``); later processes load it. The digest covers every source file with compiled
code, so an edit to any of them compiles afresh instead of loading stale code (numba alone checks
only the file that defines a function, not the files of the functions it calls). A
``NUMBA_CACHE_DIR`` set by the user is left as it is.

Import this module before any ``@njit(cache=True)`` decorator runs (the modules with compiled
code do it first thing).
"""

from __future__ import annotations

import hashlib
import os
import sys

_HERE = os.path.dirname(os.path.abspath(__file__))
#: The modules with compiled code, relative to ``envs``: every source of the ``kernel`` package, the
#: listed ``envs`` modules and the policies' compiled cores; their sources make the cache's digest.
SOURCES = ("rules.py", "dme.py", os.path.join("..", "policies", "compiled.py"),
           *sorted(os.path.join("kernel", name) for name in os.listdir(os.path.join(_HERE, "kernel"))
                   if name.endswith(".py")))


def cache_dir() -> str:
    """The folder numba caches this project's kernels in."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return os.environ["NUMBA_CACHE_DIR"]
    digest = hashlib.sha256()
    for name in SOURCES:
        path = os.path.join(_HERE, name)
        if os.path.exists(path):  # ``policies`` is absent where ``envs`` is used on its own
            with open(path, "rb") as f:
                digest.update(name.encode() + f.read())
    import numba

    digest.update(numba.__version__.encode())
    root = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(root, "space-manipulator", "numba", digest.hexdigest()[:16])


def configure() -> str:
    """Point numba's cache at :func:`cache_dir` (idempotent); returns the folder."""
    import numba

    path = cache_dir()
    if numba.config.CACHE_DIR != path:
        numba.config.CACHE_DIR = path
    return path


_ANNOUNCED = False


def announce_first_compile(what: str = "the closed-loop kernel") -> None:
    """One line on stderr when this process will compile (the cache folder holds no code yet)."""
    global _ANNOUNCED
    if _ANNOUNCED:
        return
    _ANNOUNCED = True
    path = cache_dir()
    if not os.path.isdir(path) or not any(name.endswith(".nbi") for _, _, files in os.walk(path) for name in files):
        print(f"compiling {what} with numba as it is first used (once; the machine code is cached in {path})",
              file=sys.stderr, flush=True)
