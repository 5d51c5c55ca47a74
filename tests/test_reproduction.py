"""docs/reproduction.md cannot drift from the code: every committed design is solved again.

For each optimized filter in ``docs/figures/paper/numbers.json`` (written by
``examples/paper/collect.py``), the remeshed device with the committed design is solved at
the documented sample frequency, and T must equal the documented T to 1e-4. The designs of
the GA studies (Figs. 4, 5, 7 and 10), documented on the optimizer's model only, are solved
again on that model.

CI (``make test``) re-solves the two middle-target headline filters, Figs. 3b (SH) and 9b
(P), on both of their models: the remeshed device and the optimizer's model. Every other
committed design is re-solved by ``make test-paper`` (marker ``paper``): all 31 re-solves
took about 55 minutes of both cores in a CI rehearsal from a cold mesh cache, and the suite
beside them ran past CI's 90 minutes.
"""

import json

import pytest
from conftest import ROOT

NUMBERS = ROOT / "docs" / "figures" / "paper" / "numbers.json"
CONFIGS = ROOT / "examples" / "paper"
IN_CI = {"fig03b", "fig09b"}  # the designs CI re-solves; the others are marked 'paper'


def _case(values, name):
    """One parametrized case, marked 'paper' unless CI re-solves it."""
    return pytest.param(*values, id=name, marks=() if name in IN_CI else pytest.mark.paper)


def _documented() -> list[tuple[str, dict]]:
    """(figure, entry) of every optimized filter documented on its remeshed device."""
    if not NUMBERS.exists():
        return []
    numbers = json.loads(NUMBERS.read_text())
    return [(fig, entry) for fig, entry in sorted(numbers.items())
            if "remeshed" in entry.get("models", {})]


@pytest.mark.slow
@pytest.mark.xdist_group("designs")  # one at a time: Fig. 11's solve peaks at 14 GB
@pytest.mark.parametrize("fig, entry", [_case(c, c[0]) for c in _documented()])
def test_documented_design_reproduces_its_transmission(fig, entry, mesh_cache):
    from mpi4py import MPI

    from pncdolfinx.config import load_config, load_study, parse_design
    from pncdolfinx.optimize.evaluate import with_design
    from pncdolfinx.spectrum import DeviceModel

    config = next(c for c in sorted(CONFIGS.glob(f"{fig}_*.toml"))
                  if "[optimize]" in c.read_text())  # the GA's config, not a variant's
    cfg, opt = load_config(config), load_study(config, "optimize")
    design = parse_design(str(ROOT / "docs" / entry["design"]), 0)  # top row first
    check = entry["models"]["remeshed"]["check"]
    model = DeviceModel(with_design(cfg, design), opt.polarization, comm=MPI.COMM_WORLD,
                        cache=mesh_cache)
    got = model.evaluate(check["W"])
    T = got["phi_out"] / got["phi_out_ref"]
    assert T == pytest.approx(check["T"], abs=1e-4), (fig, check)


def _study_cases() -> list[tuple[str, str, dict]]:
    """(figure, label, entry) of every GA study case (a run reported on the optimizer's model)."""
    if not NUMBERS.exists():
        return []
    return [(fig, label, entry) for fig, cases in sorted(json.loads(NUMBERS.read_text()).items())
            for label, entry in sorted(cases.items())
            if isinstance(entry, dict) and "generations" in entry and "optimizer" in entry]


def _studied():
    """The study cases solved on the optimizer's model, once per (design, config)."""
    seen, out = set(), []
    for fig, label, entry in _study_cases():
        if "check" in entry["optimizer"]:
            key = (entry["design"], entry["config"])
            if key not in seen:
                seen.add(key)
                name = entry["design"].split("/")[-1][:-len("-design.txt")]
                out.append(_case((fig, label, entry), name))  # fig07_h1, fig10_plus_s2, ...
    return out


@pytest.mark.slow
@pytest.mark.xdist_group("studies")  # one at a time (5.7 GB each), beside the designs' group
@pytest.mark.parametrize("fig, label, entry", _studied())
def test_study_design_reproduces_its_transmission_on_the_optimizers_model(fig, label, entry,
                                                                          mesh_cache):
    from pncdolfinx.config import load_config, load_study, parse_design
    from pncdolfinx.optimize.convergence import optimizer_model

    config = CONFIGS / entry["config"]
    cfg, opt = load_config(config), load_study(config, "optimize")
    design = parse_design(str(ROOT / "docs" / entry["design"]), 0)  # top row first
    check = entry["optimizer"]["check"]
    model = optimizer_model(cfg, opt, design, cache=mesh_cache)  # the one converge.py reports
    got = model.evaluate(check["W"])
    model.free()
    T = got["phi_out"] / got["phi_out_ref"]
    assert T == pytest.approx(check["T"], abs=1e-4), (fig, label, check)


