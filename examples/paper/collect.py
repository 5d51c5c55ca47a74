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
import math
import re
import shutil
from pathlib import Path

import numpy as np

from pncdolfinx.optimize.convergence import _shifts  # (json and numpy only: no solver)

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
    "fig09a_resolved": {"W": 0.394831},  # 9a again, the cavity on the 120 grid
    "fig09b": {"W": 0.5243017, "Q": 123381},
    "fig09c": {"W": 0.6102969},
    "fig11": {"W": 0.5976896, "efficiency": 0.86, "Q": 1562581},
    "fig11_sym": {"W": 0.5976896, "efficiency": 0.86, "Q": 1562581},  # 11 again: paper
    # scale, q_min 2e5, scored on the exterior meshed as mirror halves
    "fig14a": {"W": 0.5979998, "efficiency": 0.92, "Q": 218442},
    "fig14a_sym": {"W": 0.5979998, "efficiency": 0.92, "Q": 218442},  # 14a again: paper
    # scale, q_min 2e5, scored on the exterior meshed as mirror halves
}
MODEL_NAMES = {"optimizer": "optimizer's model (pixel cavity glued to the exterior)",
               "remeshed": "remeshed device, P2", "p3": "remeshed device, P3",
               "h": "finer mesh, P2 (h/sqrt 2, h/2 in the cavity)",
               "optimizer_sym": "optimizer's model, mirror halves (its exterior meshed about "
                                "the cavity)",
               "remeshed_sym": "remeshed device, P2, mirror halves (meshed about the cavity)",
               "p3_sym": "remeshed device, P3, mirror halves",
               "h_sym": "finer mesh, P2, mirror halves"}


def _width_is_q(d: dict) -> bool:
    """Does a flagged dip's FWHM agree with its pole (rational fit, eigenfrequency)?

    Then the Fano fit or the cavity intensity (the line's wings) set the flag of
    ``spectrum.q_agreement``, not its width.
    """
    from pncdolfinx.spectrum import POLE_TOL, pole_spread

    width = pole_spread({k: d.get(f"Q_{k}") for k in ("fwhm", "rational", "eigen")})
    return width is not None and width <= POLE_TOL


def _mode_text(c: dict) -> str:
    """``0.5976828 (Q 287,667, odd)``: a cavity mode, with its parity when it has one."""
    from pncdolfinx.analysis.symmetry import parity_label

    p = c.get("parity")
    label = parity_label(p)
    if label == "mixed":
        label = f"mixed {p:+.2f}"
    return f"{c['W0']:.7f} (Q {c['Q']:,.0f}" + (f", {label})" if label else ")")


def _by_model(models: dict) -> dict:
    """``{model: summary}`` in the order of MODEL_NAMES (others last)."""
    order = list(MODEL_NAMES)
    return dict(sorted(models.items(),
                       key=lambda kv: order.index(kv[0]) if kv[0] in order else len(order)))


def _model_label(name: str) -> str:
    """A model's short name for a table cell: MODEL_NAMES' without its parenthesis."""
    return MODEL_NAMES.get(name, name).split(" (")[0]


def _png(src: Path, name: str) -> str | None:
    """Copy a picture into docs/figures/paper, shrunk until it is below 300 kB."""
    dst = FIGS / name
    if not src.exists():  # a committed picture of a run that is not here stays
        return f"figures/paper/{name}" if dst.exists() else None
    FIGS.mkdir(parents=True, exist_ok=True)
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


def _ga_run(run: Path, name: str) -> tuple[dict, list[int]]:
    """A GA run's result.json and generations per stage; its design to <name>-design.txt."""
    result = json.loads((run / "result.json").read_text())
    design = np.load(run / "best_design.npz")["design"].astype(int)
    FIGS.mkdir(parents=True, exist_ok=True)
    np.savetxt(FIGS / f"{name}-design.txt", design[::-1], fmt="%d")  # top row first
    hist = json.loads((run / "history.json").read_text())
    gens = [p["history"][-1]["generation"] + 1 for p in hist.get("previous", [])
            if p["history"]]
    gens.append(hist["history"][-1]["generation"] + 1 if hist["history"] else 0)
    return result, gens


