"""Rebuild the tables of docs/reproduction.md from the runs under results/paper/.

Every figure's numbers in the document come from here, so the document cannot disagree with
the runs: each table sits between ``<!-- collect:figNN -->`` and ``<!-- /collect -->``
markers and is rewritten; the numbers also go to ``docs/figures/paper/numbers.json`` (read
by the slow test that re-solves each committed design), the designs to
``docs/figures/paper/<fig>-design.txt`` and the pictures, shrunk below 300 kB, to
``docs/figures/paper/``. A figure without results keeps its table as it was.

    .venv/bin/python examples/paper/collect.py [--results results/paper]

Takes a few seconds (no solving).
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "reproduction.md"
FIGS = ROOT / "docs" / "figures" / "paper"
MAX_PNG = 300_000

# the paper's numbers (../shared/docs/paper-numbers.md), by figure
PAPER = {
    "fig03a": {"W": 0.382547, "efficiency": 0.995},
    "fig03b": {"W": 0.6263142, "efficiency": 0.978, "Q": 107528},
    "fig03c": {"W": 0.7126512, "efficiency": 0.994},
    "fig09a": {"W": 0.394831},
    "fig09b": {"W": 0.5243017, "Q": 123381},
    "fig09c": {"W": 0.6102969},
}
MODEL_NAMES = {"optimizer": "optimizer's model (pixel cavity glued to the exterior)",
               "remeshed": "remeshed device, P2", "p3": "remeshed device, P3",
               "h": "finer mesh, P2 (h/sqrt 2, h/2 in the cavity)"}


def _png(src: Path, name: str) -> str | None:
    """Copy a picture into docs/figures/paper, shrunk until it is below 300 kB."""
    if not src.exists():
        return None
    FIGS.mkdir(parents=True, exist_ok=True)
    dst = FIGS / name
    shutil.copyfile(src, dst)
    if dst.stat().st_size > MAX_PNG:
        from PIL import Image

        img = Image.open(src)
        scale = 1.0
        while dst.stat().st_size > MAX_PNG and scale > 0.2:
            scale *= 0.8
            small = img.resize((int(img.width * scale), int(img.height * scale)),
                               Image.LANCZOS)
            small.save(dst, optimize=True)
    return f"figures/paper/{name}"


def _fmt(x, spec: str = ".4g") -> str:
    return "n/a" if x is None else format(x, spec)


def bands(res: Path) -> tuple[dict, str] | None:
    """Fig. 2: the complete gaps and the guided branches at the targets."""
    path = res / "fig02" / "bands.json"
    if not path.exists():
        return None
    data = json.loads(path.read_text())
    paper = {"sh": "0.346-0.781 (77.2%)", "inplane": "0.392-0.616 (44.4%)"}
    rows, numbers = [], {}
    for pol, cell in data["unit_cell"].items():
        gaps = cell["gaps"]
        big = max(gaps, key=lambda g: g["upper"] - g["lower"]) if gaps else None
        guide = data.get("waveguide", {}).get(pol) or {}
        cross = {w: len(c) for w, c in guide.get("target_crossings", {}).items()}
        numbers[pol] = {"gap": [big["lower"], big["upper"]] if big else None,
                        "relative": big["relative"] if big else None, "crossings": cross}
        rows.append(f"| {pol} | {paper.get(pol, 'n/a')} | "
                    + (f"{big['lower']:.4f}-{big['upper']:.4f} ({100 * big['relative']:.1f}%)"
                       if big else "none") + " | "
                    + (", ".join(f"{n} at W = {w}" for w, n in cross.items())
                       or "n/a") + " |")
    table = ("| polarization | paper's gap | ours | guided branches crossing the targets |\n"
             "|---|---|---|---|\n" + "\n".join(rows))
    pic = _png(res / "fig02" / "bands.png", "fig02-bands.png")
    if pic:
        table += f"\n\n![bands and waveguide dispersion]({pic})"
    return numbers, table


def optimized(res: Path, fig: str) -> tuple[dict, str] | None:
    """Figs. 3 and 9: the GA run, and the resonance on every model of the design."""
    run = res / fig
    if not (run / "result.json").exists():
        return None
    result = json.loads((run / "result.json").read_text())
    design = np.load(run / "best_design.npz")["design"].astype(int)
    FIGS.mkdir(parents=True, exist_ok=True)
    np.savetxt(FIGS / f"{fig}-design.txt", design, fmt="%d")
    hist = json.loads((run / "history.json").read_text())
    gens = [p["history"][-1]["generation"] + 1 for p in hist.get("previous", []) if p["history"]]
    gens.append(hist["history"][-1]["generation"] + 1 if hist["history"] else 0)
    paper = PAPER[fig]
    numbers = {"target": paper["W"], "fitness": result["best_fitness"],
               "evaluations": result["evaluations"], "generations": gens,
               "N": result["N"], "design": f"figures/paper/{fig}-design.txt"}
    conv = run / "converge" / "converge.json"
    models = json.loads(conv.read_text()) if conv.exists() else {}
    numbers["models"] = models
    lines = [f"GA: {' + '.join(map(str, gens))} generations "
             f"({result['evaluations']:,} evaluations), best fitness "
             f"{result['best_fitness']:.4g}; design {result['N']} x {result['N']} "
             f"([text](figures/paper/{fig}-design.txt)).", ""]
    head = ("| model | dofs | dip W0 | offset (linewidths) | drop | Q (FWHM) | Q (eigen) "
            "| Q (rational) | Fano q | T at target | shift from optimizer's (linewidths) |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|")
    rows = [f"| paper | | {paper['W']} (target) | | "
            + (f"{100 * paper['efficiency']:.1f}%" if "efficiency" in paper else "n/a")
            + f" | {paper.get('Q', 'n/a')} | | | | | |"]
    for name, s in models.items():
        d = s.get("dip")
        if not d:
            rows.append(f"| {MODEL_NAMES.get(name, name)} | {s['dofs']:,} | no dip | | | | | "
                        f"| | {_fmt(s.get('T_target'))} | |")
            continue
        rows.append(
            f"| {MODEL_NAMES.get(name, name)} | {s['dofs']:,} | {d['W0']:.7f} | "
            f"{_fmt(d.get('offset_linewidths'), '+.2f')} | {100 * d['efficiency']:.2f}% | "
            f"{d['Q_fwhm']:,.0f} | {_fmt(d.get('Q_eigen'), ',.0f')} | "
            f"{_fmt(d.get('Q_rational'), ',.0f')} | {_fmt(d.get('fano_q'), '.3g')} | "
            f"{_fmt(s.get('T_target'))} | {_fmt(s.get('shift_linewidths'), '+.2f')} |")
    lines += [head, *rows]
    for src, name, alt in (
            (run / "best_design.png", f"{fig}-design.png", "design"),
            (run / "converge" / "optimizer" / "spectrum.png", f"{fig}-spectrum.png",
             "spectrum on the optimizer's model"),
            (run / "converge" / "field.png", f"{fig}-field.png", "field at the resonance"),
            (run / "converge" / "field_fe.png", f"{fig}-field-fe.png",
             "field on the finite-element mesh")):
        pic = _png(src, name)
        if pic:
            lines.append(f"\n![{alt}]({pic})")
    return numbers, "\n".join(lines)


def _replace(doc: str, fig: str, table: str) -> str:
    pat = re.compile(rf"(<!-- collect:{fig} -->\n).*?(\n<!-- /collect -->)", re.S)
    if not pat.search(doc):
        raise SystemExit(f"{DOC}: no <!-- collect:{fig} --> block")
    return pat.sub(lambda m: m.group(1) + table + m.group(2), doc)


def main(argv=None) -> int:
    """Rebuild every figure's table that has results; keep the others."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--results", default=str(ROOT / "results" / "paper"))
    args = p.parse_args(argv)
    res = Path(args.results)
    numbers_path = FIGS / "numbers.json"
    numbers = json.loads(numbers_path.read_text()) if numbers_path.exists() else {}
    doc = DOC.read_text()
    collected = {"fig02": bands(res)}
    for fig in PAPER:
        collected[fig] = optimized(res, fig)
    for fig, got in collected.items():
        if got is None:
            print(f"{fig}: no results under {res}, left as it is")
            continue
        numbers[fig], table = got
        doc = _replace(doc, fig, table)
        print(f"{fig}: table rebuilt")
    DOC.write_text(doc)
    FIGS.mkdir(parents=True, exist_ok=True)
    numbers_path.write_text(json.dumps(numbers, indent=1, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
