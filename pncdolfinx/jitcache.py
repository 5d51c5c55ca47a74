"""Form compilation that survives a run killed in the middle of a JIT compile.

FFCx claims a compile by creating ``<module>.c`` in the DOLFINx JIT cache and declares it done
by creating ``<module>.c.cached``. A process killed in between (kill -9, out of memory, the end
of a batch job) leaves the claim without the mark. Every later process that needs the same form
then waits for the mark until the JIT timeout and fails with FFCx's ``TimeoutError``, in every
run, until someone deletes the file by hand.

:func:`form` compiles through ``dolfinx.fem.form`` and mends this: the first call in a process
removes the claims older than the JIT timeout that have no mark (no live compile is that
silent: its waiters would have given up), and a compile that still times out on a claim
removes that claim and compiles once more. Every form pncdolfinx compiles goes through here.
"""

from __future__ import annotations

import re
import time
import warnings
from pathlib import Path

from pncdolfinx import _stack  # noqa: F401

__all__ = ["clear_unfinished", "form"]

_CLAIM = re.compile(r"remove (.+?\.c)\) or increase")  # FFCx's TimeoutError names it
_cleared: set[str] = set()


def _options(jit_options: dict | None) -> tuple[Path, float]:
    import dolfinx.jit

    opts = dolfinx.jit.get_options(jit_options)
    return Path(opts["cache_dir"]), float(opts["timeout"])


def clear_unfinished(cache_dir: str | Path | None = None,
                     older_than: float | None = None) -> list[Path]:
    """Remove the compile claims (``.c`` without ``.c.cached``) that nobody is working on.

    A claim counts as abandoned when no file of its module changed for ``older_than``
    seconds (default: the JIT timeout, after which FFCx's waiters give up anyway).

    Returns:
        The claims removed.
    """
    folder, timeout = _options(None)
    folder = Path(cache_dir) if cache_dir is not None else folder
    older_than = timeout if older_than is None else older_than
    now, removed = time.time(), []
    for claim in folder.glob("libffcx_*.c"):
        if claim.with_suffix(".c.cached").exists():
            continue
        try:
            newest = max(f.stat().st_mtime for f in folder.glob(claim.stem + ".*"))
            if now - newest >= older_than:
                claim.unlink()
                removed.append(claim)
        except (FileNotFoundError, ValueError):  # finished or removed meanwhile
            continue
    return removed


def form(ufl_form, jit_options: dict | None = None, **kwargs):
    """``dolfinx.fem.form(ufl_form)``, mending a JIT cache left broken by a killed run.

    Collective on the form's mesh communicator, like ``dolfinx.fem.form``.
    """
    import dolfinx.fem

    folder, timeout = _options(jit_options)
    if str(folder) not in _cleared:
        _cleared.add(str(folder))
        for claim in clear_unfinished(folder, older_than=timeout):
            warnings.warn(f"JIT cache: removed {claim.name}, a compile left unfinished by a "
                          "killed run", RuntimeWarning, stacklevel=2)
    try:
        return dolfinx.fem.form(ufl_form, jit_options=jit_options, **kwargs)
    except (TimeoutError, RuntimeError) as e:
        if "JIT" not in str(e):  # not a compile failure (raised on every rank alike)
            raise
        comm = ufl_form.ufl_domain().ufl_cargo().comm
        # under MPI only the compiling rank (0) holds FFCx's message
        found = _CLAIM.search(str(e)) if "JIT compilation timed out" in str(e) else None
        claim = comm.bcast(found.group(1) if found else None, root=0)
        if claim is None:
            raise
        if comm.rank == 0:
            claim = Path(claim)
            if not claim.with_suffix(".c.cached").exists():
                claim.unlink(missing_ok=True)
            warnings.warn(f"JIT cache: {claim.name} waited {timeout:g} s for a compile that "
                          "a killed run left unfinished; removed it and compiled again",
                          RuntimeWarning, stacklevel=2)
    return dolfinx.fem.form(ufl_form, jit_options=jit_options, **kwargs)