def optimized(res: Path, fig: str, before: dict | None = None) -> tuple[dict, str] | None:
    """Figs. 3 and 9: the GA run, and the resonance on every model of the design.

    Without the GA run's files (a fresh checkout: ``results/`` is not committed) but with a
    ``converge/converge.json`` of the committed design, the GA's numbers are kept from
    ``before`` (the figure's entry of numbers.json), and so are the models this checkout's
    ``converge.json`` does not hold (solved on another machine); the others are rebuilt.
    """
    run = res / fig
    conv = run / "converge" / "converge.json"
    if (run / "result.json").exists():
        result, gens = _ga_run(run, fig)
        numbers = {"target": PAPER[fig]["W"], "fitness": result["best_fitness"],
                   "evaluations": result["evaluations"], "generations": gens,
                   "N": result["N"], "design": f"figures/paper/{fig}-design.txt"}
        kept = {}
    elif conv.exists() and before and "fitness" in before:
        numbers = {k: before[k] for k in ("target", "fitness", "evaluations", "generations",
                                          "N", "design")}
        kept = before.get("models", {})  # the committed design's models solved elsewhere
    else:
        return None
    paper = PAPER[fig]
    models = {**kept, **(json.loads(conv.read_text()) if conv.exists() else {})}
    _shifts({m: s for m, s in models.items()  # (a model solved here beside an optimizer's
             if m == "optimizer" or "shift_linewidths" not in s})  # model solved elsewhere)
    models = _by_model(models)
    numbers["models"] = models
    gens = numbers["generations"]
    lines = [f"GA: {' + '.join(map(str, gens))} generations "
             f"({numbers['evaluations']:,} evaluations), best fitness "
             f"{numbers['fitness']:.4g}; design {numbers['N']} x {numbers['N']} "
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
            f"{d['Q_fwhm']:,.0f}{' (!)' if d.get('flagged') else ''} | "
            f"{_fmt(d.get('Q_eigen'), ',.0f')} | "
            f"{_fmt(d.get('Q_rational'), ',.0f')} | {_fmt(d.get('fano_q'), '.3g')} | "
            f"{_fmt(s.get('T_target'))} | {_fmt(s.get('shift_linewidths'), '+.2f')} |")
    lines += [head, *rows]
    flagged = {n: s["dip"] for n, s in models.items() if s.get("dip", {}).get("flagged")}
    if any(not _width_is_q(d) for d in flagged.values()):
        lines += ["", "(!) the Q estimates of this line disagree by more than 20% (a "
                  "neighbouring resonance distorts it): its FWHM is not its Q; the complex "
                  "eigenfrequency's Q is the one to read."]
    wings = [MODEL_NAMES.get(n, n) for n, d in flagged.items() if _width_is_q(d)]
    if wings:
        lines += ["", f"(!) {'; '.join(wings)}: the Fano fit's or the cavity intensity's "
                  "Q departs by more than 20% from the others, while the FWHM, the rational "
                  "fit's pole and the complex eigenfrequency agree within 5%: a neighbouring "
                  "resonance distorts the line's wings, not its width."]
    several = {n: m["cavity_modes"] for n, m in models.items()
               if len(m.get("cavity_modes", [])) > 1}
    if several:  # 3c: R_A and R_B, on every model
        lines += ["", "Cavity modes found near the target (complex eigenfrequencies, W0 and Q):"]
        lines += [f"- {MODEL_NAMES.get(n, n)}: " + ", ".join(map(_mode_text, cm))
                  for n, cm in several.items()]
    spec_path = run / "converge" / "optimizer" / "spectrum.json"
    res_all = (json.loads(spec_path.read_text()).get("resonances", []) if spec_path.exists()
               else (before or {}).get("resonances") if kept else None)
    if res_all is not None:  # every resonance of the optimizer's sweep (3c: R_A and R_B)
        numbers["resonances"] = res_all
        if res_all:
            lines += ["", "Resonances in the optimizer's model's sweep: " + "; ".join(
                f"{'dip' if r['kind'] == 'dip' else 'peak'} at {r['W0']:.7f} "
                f"(Q {r['Q']:,.0f}, {'drop' if r['kind'] == 'dip' else 'raise'} "
                f"{100 * r['efficiency']:.1f}%)" for r in res_all) + "."]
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


def intensity(res: Path, fig: str = "fig06", source: str = "fig03b",
              paper: tuple[tuple[str, str, str], ...] = (
                  ("paper (intensity)", "1.362e-6", "459,848"),
                  ("paper (T dip, Fig. 3b)", "", "107,528"))) -> tuple[dict, str] | None:
    """Figs. 6 and 12: the cavity's energy against W on the optimizer's model of a cavity.

    The peak's FWHM and Q beside the cavity mode's complex eigenfrequency and the T dip;
    the picture overlays the Lorentzian of the eigenfrequency on the sampled intensity.
    ``source``: the GA run whose converge run sampled it; ``paper``: (row, FWHM, Q) rows.
    """
    from pncdolfinx.analysis.spectra import find_resonances

    run = res / source / "converge"
    spec_path, conv = run / "optimizer" / "spectrum.json", run / "converge.json"
    if not (spec_path.exists() and conv.exists()):
        return None
    spec = json.loads(spec_path.read_text())
    model = json.loads(conv.read_text()).get("optimizer", {})
    if spec.get("cavity_intensity") is None or not model.get("mode"):
        return None
    W = np.asarray(spec["W"], dtype=float)
    inten = np.asarray(spec["cavity_intensity"], dtype=float)
    y = inten / inten.max()
    peaks = [r for r in find_resonances(W, y, prominence=0.3) if r.kind == "peak"]
    if not peaks:
        return None
    pk = max(peaks, key=lambda r: r.T0)
    mode, dip = model["mode"], model.get("dip", {})
    numbers = {"W0": pk.W0, "fwhm": pk.fwhm, "Q": pk.Q, "samples_in_fwhm": pk.samples_in_fwhm,
               "mode": mode, "dip_Q_fwhm": dip.get("Q_fwhm")}
    table = ("| | peak W0 | FWHM | Q |\n|---|---|---|---|\n"
             + "".join(f"| {row} | | {fwhm + ' ' if fwhm else ''}| {q} |\n"
                       for row, fwhm, q in paper)
             + f"| ours, cavity intensity | {pk.W0:.7f} | {pk.fwhm:.4g} | {pk.Q:,.0f} |\n"
             f"| ours, cavity mode (eigenfrequency) | {mode['W0']:.7f} | "
             f"{mode['W0'] / mode['Q']:.4g} | {mode['Q']:,.0f} |\n"
             + (f"| ours, T dip | {dip['W0']:.7f} | {dip['W0'] / dip['Q_fwhm']:.4g} | "
                f"{dip['Q_fwhm']:,.0f} |" if dip else ""))
    from pncdolfinx.viz import _pyplot

    plt = _pyplot()
    _, ax = plt.subplots(figsize=(6, 4))
    g = mode["W0"] / mode["Q"] / 2
    Wf = np.linspace(W.min(), W.max(), 800)
    ax.plot((Wf - mode["W0"]) * 1e6, g**2 / ((Wf - mode["W0"]) ** 2 + g**2), "-",
            color="#d62728", lw=1, label=f"Lorentzian of the mode, Q {mode['Q']:,.0f}")
    ax.plot((W - mode["W0"]) * 1e6, y, "o", color="k", ms=3,
            label=f"cavity energy (sampled), Q {pk.Q:,.0f}")
    ax.set_xlabel(f"(W - {mode['W0']:.7f}) x 1e6")
    ax.set_ylabel("cavity energy / its maximum")
    ax.set_xlim(-10 * g * 1e6, 10 * g * 1e6)
    ax.legend(fontsize=8)
    ax.set_title(f"Fig. {int(fig[3:])}: the Fig. {source[3:].lstrip('0')} cavity's intensity "
                 "spectrum (optimizer's model)", fontsize=9)
    FIGS.mkdir(parents=True, exist_ok=True)
    fig_png = f"{fig}-intensity.png"
    ax.figure.savefig(FIGS / fig_png, dpi=110, bbox_inches="tight")
    plt.close(ax.figure)
    table += f"\n\n![cavity intensity spectrum](figures/paper/{fig_png})"
    return numbers, table