def test_every_study_design_names_its_design_and_config():
    """Each study case of numbers.json points at a committed design and a GA config."""
    studies = _study_cases()
    assert len(studies) >= 13  # Figs. 5, 7 and 10
    for fig, _, entry in studies:
        assert (ROOT / "docs" / entry["design"]).exists(), (fig, entry["design"])
        assert "[optimize]" in (CONFIGS / entry["config"]).read_text(), (fig, entry["config"])


def test_every_documented_figure_has_its_config():
    for fig, entry in _documented():
        assert list(CONFIGS.glob(f"{fig}_*.toml")), fig
        assert (ROOT / "docs" / entry["design"]).exists(), entry["design"]


@pytest.mark.parametrize("config", sorted(CONFIGS.glob("*.toml")), ids=lambda p: p.stem)
def test_paper_configs_load(config):
    """Every figure's config is valid: device, its study table, and its design file."""
    import tomllib

    from pncdolfinx.config import load_config, load_study
    from pncdolfinx.geometry.devices import device_layout

    cfg = load_config(config)
    device_layout(cfg)  # the geometry is consistent (cavity on its block, ports inside)
    tables = tomllib.loads(config.read_text())
    for study in ("optimize", "spectrum", "bands", "mode"):
        if study in tables:
            load_study(config, study)
    assert config.stem.startswith("fig") and config.read_text().startswith("# Fig.")


CHECKPOINTS = CONFIGS / "checkpoints"


@pytest.mark.parametrize("ckpt", sorted(CHECKPOINTS.glob("*/checkpoint.json")),
                         ids=lambda p: p.parent.name)
def test_committed_checkpoint_resumes_under_its_config(ckpt):
    """A GA run committed part-way (examples/paper/checkpoints/<config stem>/) still
    resumes: its checksum holds, and its key is the one its config gives today, so a
    change to the config or to the run key cannot strand it unnoticed."""
    from pncdolfinx.config import load_config, load_study
    from pncdolfinx.geometry.design import gene_count
    from pncdolfinx.optimize.checkpoint import resume
    from pncdolfinx.optimize.run import run_key

    config = CONFIGS / f"{ckpt.parent.name}.toml"
    assert config.exists(), f"{ckpt} names no config {config.name}"
    cfg, opt = load_config(config), load_study(config, "optimize")
    ga, extra = resume(ckpt, run_key(cfg, opt))  # CheckpointError on a stale key
    assert ga.generation > 0 and extra["stage"] in (0, 1)
    N = opt.N * (2 if extra["stage"] else 1)  # the stage's pixels per side
    assert ga.population.shape == (opt.population, gene_count(N))


def _collect():
    import importlib.util

    spec = importlib.util.spec_from_file_location("collect", CONFIGS / "collect.py")
    collect = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(collect)
    return collect


def test_collect_keeps_the_cases_it_has_no_results_for(tmp_path):
    """A checkout with some results only (results/ is not committed) keeps the other rows."""
    collect = _collect()
    before = json.loads(NUMBERS.read_text())["fig13"]
    cases = [(label, f"absent{i}", "") for i, label in enumerate(before)]
    numbers, table = collect.same_cavity(tmp_path, "fig13", cases, source="absent0",
                                         before=before)
    assert list(numbers) == list(before)
    for label, kept in before.items():
        assert numbers[label]["dip"] == kept["dip"]
        assert numbers[label]["resonances"] == kept["resonances"]
        assert f"| {label} |" in table
    swept = {label: n["swept"] for label, n in numbers.items()}
    assert swept == {label: k.get("swept", bool(k["resonances"]) or k["dip"] is not None)
                     for label, k in before.items()}  # (older entries: swept if a line)
    assert collect.same_cavity(tmp_path, "fig13", cases, source="absent0") is None
    # a sweep run here for a case whose mode was solved elsewhere: the sweep's dip, the
    # kept mode
    label, folder = cases[1][0], cases[1][1]
    line = {"kind": "dip", "W0": 0.59, "Q": 1e3, "efficiency": 0.5}
    (tmp_path / folder).mkdir()
    (tmp_path / folder / "spectrum.json").write_text(json.dumps({"resonances": [line]}))
    numbers, _ = collect.same_cavity(tmp_path, "fig13", cases, source="absent0",
                                     before=before)
    assert numbers[label]["mode"] == before[label]["mode"]
    assert numbers[label]["dip"] == line and numbers[label]["resonances"] == [line]


