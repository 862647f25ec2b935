"""The reproduction report: figures (PNG), a table beside the paper's numbers, ``index.html``."""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np

from .io import _atomic_write

DESIGN_LABELS = {
    "paper_case1": "Case 1, paper objective",
    "paper_case2": "Case 2, paper objective",
    "robust_case1": "Case 1, robust objective",
    "robust_case2": "Case 2, robust objective",
}


def _fmt(x, digits=3):
    if x is None:
        return "-"
    if isinstance(x, (int, float, np.floating)):
        return f"{x:.{digits}g}"
    return html.escape(str(x))


def _ramp_thresholds(results: dict, design: str) -> dict:
    out = {}
    for r in results["ramps"]["runs"]:
        if r["design"] != design:
            continue
        key = f"{r['kind']} {'+' if r['rate'] > 0 else '-'}"
        val = r["value_at_fall"]
        if val is not None and r["kind"] == "slope":
            val = np.degrees(val)
        out[key] = (val, r["fall_reason"], r["steps"])
    return out


def table_rows(results: dict) -> list[dict]:
    """One row per design: eigenvalue moduli, lambda_s, s*, peak torque, ramp thresholds."""
    rows = []
    for name, d in results["designs"].items():
        walks = [w for w in results["convergence"]["walks"] if w["design"] == name and w["scale"] == 1.0]
        b = d["best"]
        rows.append({
            "design": DESIGN_LABELS.get(name, name), "key": name, "lambda_s": b["lambda_s"],
            "eigenvalues": b.get("monodromy_moduli", [1.0] + sorted(b["step_moduli"], reverse=True))[:8], "s_star": b.get("s_star"), "gain": b.get("gain"), "cond": b.get("cond"),
            "fig2_walk": (("fell: " + walks[0]["fall_reason"]) if walks and walks[0]["fell"] else
                          (f"walked {walks[0]['steps']} steps" if walks else "-")),
            "peak_torque": walks[0]["peak_torque"] if walks else None,
            "ramps": _ramp_thresholds(results, name),
        })
    return rows


def _figures(outdir: Path, results: dict, gait, log) -> dict:
    from .plotting import figure_basin_maps, figure_ramps, figure_walk_angles, figure_walk_steps, plot_gait, save_figures
    from .simulation import load_result

    figs = {}
    paths = {"gait": [p.name for p in plot_gait(gait, outdir / "figures")]}
    walks = {w["design"]: w for w in results["convergence"]["walks"] if w["scale"] == 1.0}
    for objective in ("paper", "robust"):
        res, lambdas = {}, {}
        for case in (1, 2):
            key = f"{objective}_case{case}"
            if key in walks and Path(walks[key]["npz"]).exists():
                res[f"Case {case}"] = load_result(walks[key]["npz"])
                lambdas[f"Case {case}"] = walks[key]["lambda_s"]
        if res:
            figs[f"fig2_convergence_{objective}"] = figure_walk_steps(
                res, gait, f"Fig. 2 analogue ({objective} objective): walk from the Fig. 2 errors", lambdas)
            for label, r in res.items():
                if r.t.size:
                    figs[f"fig2_angles_{objective}_case{label[-1]}"] = figure_walk_angles(
                        r, gait, f"{label}, {objective} objective: joint angles vs desired gait")
                    figs[f"fig3_last_two_steps_{objective}_case{label[-1]}"] = figure_walk_angles(
                        r.select(r.step >= max(r.step.max() - 1, 0)), gait,
                        f"Fig. 3 analogue: last two steps, {label}, {objective} objective")
    bas = results["basins"]
    maps = {DESIGN_LABELS.get(k, k): np.array(v) for k, v in bas["maps"].items() if not k.endswith("_reasons")}
    if maps:
        figs["basin_maps"] = figure_basin_maps(np.array(bas["a"]), np.array(bas["b"]), maps)
    curves = {}
    for r in results["ramps"]["runs"]:
        curves.setdefault((r["kind"], int(np.sign(r["rate"]))), []).append(
            (DESIGN_LABELS.get(r["design"], r["design"]), r["speeds"], r["fell"]))
    figs["fig4_ramps"] = figure_ramps(curves, {"force": "0.5 N", "slope": "1 deg"})
    paths["report"] = [p.name for p in save_figures(figs, outdir / "figures")]
    return paths


def _animations(outdir: Path, results: dict, gait, log) -> list[str]:
    out = []
    try:
        from . import viz
        from .simulation import load_result
    except ImportError as exc:  # the viewer is optional
        log(f"  (no animations: {exc})")
        return out
    for w in results["convergence"]["walks"]:
        if w["scale"] != 1.0 or not w["design"].startswith("robust") or not Path(w["npz"]).exists():
            continue
        path = outdir / f"animation_{w['design']}.html"
        try:
            viz.export_html(load_result(w["npz"]), path, robot=gait.robot, gait=gait, ghost=True)
            out.append(path.name)
        except Exception as exc:
            log(f"  (animation of {w['design']} failed: {exc})")
    return out