def _dip(spec_path: Path, near: float | None = None) -> dict | None:
    """The deepest dip of a saved spectrum (the one nearest ``near``, when given)."""
    if not spec_path.exists():
        return None
    dips = [r for r in json.loads(spec_path.read_text()).get("resonances", [])
            if r["kind"] == "dip"]
    if near is not None and dips:
        return min(dips, key=lambda r: abs(r["W0"] - near))
    return max(dips, key=lambda r: r["efficiency"]) if dips else None


def same_cavity(res: Path, fig: str, cases: list[tuple[str, str, str]],
                source: str = "fig03b", before: dict | None = None) -> tuple[dict, str] | None:
    """Figs. 8 and 13: an optimized cavity moved on its device; its mode and its dip on each.

    ``cases``: (label, result folder under ``res``, the paper's numbers); the folder
    ``source`` (the GA run of the cavity) stands for its own device (the remeshed P2 model
    of its converge run). A case (or a sweep) this checkout has no results for keeps its
    numbers from ``before`` (the figure's entry of numbers.json: solved elsewhere).
    """
    rows, numbers, more = [], {}, []
    before = before or {}
    for label, folder, paper in cases:
        lines = []  # every resonance of the sweep (the table shows the deepest dip)
        kept = before.get(label) or {}
        if folder == source:
            conv = res / source / "converge" / "converge.json"
            s = json.loads(conv.read_text()).get("remeshed") if conv.exists() else None
            mode = s["mode"] if s and s.get("mode") else None
            modes = s.get("cavity_modes", []) if s else []
            dip = s.get("dip") if s else None
            if dip:
                dip = {"W0": dip["W0"], "Q": dip["Q_fwhm"], "efficiency": dip["efficiency"]}
            spec = res / source / "converge" / "remeshed" / "spectrum.json"
            has_mode = has_dip = s is not None
        else:
            mpath = res / folder / "mode.json"
            got = json.loads(mpath.read_text()) if mpath.exists() else {}
            modes = [{"W0": m["W_real"], "Q": m["Q"], "fraction": m["fraction"]}
                     for m in got.get("modes", [])]
            W = got.get("W_target", 0.0)  # the row's mode: the cavity's nearest the target
            mode = min((m for m in modes if m["fraction"] >= 0.1),
                       key=lambda m: abs(m["W0"] - W), default=None)
            has_mode = mpath.exists()
            if not has_mode and kept:  # its mode solved elsewhere
                mode, modes = kept.get("mode"), kept.get("cavity_modes", [])
            spec = res / folder / "spectrum.json"
            dip = _dip(spec, mode["W0"] if mode else None)  # the row's mode's line
            has_dip = spec.exists()
        swept = spec.exists()
        if swept:
            lines = json.loads(spec.read_text()).get("resonances", [])
        if not (has_mode or has_dip or kept):
            continue
        if not has_mode:  # solved elsewhere: its numbers as numbers.json holds them
            mode, modes = kept.get("mode"), kept.get("cavity_modes", [])
        if not has_dip:
            dip = kept.get("dip")
        if not swept and kept:  # (entries older than "swept" were swept if they hold a line)
            lines = kept.get("resonances", [])
            swept = kept.get("swept", bool(lines) or kept.get("dip") is not None)
        modes = [m for m in modes if m["fraction"] >= 0.1]  # the cavity's, not the guide's
        numbers[label] = {"mode": mode, "dip": dip, "cavity_modes": modes, "resonances": lines,
                          "swept": swept}
        if len(modes) > 1 or len([r for r in lines if r["kind"] == "dip"]) > 1:
            more.append(f"- {label}: cavity modes " + (", ".join(
                f"{m['W0']:.7f} (Q {m['Q']:,.0f}, {100 * m['fraction']:.0f}% in the cavity)"
                for m in modes) or "none") + "; sweep: " + ("; ".join(
                    f"dip at {r['W0']:.7f} (Q {r['Q']:,.0f}, drop {100 * r['efficiency']:.1f}%)"
                    for r in lines if r["kind"] == "dip")  # (a maximum between two is no line)
                    or ("no resonance" if swept else "not run")))
        rows.append(f"| {label} | {paper} | "
                    + (f"{mode['W0']:.7f} | {mode['Q']:,.0f} | " if mode else "n/a | | ")
                    + (f"{dip['W0']:.7f} | {dip['Q']:,.0f} | {100 * dip['efficiency']:.1f}% |"
                       if dip else ("no dip | | |" if swept else "not run | | |")))
    if not rows:
        return None
    table = ("| case | paper | cavity mode W0 | Q (eigen) | dip W0 | Q (FWHM) | drop |\n"
             "|---|---|---|---|---|---|---|\n" + "\n".join(rows))
    if more:
        table += ("\n\nEvery cavity mode (at least 10% of its energy in the cavity) and every "
                  "dip of the sweep:\n" + "\n".join(more))
    for label, folder, _ in cases:
        name = f"{fig}-{folder}-spectrum.png"
        pic = _png(res / folder / "spectrum.png", name) if folder != source else None
        if pic:
            table += f"\n\n![{label}: spectrum]({pic})"
    return numbers, table