def test_collect_rebuilds_a_study_table_from_numbers_alone(tmp_path):
    """Without any GA run here, Fig. 7's table is the one the document holds."""
    import re

    collect = _collect()
    before = json.loads(NUMBERS.read_text())["fig07"]
    cases = [("H = 0", "fig07_h0", "", "fig07_h0.toml"),
             ("H = a", "fig07_h1", "a broad drop", "fig07_h1.toml"),
             ("H = 2a", "fig07_h2", "the best Q", "fig07_h2.toml"),
             ("H = 3a", "fig07_h3", "no filter", "fig07_h3.toml")]
    numbers, table = collect.study(tmp_path, cases, before=before)
    assert numbers == before
    doc = (ROOT / "docs" / "reproduction.md").read_text()
    assert table == re.search(r"<!-- collect:fig07 -->\n(.*?)\n<!-- /collect -->", doc,
                              re.S).group(1)
    assert collect.study(tmp_path, cases) is None  # nothing to report: the table stays


def test_collect_reports_a_study_designs_refined_models(tmp_path):
    """A study case's remeshed model (converge.py --design) joins its entry and a table."""
    collect = _collect()
    before = {label: {k: v for k, v in entry.items() if k != "refined"}  # (the committed
              for label, entry in json.loads(NUMBERS.read_text())["fig07"].items()}  # ones)
    cases = [("H = 2a", "fig07_h2", "the best Q", "fig07_h2.toml"),
             ("H = a", "fig07_h1", "a broad drop", "fig07_h1.toml")]
    dip = {"W0": 0.62612, "efficiency": 0.97, "Q_fwhm": 1.2e5, "Q_eigen": 1.1e5,
           "flagged": False}
    remeshed = {"dofs": 449093, "dip": dip, "shift_linewidths": -35.04}
    (tmp_path / "fig07_h2" / "converge").mkdir(parents=True)
    (tmp_path / "fig07_h2" / "converge" / "converge.json").write_text(
        json.dumps({"remeshed": remeshed}))
    numbers, table = collect.study(tmp_path, cases, before=before)
    assert numbers["H = 2a"]["refined"] == {"remeshed": remeshed}
    assert numbers["H = 2a"]["optimizer"] == before["H = 2a"]["optimizer"]  # not solved here
    assert "refined" not in numbers["H = a"]
    drop = 100 * (0.97 - before["H = 2a"]["optimizer"]["dip"]["efficiency"])
    assert (f"| H = 2a | remeshed device, P2 | 449,093 | 0.6261200 | -35.0 | 97.0% | "
            f"{drop:+.1f} | 120,000 | 110,000 |") in table
    # solved without the optimizer's model (converge.py --design): the shift from the entry's
    base = before["H = a"]["optimizer"]["dip"]
    (tmp_path / "fig07_h1" / "converge").mkdir(parents=True)
    (tmp_path / "fig07_h1" / "converge" / "converge.json").write_text(
        json.dumps({"p3": {"dofs": 1, "dip": dict(dip, W0=base["W0"] + 1e-6)}}))
    numbers, table = collect.study(tmp_path, cases, before=before)
    width = base["W0"] / (base.get("Q_trusted") or base["Q_fwhm"])
    assert numbers["H = a"]["refined"]["p3"]["shift_linewidths"] == pytest.approx(1e-6 / width)
    # a later checkout without that run keeps the refined model from numbers.json
    again, table2 = collect.study(tmp_path / "elsewhere", cases, before=numbers)
    assert again == numbers and table2 == table
    # and ranks on it: a refined model's Q, not the optimizer's
    runs = {f"{p}, seed {i}": {"optimizer": {"dip": {"Q_eigen": 1.0}},
                                "refined": {"p3": {"dip": {"Q_eigen": q}}}}
            for p, qs in (("low", (1, 2)), ("high", (3, 4))) for i, q in enumerate(qs)}
    line = collect.ranking(runs, "low", "high", "p3")
    assert line.startswith("Q (eigen, remeshed device, P3) over runs") and "in 4 of the 4" in line
    assert "in 2 of the 4" in collect.ranking(runs, "low", "high")  # all tie at 1.0