def write_report(outdir, results: dict, context, log=print) -> Path:
    """Write figures, the comparison table and ``index.html`` into ``outdir`` (``context``: the
    run's robot and gait)."""
    outdir = Path(outdir)
    figs = _figures(outdir, results, context.gait, log)
    anims = _animations(outdir, results, context.gait, log)
    rows = table_rows(results)
    g = results["gait"]["report"]
    paper = results["paper"]
    ramp_keys = ["force +", "force -", "slope +", "slope -"]
    trs = []
    for r in rows:
        case = "case1" if r["key"].endswith("1") else "case2"
        ramp = "".join(
            f"<td>{_fmt(r['ramps'].get(k, (None,))[0])}"
            f"<br><small>{_fmt(r['ramps'].get(k, (None, ''))[1] or ('no fall in ' + str(r['ramps'].get(k, (0, 0, 0))[2]) + ' steps'))}</small></td>"
            for k in ramp_keys)
        trs.append(
            f"<tr><td>{r['design']}</td><td>{', '.join(_fmt(e, 3) for e in r['eigenvalues'])}</td>"
            f"<td>{', '.join(_fmt(e) for e in paper[case]['eigenvalues'])}</td>"
            f"<td><b>{_fmt(r['lambda_s'], 4)}</b></td><td>{_fmt(paper[case]['lambda_s'])}</td>"
            f"<td>{_fmt(r['s_star'])}</td><td>{_fmt(r['gain'])}</td><td>{_fmt(r['cond'])}</td>"
            f"<td>{_fmt(r['fig2_walk'])}</td><td>{_fmt(r['peak_torque'])}</td>{ramp}</tr>")
    imgs = "\n".join(f'<figure><img src="figures/{n}" style="max-width:100%"><figcaption>{n}</figcaption></figure>'
                     for n in figs["report"] + figs["gait"])
    anim_links = "".join(f'<li><a href="{n}">{n}</a> (self-contained meshcat animation)</li>' for n in anims) or "<li>none</li>"
    page = f"""<!doctype html><html><head><meta charset="utf-8"><title>biped_oc: Section IV reproduction</title>
<style>body{{font-family:sans-serif;max-width:1400px;margin:auto}} table{{border-collapse:collapse;font-size:13px}}
td,th{{border:1px solid #bbb;padding:4px}} figure{{display:inline-block;margin:8px}}</style></head><body>
<h1>Reproduction of Section IV (Gu, Yao, Lee)</h1>
<p>Gait: {_fmt(g['speed'])} m/s, step {_fmt(g['step_length'])} m, T = {_fmt(g['T'], 4)} s, peak torque
{_fmt(g['peak_torque'])} N m, periodicity residual {_fmt(g['periodicity_residual'])}.
Walks use the paper's idealization (no friction or unilateral-contact limits during single support).</p>
<h2>Designs beside the paper</h2>
<table><tr><th>design</th><th>|eigenvalues| of the monodromy matrix (ours)</th><th>paper</th><th>lambda_s</th>
<th>paper lambda_s</th><th>s*</th><th>transient gain</th><th>decoupling cond</th><th>Fig. 2 walk</th>
<th>peak |u| [N m]</th><th>falls at force + [N]</th><th>force - [N]</th><th>slope + [deg]</th><th>slope - [deg]</th></tr>
{''.join(trs)}</table>
<p>s*: the largest multiple of the Fig. 2 initial errors from which the robot walks {results['plan']['walk_steps']} steps
and converges (bisection). Transient gain: largest singular value of the step-map Jacobian (velocities scaled by T).</p>
<h2>Animations</h2><ul>{anim_links}</ul>
<h2>Figures</h2>{imgs}
<p><small>versions: {html.escape(str(results['versions']))}</small></p></body></html>"""
    path = _atomic_write(outdir / "index.html", lambda fh: fh.write(page.encode()))
    md = ["| design | lambda_s | paper | s* | Fig. 2 walk | falls (force+ N / slope+ deg / slope- deg) |", "|---|---|---|---|---|---|"]
    for r in rows:
        case = "case1" if r["key"].endswith("1") else "case2"
        md.append(f"| {r['design']} | {_fmt(r['lambda_s'], 4)} | {paper[case]['lambda_s']} | {_fmt(r['s_star'])} | "
                  f"{r['fig2_walk']} | {_fmt(r['ramps'].get('force +', (None,))[0])} / "
                  f"{_fmt(r['ramps'].get('slope +', (None,))[0])} / {_fmt(r['ramps'].get('slope -', (None,))[0])} |")
    _atomic_write(outdir / "table.md", lambda fh: fh.write(("\n".join(md) + "\n").encode()))
    log(f"report: {path}")
    return path