def study(res: Path, cases: list[tuple[str, str, str, str]],
          before: dict | None = None, summary=None) -> tuple[dict, str] | None:
    """Figs. 4, 5, 7 and 10: one GA run per case, each reported on the optimizer's model.

    ``cases``: (label, result folder under ``res``, the paper's words, the GA's config
    under examples/paper/). Each row: the
    generations run, the best fitness, and the dip of the optimizer's model's sweep
    (``converge.py --models optimizer``) with its Q from the FWHM and the eigenfrequency.
    A case this checkout has no run of keeps its numbers from ``before`` (the figure's
    entry of numbers.json). Each case's entry names its design and config, for the slow
    test that solves the design again on the optimizer's model. The refined models a
    case's ``converge.json`` holds (``converge.py --models remeshed,p3,h``, with the GA
    run or with ``--design`` its committed design) go to its entry's ``refined`` and to
    a second table, each with its shift from the optimizer's model; those this checkout
    has not solved are kept from ``before``. ``summary(numbers)``: a line under the
    tables (``None``: none), as Fig. 10's :func:`ranking`.
    """
    rows, numbers, before = [], {}, before or {}
    for label, folder, paper, config in cases:
        run = res / folder
        conv = run / "converge" / "converge.json"
        solved = json.loads(conv.read_text()) if conv.exists() else {}
        if (run / "result.json").exists():
            result, gens = _ga_run(run, folder)
            numbers[label] = {"generations": gens, "fitness": result["best_fitness"],
                              "evaluations": result["evaluations"],
                              "optimizer": solved.get("optimizer", {})}
            kept = (before.get(label) or {}).get("refined", {})
        elif label in before:  # run elsewhere: its numbers as numbers.json holds them
            numbers[label] = dict(before[label])
            kept = before[label].get("refined", {})
        else:
            rows.append(f"| {label} | {paper} | not run | | | | | | |")
            continue
        refined = {**kept, **{m: s for m, s in solved.items() if m != "optimizer"}}
        # a run by --design has no optimizer's model beside it: its shift from the entry's
        base = (numbers[label].get("optimizer") or {}).get("dip")
        _shifts({"optimizer": {"dip": base} if base else {},  # (a copy: no 0 written there)
                 **{m: s for m, s in refined.items() if "shift_linewidths" not in s}})
        if refined:
            numbers[label]["refined"] = _by_model(refined)
        numbers[label].update(design=f"figures/paper/{folder}-design.txt", config=config)
        gens, model = numbers[label]["generations"], numbers[label]["optimizer"]
        d = model.get("dip")
        rows.append(f"| {label} | {paper} | {' + '.join(map(str, gens))} | "
                    f"{numbers[label]['fitness']:.4g} | "
                    + (f"{d['W0']:.7f} | {_fmt(d.get('offset_linewidths'), '+.2f')} | "
                       f"{100 * d['efficiency']:.1f}% | "
                       f"{d['Q_fwhm']:,.0f}{' (!)' if d.get('flagged') else ''} | "
                       f"{_fmt(d.get('Q_eigen'), ',.0f')} |" if d else
                       ("no dip | | | | |" if model else "not solved | | | | |")))
    if not numbers:
        return None
    table = ("| case | paper | generations | best fitness | dip W0 | offset (linewidths) "
             "| drop | Q (FWHM) | Q (eigen) |\n|---|---|---|---|---|---|---|---|---|\n"
             + "\n".join(rows))
    table += refined_table(numbers)
    line = summary(numbers) if summary else None
    if line:
        table += f"\n\n{line}"
    for label, folder, _, _ in cases:
        for src, name, alt in ((res / folder / "best_design.png", f"{folder}-design.png",
                                "design"),
                               (res / folder / "converge" / "optimizer" / "spectrum.png",
                                f"{folder}-spectrum.png", "spectrum")):
            pic = _png(src, name)
            if pic:
                table += f"\n\n![{label}: {alt}]({pic})"
    return numbers, table


def refined_table(numbers: dict) -> str:
    """A study's cases on their refined models: each dip beside the optimizer's model's.

    One row per case and refined model in ``numbers[label]["refined"]``: its dip, the
    shift of W0 from the optimizer's model in linewidths (``shift_linewidths``), the
    drop, both Q and the change of the drop from the optimizer's model in percentage
    points. Empty when no case has a refined model.
    """
    rows = []
    for label, n in numbers.items():
        base = ((n.get("optimizer") or {}).get("dip") or {}).get("efficiency")
        for name, s in (n.get("refined") or {}).items():
            d = s.get("dip")
            model = _model_label(name)
            if not d:
                rows.append(f"| {label} | {model} | {s['dofs']:,} | no dip | | | | | |")
                continue
            change = (f"{round(100 * (d['efficiency'] - base), 1) + 0.0:+.1f}"
                      if base is not None else "")  # (+ 0.0: no "-0.0")
            rows.append(
                f"| {label} | {model} | {s['dofs']:,} | {d['W0']:.7f} | "
                f"{_fmt(s.get('shift_linewidths'), '+.1f')} | "
                f"{100 * d['efficiency']:.1f}% | {change} | "
                f"{d['Q_fwhm']:,.0f}{' (!)' if d.get('flagged') else ''} | "
                f"{_fmt(d.get('Q_eigen'), ',.0f')} |")
    if not rows:
        return ""
    return ("\n\nThe designs refined (the dip of each model's own sweep; W0 shift from the "
            "optimizer's model in its linewidths, drop change in percentage points):\n\n"
            "| case | model | dofs | dip W0 | shift (linewidths) | drop | drop change "
            "| Q (FWHM) | Q (eigen) |\n|---|---|---|---|---|---|---|---|---|\n"
            + "\n".join(rows))


def ranking(numbers: dict, low: str, high: str, model: str = "optimizer") -> str | None:
    """Figs. 10 and 4: do the GA runs of one target (model) give larger Q than another's?

    ``numbers``: a study's cases; ``low``, ``high``: the label prefixes of the two targets'
    (model sizes') runs (every seed of one). Compares their Q (eigen) on ``model`` (the
    optimizer's, or a refined model of the cases' ``refined``: ``remeshed``, ``p3``): the
    means, the pairs (one run of each target) won by the higher target, and the exact
    one-sided Mann-Whitney p that the higher target's Q is larger, beside the smallest p
    so many runs could give (all of one target above all of the other). ``None`` when
    either target has fewer than two runs with a Q.
    """
    from math import comb

    from scipy.stats import mannwhitneyu

    def q(prefix):
        dips = [((n.get("optimizer") if model == "optimizer" else
                  (n.get("refined") or {}).get(model)) or {}).get("dip")
                for label, n in numbers.items() if label.startswith(prefix)]
        return [d["Q_eigen"] for d in dips if d and d.get("Q_eigen")]

    lo, hi = q(low), q(high)
    if len(lo) < 2 or len(hi) < 2:
        return None
    test = mannwhitneyu(hi, lo, alternative="greater", method="exact")
    won, p = test.statistic, test.pvalue  # U: the pairs won by ``high`` (a tie counts 1/2)
    on = "" if model == "optimizer" else f", {_model_label(model)}"
    return (f"Q (eigen{on}) over runs: {low}: {len(lo)} runs, mean {np.mean(lo):,.0f} "
            f"({min(lo):,.0f}-{max(lo):,.0f}); {high}: {len(hi)} runs, mean "
            f"{np.mean(hi):,.0f} ({min(hi):,.0f}-{max(hi):,.0f}). {high} has the larger Q "
            f"in {won:g} of the {len(lo) * len(hi)} pairs; one-sided Mann-Whitney p = "
            f"{p:.3g} (the smallest {len(hi)} against {len(lo)} runs can give: "
            f"{1 / comb(len(lo) + len(hi), len(lo)):.3g}).")


