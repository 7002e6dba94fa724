"""The isolated USD reader: ``python -m spectramesh.io._usd_child JSON``.

Reads one stage with :func:`spectramesh.io.usd.read_here` and writes the animation to
stdout as ``.npz`` bytes (numeric arrays only); an error is one JSON line on stderr
(``class``, ``message``, and ``errno``/``filename`` for the system's refusals), exit 3.
A crash of usd-core ends only this process (see :func:`spectramesh.io.usd.read_usd`).
"""

from __future__ import annotations

import io
import json
import resource
import sys
from pathlib import Path

import numpy as np

from ..errors import EnvironmentFault, SpectrameshError
from ..runtime.parallel import die_with_parent
from .usd import read_here


def _address_space() -> int:
    """This process's virtual size in bytes (0 where /proc does not say)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) << 10
    except (OSError, ValueError, IndexError):
        pass
    return 0


def main(argv: list[str]) -> int:
    die_with_parent()
    opts = json.loads(argv[0])
    if opts.get("memory"):
        # defers usd to here: imported (and mapped) before the limit
        import pxr.Usd  # noqa: F401
        import pxr.UsdGeom  # noqa: F401 - defers usd

        _, hard = resource.getrlimit(resource.RLIMIT_AS)
        # The allowance is on top of this process's address space after its imports
        # (which differs between machines and library builds).
        limit = _address_space() + int(opts["memory"])
        if hard != resource.RLIM_INFINITY:
            limit = min(limit, hard)
        resource.setrlimit(resource.RLIMIT_AS, (limit, hard))
    try:
        anim = read_here(Path(opts["path"]), opts["prim"], opts["world"], opts["fps"])
    except MemoryError:
        sys.stderr.write("\n" + json.dumps({"class": "UnreadableFileError", "message": (
            f"{opts['path']}: not a readable USD stage (reading it would need more than "
            f"{int(opts['memory']) >> 20} MiB; memory_limit= raises the limit)")})
            + "\n")
        return 3
    except (SpectrameshError, OSError) as exc:
        err = {"class": type(exc).__name__, "message": str(exc)}
        if isinstance(exc, OSError) and exc.errno is not None:
            err.update(errno=exc.errno, filename=getattr(exc, "filename", None),
                       message=exc.strerror or str(exc))
            if isinstance(exc, EnvironmentFault):
                err["message"] = exc.strerror
        sys.stderr.write("\n" + json.dumps(err) + "\n")
        return 3
    buf = io.BytesIO()
    np.savez(buf, vertices=anim.vertices, faces=anim.faces,
             times=anim.times if anim.times is not None else np.zeros(0),
             fps=np.float64(anim.fps if anim.fps is not None else np.nan),
             name=np.str_(anim.name or ""))
    sys.stdout.buffer.write(buf.getvalue())
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