def test_collect_keeps_the_raising_cases_it_has_no_results_for(tmp_path):
    """Fig. 16: a run of one case rebuilds its row; the others keep their numbers and rows."""
    import re

    collect = _collect()
    before = json.loads(NUMBERS.read_text())["fig16"]
    cases = [(label, f"absent{i}", "") for i, label in enumerate(before)]
    assert collect.raising(tmp_path, cases, before=before) is None  # nothing new: kept
    (tmp_path / "absent0").mkdir()  # a closed device's run: no through or back port
    point = {"W": 0.626, "P_in": 0.5, "P_in_ref": 1.0, "P_drop": 0.25}
    (tmp_path / "absent0" / "spectrum.json").write_text(json.dumps({
        "T": [0.0, 0.25], "points": [point], "modes": [], "dofs": 7,
        "resonances": [{"kind": "peak", "W0": 0.626, "Q": 1e3, "efficiency": 0.25}]}))
    numbers, table = collect.raising(tmp_path, cases, before=before)
    first = cases[0][0]
    assert numbers[first]["split"] == {"reflected": 0.5, "drop": 0.25, "W": 0.626}
    assert f"| {first} |  | 0.6260000 | 25.0% | 1,000 | n/a | 50.0 / - / - | 0.25 |" in table
    doc = (ROOT / "docs" / "reproduction.md").read_text()
    kept = re.search(r"<!-- collect:fig16 -->\n(.*?)\n<!-- /collect -->", doc, re.S).group(1)

    def row(text, label):  # a table row's numbers, after its label and the paper's words
        return next(r for r in text.splitlines() if r.startswith(f"| {label} |")).split(" | ")[2:]

    for label in list(before)[1:]:
        assert numbers[label] == before[label]
        assert row(table, label) == row(kept, label), label


def test_collect_fills_an_empty_block_without_touching_the_next():
    """A new figure's block with nothing in it yet: only it is written, the next one kept."""
    collect = _collect()
    doc = ("a\n<!-- collect:new -->\n<!-- /collect -->\nverdict\n"
           "<!-- collect:old -->\nold table\n<!-- /collect -->\nend\n")
    got = collect._replace(doc, "new", "new table")
    assert got == doc.replace("<!-- collect:new -->\n", "<!-- collect:new -->\nnew table\n")
    again = collect._replace(got, "new", "newer")  # a filled block is replaced whole
    assert "newer\n<!-- /collect -->\nverdict" in again and "new table" not in again
    assert again.endswith("<!-- collect:old -->\nold table\n<!-- /collect -->\nend\n")


def _rank_p(hi: list[float], lo: list[float]) -> float:
    """Exact one-sided rank-test p by enumerating every split of the pooled runs."""
    from itertools import combinations

    pooled = hi + lo

    def u(h, rest):  # pairs won by h
        return sum(a > b for a in h for b in rest)

    seen = u(hi, lo)
    splits = list(combinations(range(len(pooled)), len(hi)))
    extreme = sum(u([pooled[i] for i in s], [pooled[j] for j in range(len(pooled))
                                             if j not in s]) >= seen for s in splits)
    return extreme / len(splits)


def test_collect_ranks_two_targets_by_their_runs_q():
    """Fig. 10's ranking line: pairs won and the exact rank-test p, by enumeration."""
    import re

    collect = _collect()

    def runs(qs, prefix):
        return {f"{prefix}, seed {i}": {"optimizer": {"dip": {"Q_eigen": q}}}
                for i, q in enumerate(qs)}

    lo, hi = [2.3e5, 2.5e5, 2.8e5, 2.6e5], [1.8e5, 3.5e5, 6.3e5]
    line = collect.ranking(runs(lo, "low") | runs(hi, "high") | runs([7e5], "centre"),
                           "low", "high")
    won = sum(h > x for h in hi for x in lo)
    assert f"in {won} of the 12 pairs" in line
    assert float(re.search(r"p = ([0-9.e-]+) ", line).group(1)) == pytest.approx(
        _rank_p(hi, lo), rel=1e-3)
    assert "4 runs, mean 255,000" in line and "can give: 0.0286" in line  # 1 / C(7, 3)
    # all of the higher target above: the smallest p; all below: p = 1
    sep = collect.ranking(runs([1, 2, 3], "low") | runs([4, 5, 6], "high"), "low", "high")
    assert "in 9 of the 9 pairs" in sep and "p = 0.05 " in sep
    assert "p = 1 " in collect.ranking(runs([4, 5, 6], "low") | runs([1, 2, 3], "high"),
                                       "low", "high")
    assert collect.ranking(runs([1], "low") | runs([4, 5], "high"), "low", "high") is None
    # the document's own runs
    fig10 = json.loads(NUMBERS.read_text())["fig10"]
    doc = (ROOT / "docs" / "reproduction.md").read_text()
    assert collect.ranking(fig10, "W = 0.5190573 (-1%)", "W = 0.5295448 (+1%)") in doc