def rankings(numbers: dict, low: str, high: str) -> str | None:
    """A study's ranking lines: the optimizer's model, then each refined model all runs have.

    The refined models come finest first (P3, the finer P2, the remeshed P2). One that only
    some runs of the two targets were solved on is left out: its line would rank a subset
    of the runs beside the whole set.
    """
    runs = [n for label, n in numbers.items() if label.startswith((low, high))]
    common = [m for m in ("p3", "h", "remeshed")
              if runs and all(((n.get("refined") or {}).get(m) or {}).get("dip")
                              for n in runs)]
    return " ".join(filter(None, (ranking(numbers, low, high, m)
                                  for m in ("optimizer", *common)))) or None


def _mode_q(spec: dict, r: dict) -> float | None:
    """Q of the spectrum's cavity mode nearest resonance ``r``, when it lies within the line."""
    modes = [m for m in spec.get("modes", []) if m.get("Q")]
    near = min(modes, key=lambda m: abs(m["W0"] - r["W0"]), default=None)
    return near["Q"] if near and abs(near["W0"] - r["W0"]) < r["fwhm"] else None


def _peak(spec: dict) -> dict | None:
    """The highest peak of a saved spectrum, with its cavity mode's Q when one was found."""
    peaks = [r for r in spec.get("resonances", []) if r["kind"] == "peak"]
    if not peaks:
        return None
    pk = max(peaks, key=lambda r: r["efficiency"])
    return {"W0": pk["W0"], "efficiency": pk["efficiency"], "Q": pk["Q"],
            "Q_eigen": _mode_q(spec, pk)}


def _raising_numbers(spec: dict) -> dict:
    """Highest peak, where the power goes at the sample nearest it, the other peaks."""
    pk = _peak(spec)
    split = None
    if pk:
        p = min(spec["points"], key=lambda p: abs(p["W"] - pk["W0"]))
        ref = p["P_in_ref"]
        split = {"reflected": 1 - p["P_in"] / ref, "drop": p["P_drop"] / ref, "W": p["W"]}
        split.update({k: p[f"P_{port}"] / ref for k, port in (("through", "out"),
                                                              ("back", "back"))
                      if f"P_{port}" in p})
    others = [r for r in spec.get("resonances", []) if r["kind"] == "peak"
              and pk and r["W0"] != pk["W0"]]
    return {"peak": pk, "T_max": float(np.max(spec["T"])), "dofs": spec.get("dofs"),
            "split": split, "other_peaks": others}


def _percent(x: float) -> str:
    return f"{round(100 * x, 1) + 0.0:.1f}"  # (+ 0.0: no "-0.0" for a reflection of -1e-5)


def raising(res: Path, cases: list[tuple[str, str, str]], *, before: dict | None = None,
            pictures: tuple[str, ...] | None = None, fields: tuple[str, ...] = (),
            summary=None) -> tuple[dict, str] | None:
    """Fig. 16: raising filters with the Fig. 3b cavity; ``cases`` are (label, folder, paper).

    The raised power is the lower guide's right port over the incident power; each row is
    the spectrum's highest peak (none: no raising filter) and the largest T in the window.
    Where the guides end (``RaisingFilter.ends``) there is no through or back port: "-".
    A case without its results keeps its numbers from ``before`` (the previous
    numbers.json). ``pictures``: the folders whose spectrum is shown (``None``: all);
    ``fields``: those whose field at the peak is shown too; ``summary(numbers)``: an
    optional line (or ``None``) under the table.
    """
    rows, numbers, fresh = [], {}, False
    for label, folder, paper in cases:
        path = res / folder / "spectrum.json"
        if path.exists():
            numbers[label] = _raising_numbers(json.loads(path.read_text()))
            fresh = True
        elif (before or {}).get(label):
            numbers[label] = before[label]
        else:
            rows.append(f"| {label} | {paper} | not run | | | | | | |")
            continue
        n = numbers[label]
        pk, split = n["peak"], n["split"]
        rows.append(f"| {label} | {paper} | "
                    + (f"{pk['W0']:.7f} | {100 * pk['efficiency']:.1f}% | {pk['Q']:,.0f} | "
                       f"{_fmt(pk['Q_eigen'], ',.0f')} | " + " / ".join(
                           _percent(split[k]) if k in split else "-"
                           for k in ("reflected", "through", "back"))
                       + " |" if pk else "no peak | | | | |")
                    + f" {n['T_max']:.3g} |")
    if not fresh:
        return None
    table = ("| case | paper | peak W0 | raised (P_drop / P_incident) | Q (FWHM) | Q (eigen) "
             "| at the peak: reflected / through / back (%) | largest T in the window |\n"
             "|---|---|---|---|---|---|---|---|\n" + "\n".join(rows))
    for label, n in numbers.items():
        if n["other_peaks"]:
            table += (f"\n\n{label}: also " + "; ".join(
                f"a peak at {r['W0']:.7f} (raised {100 * r['efficiency']:.1f}%, Q "
                f"{r['Q']:,.0f})" for r in n["other_peaks"]) + ".")
    line = summary(numbers) if summary else None
    if line:
        table += "\n\n" + line
    for label, folder, _ in cases:
        shown = pictures is None or folder in pictures
        pic = _png(res / folder / "spectrum.png", f"{folder}-spectrum.png") if shown else None
        if pic:
            table += f"\n\n![{label}: spectrum]({pic})"
        pic = _png(res / folder / "field.png", f"{folder}-field.png") if folder in fields else None
        if pic:
            table += f"\n\n![{label}: field at the peak]({pic})"
    return numbers, table


