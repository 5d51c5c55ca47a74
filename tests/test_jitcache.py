"""A JIT compile left unfinished by a killed run blocks no later run."""

import os
import time

import numpy as np
import pytest

from pncdolfinx import jitcache


def _unique_mass_form():
    """A mass form on the unit square whose module nobody compiled before (its literal)."""
    import dolfinx
    import ufl
    from mpi4py import MPI

    mesh = dolfinx.mesh.create_unit_square(MPI.COMM_SELF, 2, 2)
    c = 1.0 + float(np.random.default_rng().integers(1, 10**9)) * 1e-10
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", 1))
    u = dolfinx.fem.Function(V)
    u.x.array[:] = 1.0
    return c * u * u * ufl.dx, c


def test_a_compile_killed_between_claim_and_mark_is_redone(tmp_path):
    import dolfinx

    folder = tmp_path / "jit cache"  # (a space in the path FFCx's message names)
    opts = {"cache_dir": str(folder), "timeout": 2}
    a, c = _unique_mass_form()
    jitcache.form(a, jit_options=opts)
    (claim,) = folder.glob("libffcx_forms_*.c")
    # what a kill -9 right after FFCx's claim leaves: the claim alone, empty
    for f in folder.glob(claim.stem + ".*"):
        f.unlink()
    claim.touch()
    with pytest.raises(TimeoutError, match="timed out"):  # plain DOLFINx is stuck on it
        dolfinx.fem.form(a, jit_options=opts)
    with pytest.warns(RuntimeWarning, match=f"{claim.name} waited 2 s .* compiled again"):
        compiled = jitcache.form(a, jit_options=opts)
    assert claim.with_suffix(".c.cached").exists()
    assert np.isclose(dolfinx.fem.assemble_scalar(compiled).real, c)


def test_only_abandoned_claims_are_cleared(tmp_path):
    old = time.time() - 1000
    names = {"abandoned": "libffcx_forms_a", "fresh": "libffcx_forms_b", "done": "libffcx_forms_c",
             "old_but_compiling": "libffcx_forms_d"}
    for kind, stem in names.items():
        (tmp_path / f"{stem}.c").touch()
        if kind != "fresh":
            os.utime(tmp_path / f"{stem}.c", (old, old))
    (tmp_path / "libffcx_forms_c.c.cached").touch()
    (tmp_path / "libffcx_forms_d.o").touch()  # the compiler wrote just now
    removed = jitcache.clear_unfinished(tmp_path, older_than=300)
    assert removed == [tmp_path / "libffcx_forms_a.c"]
    assert sorted(p.name for p in tmp_path.glob("*.c")) == [
        "libffcx_forms_b.c", "libffcx_forms_c.c", "libffcx_forms_d.c"]


def test_the_first_compile_of_a_process_clears_abandoned_claims(tmp_path, monkeypatch):
    """Abandoned by the timeout of the options the form is compiled with."""
    stale, recent = tmp_path / "libffcx_forms_stale.c", tmp_path / "libffcx_forms_recent.c"
    for claim, age in ((stale, 1000), (recent, 500)):
        claim.touch()
        os.utime(claim, (time.time() - age, time.time() - age))
    monkeypatch.setattr(jitcache, "_cleared", set())
    a, _ = _unique_mass_form()
    with pytest.warns(RuntimeWarning, match="removed libffcx_forms_stale.c, a compile left "
                      "unfinished by a killed run"):
        jitcache.form(a, jit_options={"cache_dir": str(tmp_path), "timeout": 600})
    assert not stale.exists() and recent.exists()  # 500 s: within this run's wait of 600 s


def test_the_claim_is_cleared_and_compiled_again_on_two_ranks(tmp_path):
    """Only rank 0 compiles and sees FFCx's message; both ranks must retry together."""
    script = f"""
import json, warnings
from pathlib import Path
from mpi4py import MPI
import numpy as np
from pncdolfinx import jitcache
import dolfinx, ufl
folder = Path({str(tmp_path)!r})
opts = {{"cache_dir": str(folder), "timeout": 2}}
mesh = dolfinx.mesh.create_unit_square(MPI.COMM_WORLD, 4, 4)
V = dolfinx.fem.functionspace(mesh, ("Lagrange", 1))
u = dolfinx.fem.Function(V)
u.x.array[:] = 1.0
a = 1.25 * u * u * ufl.dx
jitcache.form(a, jit_options=opts)
if MPI.COMM_WORLD.rank == 0:
    (claim,) = folder.glob("libffcx_forms_*.c")
    for f in folder.glob(claim.stem + ".*"):
        f.unlink()
    claim.touch()
MPI.COMM_WORLD.barrier()
with warnings.catch_warnings(record=True) as said:
    warnings.simplefilter("always")
    f = jitcache.form(a, jit_options=opts)
area = MPI.COMM_WORLD.allreduce(dolfinx.fem.assemble_scalar(f).real)
said = MPI.COMM_WORLD.gather([str(w.message) for w in said])
if MPI.COMM_WORLD.rank == 0:
    print(json.dumps({{"area": area, "said": said}}))
"""
    from conftest import run_mpi

    out = run_mpi(script, n=2, timeout=120)
    assert np.isclose(out["area"], 1.25)
    assert len(out["said"][0]) == 1 and "compiled again" in out["said"][0][0]
    assert out["said"][1] == []