def test_collect_ranks_on_each_refined_model_every_run_has():
    """A study's ranking lines: the optimizer's model, then the refined models all runs of
    both targets have, finest first; a model only some runs have is left out."""
    collect = _collect()

    def run(q, **refined):
        return {"optimizer": {"dip": {"Q_eigen": q}},
                "refined": {m: {"dip": {"Q_eigen": v}} for m, v in refined.items()}}

    cases = {"low, seed 0": run(1, remeshed=1.5, h=2.5), "low, seed 1": run(2, remeshed=2.5),
             "high, seed 0": run(3, remeshed=0.5, h=3.5),
             "high, seed 1": run(4, remeshed=3.5, h=4.5), "centre": run(9, p3=9)}
    text = collect.rankings(cases, "low", "high")
    lines = text.split(" Q (eigen")
    assert len(lines) == 2 and lines[0].startswith("Q (eigen) over runs")
    assert lines[1].startswith(", remeshed device, P2) over runs") and "in 2 of the 4" in lines[1]
    cases["low, seed 1"]["refined"]["h"] = {"dip": {"Q_eigen": 5.0}}  # now every run has h
    lines = collect.rankings(cases, "low", "high").split(" Q (eigen")
    assert [line.split(")")[0] for line in lines] == [
        "Q (eigen", ", finer mesh, P2", ", remeshed device, P2"]
    assert "in 2 of the 4" in lines[1]  # h: 3.5, 4.5 against 2.5, 5.0
    assert collect.rankings({"low, seed 0": run(1)}, "low", "high") is None


def test_collect_counts_the_pixels_a_design_differs_in_up_to_its_symmetry(tmp_path, monkeypatch):
    """Fig. 4's line: a design turned or mirrored is the same cavity; each flip counts once."""
    import numpy as np

    collect = _collect()
    monkeypatch.setattr(collect, "ROOT", tmp_path)
    (tmp_path / "docs").mkdir()
    rng = np.random.default_rng(1)
    ref = rng.integers(0, 2, (6, 6))

    def case(name, d):
        np.savetxt(tmp_path / "docs" / f"{name}.txt", d, fmt="%d")
        return {"design": f"{name}.txt"}

    flipped = np.rot90(ref, 1)[:, ::-1].copy()  # the same cavity, placed otherwise
    other = ref.copy()
    other[2, 3] ^= 1
    other[0, 0] ^= 1
    line = collect.pixels_differing({"ref": case("ref", ref), "same": case("same", flipped),
                                     "two": case("two", other)}, "ref")
    assert "same: 0 of 36 pixels (0.0%)" in line
    assert "two: 2 of 36 pixels (5.6%)" in line
    assert f"solid {100 * ref.mean():.1f}%" in line
    assert collect.pixels_differing({"two": case("two", other)}, "ref") is None


@pytest.mark.parametrize("fig", ["fig03c", "fig14a", "fig14a_sym"])
def test_collect_tells_a_distorted_width_from_distorted_wings(tmp_path, fig):
    """A flagged dip whose FWHM agrees with its pole is not said to have a FWHM off its Q.

    Rebuilt from numbers.json alone, each block's footnotes are the document's.
    """
    collect = _collect()
    assert collect._width_is_q({"Q_fwhm": 160228, "Q_rational": 159370, "Q_eigen": 159370})
    assert not collect._width_is_q({"Q_fwhm": 32284, "Q_rational": 61290, "Q_eigen": 61290})
    assert not collect._width_is_q({"Q_fwhm": 1e5})  # nothing to compare it with
    (tmp_path / fig / "converge").mkdir(parents=True)
    (tmp_path / fig / "converge" / "converge.json").write_text("{}")
    _, table = collect.optimized(tmp_path, fig, json.loads(NUMBERS.read_text())[fig])
    notes = [ln for ln in table.splitlines() if ln.startswith("(!)")]
    assert any("agree within 5%" in ln for ln in notes)
    assert any("its FWHM is not its Q" in ln for ln in notes) == (fig != "fig14a_sym")
    doc = (ROOT / "docs" / "reproduction.md").read_text()
    assert all(ln in doc for ln in notes)