def cmt_line(res: Path) -> str | None:
    """The coupled-mode check of the closed guides (``fig16c_cmt.py``), as one line."""
    path = res / "fig16c_cmt" / "cmt.json"
    if not path.exists():
        return None
    c = json.loads(path.read_text())
    cells = "; ".join(f"ends = {r['ends']}: {r['Q']:,.0f} against {r['Q_cmt']:,.0f}"
                      + ("" if r["fitted"] else " (not fitted)") for r in c["rows"])
    return (f"Coupled-mode theory, Q_k = Q_open / (1 + cos(theta_0 + 2 k_B a k)) with Q_open "
            f"= {c['Q_open']:,.0f} (open guides, D = 2a), k_B a = {c['kB_a']:.4f} from the "
            f"guide's supercell dispersion and one fitted phase theta_0 = "
            f"{math.degrees(c['theta0']):.1f} deg: measured Q (eigen) against predicted, "
            f"{cells}.")


def hetero(res: Path) -> tuple[dict, str] | None:
    """Fig. 15: the hetero-structure of the Fig. 3b and Fig. 14a filters, lit from L and R.

    Each row is one dip of one incidence's spectrum: the cavity it belongs to (the one
    whose target is nearer), W0, drop, Q from the FWHM and from the nearest cavity mode's
    complex eigenfrequency (when it lies within the line).
    """
    cases = [("from the left (circular-hole section first)", "fig15_left"),
             ("from the right (locally resonant section first)", "fig15_right")]
    owners = {PAPER["fig03b"]["W"]: "Fig. 3b (circular holes)",
              PAPER["fig14a"]["W"]: "Fig. 14a (locally resonant)"}
    rows, numbers = [], {}
    for label, folder in cases:
        path = res / folder / "spectrum.json"
        if not path.exists():
            rows.append(f"| {label} | | not run | | | |")
            continue
        spec = json.loads(path.read_text())
        dips = []
        for r in sorted((r for r in spec.get("resonances", []) if r["kind"] == "dip"),
                        key=lambda r: r["W0"]):
            q = _mode_q(spec, r)
            owner = owners[min(owners, key=lambda w: abs(w - r["W0"]))]
            dips.append({"cavity": owner, "W0": r["W0"], "efficiency": r["efficiency"],
                         "Q": r["Q"], "Q_eigen": q})
            rows.append(f"| {label} | {owner} | {r['W0']:.7f} | {100 * r['efficiency']:.2f}% "
                        f"| {r['Q']:,.0f} | {_fmt(q, ',.0f')} |")
        if not dips:
            rows.append(f"| {label} | | no dip | | | |")
        numbers[folder] = {"dips": dips, "dofs": spec.get("dofs"), "T_min": min(spec["T"]),
                           "modes": [{"W0": m["W0"], "Q": m["Q"]}
                                     for m in spec.get("modes", []) if m.get("Q")]}
    if not numbers:
        return None
    table = ("| incidence | cavity | dip W0 | drop | Q (FWHM) | Q (eigen) |\n"
             "|---|---|---|---|---|---|\n" + "\n".join(rows))
    for label, folder in cases:
        for src, name, alt in ((res / folder / "spectrum.png", f"{folder}-spectrum.png",
                                "spectrum"),
                               (res / folder / "field.png", f"{folder}-field.png", "field")):
            pic = _png(src, name)
            if pic:
                table += f"\n\n![{label}: {alt}]({pic})"
    return numbers, table


def _run_around(W, mask, i: int) -> list[float] | None:
    """[first, last] W of the unbroken run of True samples in ``mask`` that holds sample i."""
    if not mask[i]:
        return None
    lo, hi = i, i
    while lo > 0 and mask[lo - 1]:
        lo -= 1
    while hi < len(W) - 1 and mask[hi + 1]:
        hi += 1
    return [float(W[lo]), float(W[hi])]


def _pct(lo_hi) -> str:
    """A [low, high] fraction as "a-b%" (two significant digits)."""
    return "-".join(f"{100 * x:.2g}" for x in lo_hi) + "%"


def splitter(res: Path) -> tuple[dict, str] | None:
    """Fig. 17: the T-splitter with the Fig. 3b cavity at the junction and without one.

    Per branch and in total (up + down, each over the straight input arm's incident power),
    and 1 - R (the net input): their range over the paper's band 0.6304111-0.6365598.
    """
    band = (0.6304111, 0.6365598)
    cases = [("with the Fig. 3b cavity", "fig17_cavity"), ("without a cavity", "fig17_empty"),
             ("with the filled cell", "fig17_filled")]
    data, rows, numbers = {}, [], {}
    for label, folder in cases:
        path = res / folder / "spectrum.json"
        if not path.exists():
            continue
        pts = sorted(json.loads(path.read_text())["points"], key=lambda p: p["W"])
        W = np.array([p["W"] for p in pts])
        up = np.array([p["P_up"] / p["P_in_ref"] for p in pts])
        down = np.array([p["P_down"] / p["P_in_ref"] for p in pts])
        net = np.array([p["P_in"] / p["P_in_ref"] for p in pts])
        data[label] = (W, up, down, net)
        inb = (W >= band[0]) & (W <= band[1])
        tot = up + down
        numbers[label] = {"band_total": [float(tot[inb].min()), float(tot[inb].max())],
                          "band_up": [float(up[inb].min()), float(up[inb].max())],
                          "band_net_input": [float(net[inb].min()), float(net[inb].max())],
                          "max_total": float(tot.max()), "W_max_total": float(W[tot.argmax()]),
                          "band_80": _run_around(W, net >= 0.8, int(net.argmax())),
                          "max_net_input": float(net.max()),
                          "W_max_net_input": float(W[net.argmax()]),
                          "up_down_asymmetry": float(np.max(np.abs(up - down)))}
        n = numbers[label]
        rows.append(f"| {label} | {_pct(n['band_net_input'])} | "
                    f"{_pct([x / 2 for x in n['band_net_input']])} | {_pct(n['band_up'])} | "
                    f"{_pct(n['band_total'])} | {100 * n['max_net_input']:.3g}% at "
                    f"{n['W_max_net_input']:.4f} | "
                    + (f"{n['band_80'][0]:.4f}-{n['band_80'][1]:.4f}" if n["band_80"] else "none")
                    + " |")
    if not data:
        return None
    table = ("Over the paper's band, W = 0.6304-0.6366 (range of the samples in it):\n\n"
             "| case | into the branches, 1 - R | per branch "
             "(half: up = down) | strip line, up | strip lines, up + down | largest 1 - R in "
             "the window | 1 - R >= 80% (samples around its largest) |\n"
             "|---|---|---|---|---|---|---|\n"
             "| paper, with the cavity | about 80% | about 40% | | | | 0.6304-0.6366 |\n"
             + "\n".join(rows))
    from pncdolfinx.viz import _pyplot

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4))
    ax.axvspan(*band, color="0.9", label="the paper's 80% band")
    for (label, (W, up, _down, net)), color in zip(
            data.items(), ("#d62728", "k", "#1f77b4"), strict=False):
        ax.plot(W, net, "-", color=color, lw=1.6, label=f"into the branches (1 - R), {label}")
        ax.plot(W, up, ":", color=color, lw=1, label=f"strip line, up, {label}")
    ax.set_xlabel("W")
    ax.set_ylabel("power / incident power")
    ax.set_ylim(0, None)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2)
    ax.set_title("Fig. 17: T-splitter (SH)", fontsize=9)
    FIGS.mkdir(parents=True, exist_ok=True)
    fig.savefig(FIGS / "fig17-spectrum.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    table += "\n\n![T-splitter spectra](figures/paper/fig17-spectrum.png)"
    for label, folder in cases:
        pic = _png(res / folder / "field.png", f"{folder}-field.png")
        if pic:
            table += f"\n\n![{label}: field]({pic})"
    return numbers, table


def model_sizes(res: Path) -> tuple[dict, str] | None:
    """Fig. 4: the Fig. 3b cavity's mode on three model sizes, P2 and P3 (fig04_modes.py)."""
    path = res / "fig04" / "modes.json"
    if not path.exists():
        return None
    modes = json.loads(path.read_text())
    sizes = list(dict.fromkeys(m["model"] for m in modes.values()))
    paper = {"19a x 12.7a": "same topology, smaller Q", "21a x 14.7a": "Q 107,528 (Fig. 3b)",
             "23a x 16.7a": "same topology, larger Q"}
    rows = []
    for size in sizes:
        cells = []
        for deg in (2, 3):
            m = modes.get(f"{size}, P{deg}")
            cells.append(f"{m['W0']:.7f} | {m['Q']:,.0f}" if m else "not run | ")
        rows.append(f"| {size} | {paper.get(size, '')} | " + " | ".join(cells) + " |")
    table = ("| model | paper | W0 (P2) | Q (P2) | W0 (P3) | Q (P3) |\n"
             "|---|---|---|---|---|---|\n" + "\n".join(rows))
    return modes, table


def pixels_differing(numbers: dict, reference: str) -> str | None:
    """Fig. 4 re-optimized: how far each case's design lies from ``reference``'s.

    ``numbers``: a study's cases; ``reference``: the label of the case the others are
    compared with. The designs are the committed 0/1 files (60 x 60, a 30 x 30 design as
    2 x 2 blocks); a design that is the reference's turned or mirrored is the same cavity
    (the cell is square-symmetric, but a design need not be placed the same way).
    """
    def design(entry):
        path = ROOT / "docs" / entry["design"]
        return np.loadtxt(path, dtype=int, ndmin=2) if path.exists() else None

    ref = design(numbers[reference]) if reference in numbers else None
    if ref is None:
        return None
    parts = []
    for label, entry in numbers.items():
        d = design(entry)
        if label == reference or d is None or d.shape != ref.shape:
            continue
        turns = [np.rot90(m, k) for m in (d, d[::-1]) for k in range(4)]
        n = min(int((t != ref).sum()) for t in turns)
        parts.append(f"{label}: {n} of {ref.size} pixels ({100 * n / ref.size:.1f}%)")
    if not parts:
        return None
    return (f"Pixels in which each design differs from the {reference} one (solid "
            f"{100 * ref.mean():.1f}% of the cell there): " + "; ".join(parts) + ".")


def _headline_case(collected: dict, numbers: dict, fig: str, label: str) -> dict:
    """A headline filter's run (Fig. 3b, 9b) as a study's case: ``{label: entry}``.

    Its GA numbers, its optimizer's model and its refined models (``refined``), from this
    checkout's run when collected, else from numbers.json; ``{}`` when neither has it.
    """
    b = (collected.get(fig) and collected[fig][0]) or numbers.get(fig, {})
    if "fitness" not in b:
        return {}
    entry = {k: b[k] for k in ("generations", "fitness", "evaluations")}
    entry["optimizer"] = b["models"]["optimizer"]
    entry["refined"] = {m: s for m, s in b["models"].items() if m != "optimizer"}
    return {label: entry}


def _replace(doc: str, fig: str, table: str) -> str:
    # the block's body never runs into another block (an empty one must not swallow the next)
    pat = re.compile(rf"(<!-- collect:{re.escape(fig)} -->)\n(?:(?!<!-- collect:).)*?"
                     r"(<!-- /collect -->)", re.S)
    if not pat.search(doc):
        raise SystemExit(f"{DOC}: no <!-- collect:{fig} --> block")
    return pat.sub(lambda m: m.group(1) + "\n" + table + "\n" + m.group(2), doc)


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
        collected[fig] = optimized(res, fig, numbers.get(fig))
    collected["fig06"] = intensity(res)
    collected["fig04"] = model_sizes(res)
    collected["fig08"] = same_cavity(res, "fig08", [
        ("H = a", "fig08_h1", "resonance 0.626815"),
        ("H = 2a (Fig. 3b)", "fig03b", "0.6263142 (target)"),
        ("H = 3a", "fig08_h3", "resonance 0.6262974, Q 4,344,376")], before=numbers.get("fig08"))
    collected["fig07"] = study(res, [
        ("H = 0", "fig07_h0", "", "fig07_h0.toml"),
        ("H = a", "fig07_h1", "a broad drop", "fig07_h1.toml"),
        ("H = 2a", "fig07_h2", "the best Q", "fig07_h2.toml"),
        ("H = 3a", "fig07_h3", "no filter", "fig07_h3.toml")], before=numbers.get("fig07"))
    collected["fig05"] = study(res, [
        ("Sigma_out = 2a", "fig05_sigma_2a", "fails to filter", "fig05_opt_sigma_2a.toml"),
        ("Sigma_out = 3a (Fig. 7, H = 2a)", "fig07_h2", "the Fig. 3b cavity",
         "fig07_h2.toml"),
        ("Sigma_out = 4a", "fig05_sigma_4a", "the Fig. 3b cavity", "fig05_opt_sigma_4a.toml")],
        before=numbers.get("fig05"))
    sizes = numbers.get("fig04_opt") or {}  # Fig. 3b's run is the 21a x 14.7a case
    mid = "21a x 14.7a (Fig. 3b)"
    sizes.update(_headline_case(collected, numbers, "fig03b", mid))
    small, large = "19a x 12.7a", "23a x 16.7a"  # (a seed's run: its size's config, --seed S)
    collected["fig04_opt"] = study(res, [
        (small, "fig04_opt_19x12.7", "same topology, smaller Q", "fig04_opt_19x12.7.toml"),
        (f"{small}, seed 1", "fig04_opt_19x12.7_s1", "", "fig04_opt_19x12.7.toml"),
        (mid, "fig03b", "Q 107,528", "fig03b_sh_drop.toml"),
        ("21a x 14.7a, seed 1", "fig04_opt_21x14.7_s1", "", "fig03b_sh_drop.toml"),
        (large, "fig04_opt_23x16.7", "same topology, larger Q", "fig04_opt_23x16.7.toml"),
        (f"{large}, seed 1", "fig04_opt_23x16.7_s1", "", "fig04_opt_23x16.7.toml")],
        before=sizes, summary=lambda cases: " ".join(filter(None, (
            pixels_differing(cases, mid), rankings(cases, small, large)))) or None)
    minus, plus = "W = 0.5190573 (-1%)", "W = 0.5295448 (+1%)"  # (a seed's label: + seed)
    targets = {**(numbers.get("fig10") or {}),  # Fig. 9b's run is the centre's case
               **_headline_case(collected, numbers, "fig09b", "W = 0.5243017 (Fig. 9b)")}
    collected["fig10"] = study(res, [  # (a seed's run: its target's config and --seed S)
        (minus, "fig10_minus", "a cavity other than 9b's", "fig10_minus.toml"),
        (f"{minus}, seed 1", "fig10_minus_s1", "", "fig10_minus_s1.toml"),
        (f"{minus}, seed 2", "fig10_minus_s2", "", "fig10_minus.toml"),
        (f"{minus}, seed 3", "fig10_minus_s3", "", "fig10_minus.toml"),
        ("W = 0.5243017 (Fig. 9b)", "fig09b", "Q 123,381", "fig09b_p_drop.toml"),
        (plus, "fig10_plus", "a cavity other than 9b's, larger Q", "fig10_plus.toml"),
        (f"{plus}, seed 1", "fig10_plus_s1", "", "fig10_plus_s1.toml"),
        (f"{plus}, seed 2", "fig10_plus_s2", "", "fig10_plus.toml"),
        (f"{plus}, seed 3", "fig10_plus_s3", "", "fig10_plus.toml")],
        before=targets, summary=lambda cases: rankings(cases, minus, plus))
    collected["fig12"] = intensity(res, "fig12", "fig11", (
        ("paper (intensity)", "", "6,949,943"), ("paper (T dip, Fig. 11)", "", "1,562,581")))
    collected["fig13"] = same_cavity(res, "fig13", [
        ("H = 0", "fig13_h0", ""), ("H = a", "fig13_h1", "two low-Q resonances"),
        ("H = 2a (Fig. 11)", "fig11", "0.5976896 (target)"), ("H = 3a", "fig13_h3", "")],
        source="fig11", before=numbers.get("fig13"))
    collected["fig15"] = hetero(res)
    collected["fig16"] = raising(res, [
        ("one cavity, D = a", "fig16a_d1", "no filter"),
        ("one cavity, D = 2a", "fig16a_d2", ""),
        ("one cavity, D = 3a", "fig16a_d3", "peak 0.6262981, Q 60,655, raising 93.9%"),
        ("one cavity, D = 4a", "fig16a_d4", "peak 0.6262959"),
        ("two cavities, D = 2a, W = 4a", "fig16b", "peak 0.6263067, Q 5,301, raising 81.6%")],
        before=numbers.get("fig16"))
    collected["fig16c"] = raising(res, [  # the guides end `ends` cells past the cavity
        ("one cavity, D = a, ends = 0", "fig16c_d1_ends0", "no filter"),
        *[(f"one cavity, D = 2a, ends = {k}", f"fig16c_d2_ends{k}", "") for k in range(4)],
        ("one cavity, D = 2a, ends = 1, P3", "fig16c_d2_ends1_p3", ""),
        ("one cavity, D = 2a, open guides, P3", "fig16a_d2_p3", ""),
        ("one cavity, D = 3a, ends = 0", "fig16c_d3_ends0",
         "peak 0.6262981, Q 60,655, raising 93.9%"),
        ("one cavity, D = 4a, ends = 0", "fig16c_d4_ends0", "peak 0.6262959"),
        ("two cavities, D = 2a, W = 4a, ends = 0", "fig16d_two_ends0",
         "peak 0.6263067, Q 5,301, raising 81.6%")],
        before=numbers.get("fig16c"), summary=lambda _: cmt_line(res),
        pictures=("fig16c_d2_ends0", "fig16c_d2_ends2", "fig16d_two_ends0"),
        fields=("fig16c_d2_ends0", "fig16d_two_ends0"))
    collected["fig17"] = splitter(res)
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
