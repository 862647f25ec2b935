"""The reproduction report: figures (PNG), tables beside the paper's numbers, ``index.html``.

Every table says the world of each number: *ideal* (the paper's: stance foot glued,
unlimited torque) or *physical* (unilateral contact with friction, torque bound).
"""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np

from .io import _atomic_write
from .studies import CONVERGED, CONVERGED_FRACTION

FAMILY_LABELS = {
    "paper": "paper objective (IO law)",
    "robust": "robust objective (IO law)",
    "physical": "physical objective (QP, time phase)",
    "physical_state": "physical objective (QP, state phase)",
    "paper_qp": "paper design made physical by the QP (K_p = 40000)",
    "paper_state": "paper design, state phase",
    "robust_state": "robust design, state phase",
    "physical_lean": "physical design with the speed regulator (torso lean)",
    "robot": "robot objective (QP, time phase; drawn robots in a sampled loop)",
    "robot_io": "robot design under the paper's IO law",
    "clf": "CLF-QP on the robot outputs (robot objective)",
}
RAMP_KEYS = ("force +", "force -", "slope +", "slope -")


def _fmt(x, digits=3):
    if x is None:
        return "-"
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    if isinstance(x, (int, float, np.floating)):
        return f"{x:.{digits}g}"
    return html.escape(str(x))


def label(name: str, case: int) -> str:
    return f"Case {case}, {FAMILY_LABELS.get(name, name)}"


# --------------------------------------------------------------------------- rows
def ramp_thresholds(results: dict, design: str, case: int, world: str | None = None, library: bool = False) -> dict:
    """``{"force +": (value at the fall or None, reason, steps walked), ...}`` (slopes in degrees)
    of a design's ramps (with the gait library: ``library``, in ``world``)."""
    out = {}
    for r in results["ramps"]["runs"]:
        if (r["design"] != design or r["case"] != case or bool(r.get("library")) != library
                or (world is not None and r["world"] != world)):
            continue
        key = f"{r['kind']} {'+' if r['rate'] > 0 else '-'}"
        val = r["value_at_fall"]
        if val is not None and r["kind"] == "slope":
            val = float(np.degrees(val))
        out[key] = (val, r["fall_reason"], r["steps"])
    return out


def _walk(results: dict, design: str, case: int) -> dict | None:
    return next((w for w in results["convergence"]["walks"] if w["design"] == design and w["case"] == case), None)


def _s_star(results: dict, design: str, case: int, world: str):
    b = results["basins"]["s_star"].get(f"{design}_case{case}_{world}")
    return None if b is None else b["s_star"]


def design_rows(results: dict, designs) -> list[dict]:
    """One row per (design, case): lambda_s, gains, s* in each world it was measured in, the Fig. 2 walk, ramps."""
    from .design import DesignFile

    files = DesignFile.load(Path(results["gait"]["path"]).parent / "designs.json")
    rows = []
    for name in (n for n in designs if n in files.sets):  # a derived design may not have been made
        for case in (1, 2):
            d = files.get(name, case)
            w = _walk(results, name, case) or {}
            rec = results["designs"].get(f"{name}_case{case}", {}).get("best", {})
            rows.append({
                "key": name, "case": case, "label": label(name, case), "world": w.get("world"),
                "controller": d.controller, "phase": d.phase, "Kp": float(d.Kp[0]), "correction": d.correction,
                "regulator": d.regulator,
                "lambda_s": w.get("lambda_s", rec.get("lambda_s")),
                "eigenvalues": rec.get("monodromy_moduli", [])[:8],
                "s_ideal": _s_star(results, name, case, "ideal"), "s_physical": _s_star(results, name, case, "physical"),
                "fig2": ("fell: " + w["fall_reason"]) if w.get("fell") else (f"walked {w['steps']} steps" if w else "-"),
                "peak_torque": w.get("peak_torque"), "min_normal_force": w.get("min_normal_force"),
                "max_friction_ratio": w.get("max_friction_ratio"), "ramps": ramp_thresholds(results, name, case),
            })
    return rows


def library_rows(results: dict) -> list[dict]:
    """One row per (design, case, world) ramped with the gait library (:mod:`biped_oc.library`)."""
    seen = []
    for r in results["ramps"]["runs"]:
        k = (r["design"], r["case"], r["world"])
        if r.get("library") and k not in seen:
            seen.append(k)
    return [{"key": d, "case": c, "world": w, "label": f"{label(d, c)} + gait library (estimated force and slope)",
             "ramps": ramp_thresholds(results, d, c, w, library=True)} for d, c, w in seen]


def loop_rows(results: dict) -> list[dict]:
    """One row per (design, case) of the ``loops`` stage: per loop variant s* (on the model) and
    the share of the drawn robots that walked and settled, with their speeds."""
    loops = results.get("loops")
    if not loops:
        return []
    rows = {}
    for table in ("s_star", "ensembles"):
        for key, v in loops[table].items():
            who, variant = key.split("|")
            name, case = who.rsplit("_case", 1)
            row = rows.setdefault((name, int(case)), {"key": name, "case": int(case), "label": label(name, int(case)),
                                                     "s_star": {}, "share": {}})
            if table == "s_star":
                row["s_star"][variant] = v["s_star"]
            else:
                row["share"][variant] = v
    return list(rows.values())


CONTROLLER_NAMES = {"robot_io": "IO law", "robot": "QP", "clf": "CLF-QP"}
"""The three controllers compared on the robot family's outputs (:data:`biped_oc.reproduce.COMPARED`)."""
CONTROLLER_HEAD = ["case", "controller", "lambda_s", "s* ideal", "s* physical", "Fig. 2 peak |u| [N m]",
                   "drawn robots", "force + / - [N]", "slope + / - [deg]", "with the library: force + / - [N]",
                   "slope + / - [deg]", "QP solve [us]"]


def controller_caption(results: dict) -> str:
    """What table F's cells are: world, loop and plant of its walks, and what its QP column times."""
    from .bench import OWN_QP_RANGE

    worlds = results["worlds"]
    return (f"The robot family's outputs and gait under three controllers (the IO law has no limits of its own: the "
            f"motors saturate it); walks, ramps and drawn robots in the {worlds['physical']['label']} (s* ideal: "
            f"{worlds['ideal']['label']}); continuous loop, the exact model, but for the drawn robots (the loops "
            f"stage's first loop). QP solve: DAQP's median at the states where it is not the IO law (the QP its law "
            f"poses there) of the design's own walk from the least of {OWN_QP_RANGE} times the Fig. 2 errors that "
            f"has them; '-' where none has.")


def controller_rows(results: dict) -> list[list[str]]:
    """The controllers side by side (:data:`CONTROLLER_NAMES`), one row per case and controller:
    ``lambda_s``, s* in each world measured, the Fig. 2 walk's peak torque (physical world), the first loop
    variant's drawn robots that walked and settled, every ramp without and with the gait library
    (physical world) and the median DAQP solve of one QP (the ``clf`` stage's timing); cells as
    text (:data:`CONTROLLER_HEAD`)."""
    rows = {(r["key"], r["case"]): r for r in design_rows(results, tuple(CONTROLLER_NAMES))}
    lib = {(r["key"], r["case"]): r for r in library_rows(results)}
    loops = results.get("loops") or {}
    first = next(iter(loops.get("variants", {})), None)
    solve = (results.get("clf_family") or {}).get("solve", {})

    def pair(r, a, b):
        return " / ".join(_ramp_text(r, k) for k in (a, b)) if r else "-"

    out = []
    for case in (1, 2):
        for name, what in CONTROLLER_NAMES.items():
            r = rows.get((name, case))
            if r is None:
                continue
            e = loops.get("ensembles", {}).get(f"{name}_case{case}|{first}")
            t = solve.get(f"case{case}", {}).get(name)
            out.append([str(case), what, _fmt(r["lambda_s"], 4), _fmt(r["s_ideal"]), _fmt(r["s_physical"]),
                        _fmt(r["peak_torque"]), "-" if e is None else f"{e['walked']}/{e['n']} ({first})",
                        pair(r, "force +", "force -"), pair(r, "slope +", "slope -"),
                        pair(lib.get((name, case)), "force +", "force -"), pair(lib.get((name, case)), "slope +", "slope -"),
                        "-" if t is None else f"{t['solve_us']:.1f}"])
    return out


def _share_text(e: dict | None) -> str:
    if e is None:
        return "-"
    sp = e.get("speed")
    speed = f"<br><small>{sp['min']:.2f}-{sp['max']:.2f} m/s</small>" if sp else ""
    why = ", ".join(f"{k} ({n})" for k, n in list(e["reasons"].items())[:2])
    return f"{e['walked']}/{e['n']}{speed}" + (f"<br><small>{html.escape(why)}</small>" if why else "")


def _ramp_text(r: dict, key: str) -> str:
    """Where a ramp fell, ``no fall (n steps)``, or ``-`` when the design was not ramped."""
    if key not in r["ramps"]:
        return "-"
    val, _, steps = r["ramps"][key]
    return _fmt(val) if val is not None else f"no fall ({steps} steps)"


def _ramp_cells(r: dict) -> str:
    cells = []
    for k in RAMP_KEYS:
        reason = r["ramps"].get(k, (None, "", 0))[1]
        cells.append(f"<td>{_ramp_text(r, k)}<br><small>{_fmt(reason) if reason else ''}</small></td>")
    return "".join(cells)


# --------------------------------------------------------------------------- figures
FIG4_MAIN = {"ideal": ("paper",), "physical": ("robot",)}
"""The designs of the report's Fig. 4 by world: the paper's and the default (every ramped design
is in ``fig4_ramps_all_designs``)."""
FIGURE_WALKS = {"ideal": ("paper", "robust"), "physical": ("physical", "paper_qp")}
"""The designs whose Fig. 2 walks are plotted, by the world they walk in."""


def _walk_figures(outdir: Path, results: dict, gait, world: str, name: str) -> list[str]:
    """The Fig. 2 / Fig. 3 figures (and the contact figures, physical world) of one design's
    walks, saved; their file names (a worker of the report)."""
    from .plotting import figure_contact, figure_walk_angles, figure_walk_steps, save_figures
    from .simulation import load_result

    figs, res, lambdas = {}, {}, {}
    for case in (1, 2):
        w = _walk(results, name, case)
        if w and Path(w["npz"]).exists():
            res[f"Case {case}"] = load_result(w["npz"])
            lambdas[f"Case {case}"] = w["lambda_s"]
    if not res:
        return []
    figs[f"fig2_convergence_{name}"] = figure_walk_steps(
        res, gait, f"Fig. 2 analogue ({FAMILY_LABELS[name]}, {world} world): walk from the Fig. 2 errors", lambdas)
    for lab, r in res.items():
        if not r.t.size:
            continue
        c = lab[-1]
        figs[f"fig2_angles_{name}_case{c}"] = figure_walk_angles(
            r, gait, f"{lab}, {FAMILY_LABELS[name]} ({world} world): joint angles vs desired gait")
        figs[f"fig3_last_two_steps_{name}_case{c}"] = figure_walk_angles(
            r.select(r.step >= max(r.step.max() - 1, 0)), gait,
            f"Fig. 3 analogue: last two steps, {lab}, {FAMILY_LABELS[name]} ({world} world)")
        if world == "physical":
            wd = results["worlds"]["physical"]
            figs[f"contact_{name}_case{c}"] = figure_contact(
                r, f"{lab}, {FAMILY_LABELS[name]}: torques and ground reaction of the Fig. 2 walk ({wd['label']})",
                wd["torque_limit"], wd["mu"])
    return [p.name for p in save_figures(figs, outdir / "figures")]


def _controller_figure(outdir: Path, results: dict, gait) -> list[str]:
    """``fig2_controllers``: the Fig. 2 walks of the controllers of :data:`CONTROLLER_NAMES`
    (physical world), both cases (:func:`~biped_oc.plotting.figure_controllers`; a worker of the report)."""
    from .plotting import figure_controllers, save_figures
    from .simulation import load_result

    walks = {}
    for case in (1, 2):
        for name, what in CONTROLLER_NAMES.items():
            w = _walk(results, name, case)
            if w and Path(w["npz"]).exists():
                walks.setdefault(f"Case {case}", {})[what] = load_result(w["npz"])
    if not walks:
        return []
    wd = results["worlds"]["physical"]
    fig = figure_controllers(walks, gait, "The Fig. 2 walk under three controllers on the robot outputs\n"
                             f"{wd['label']}; continuous loop, the exact model", wd["torque_limit"])
    return [p.name for p in save_figures({"fig2_controllers": fig}, outdir / "figures")]


def submit_walk_figures(executor, outdir: Path, results: dict, gait) -> list:
    """Futures of every design's walk figures (:func:`_walk_figures`), drawn on ``executor``:
    ``results`` needs only its ``convergence`` and ``worlds`` parts."""
    return [executor.submit(_walk_figures, Path(outdir), results, gait, world, name)
            for world, names in FIGURE_WALKS.items() for name in names] + [
        executor.submit(_controller_figure, Path(outdir), results, gait)]


def _figures(outdir: Path, results: dict, gait, log, executor=None, walks=None) -> dict:
    """Every figure of the report, saved; the walks' figures on ``executor`` (default: here;
    ``walks``: their futures, submitted earlier) while this process draws the gait, the basin
    maps and the ramps."""
    from .plotting import figure_basin_maps, figure_ramps, plot_gait, save_figures
    from .studies import SerialExecutor

    if walks is None:
        walks = submit_walk_figures(executor or SerialExecutor(), outdir, results, gait)
    figs = {}
    paths = {"gait": [p.name for p in plot_gait(gait, outdir / "figures")]}
    bas = results["basins"]
    maps = {f"{label(k.rsplit('_case', 1)[0], int(k[-1]))} ({v['world']} world)": np.array(v["ok"])
            for k, v in bas["maps"].items()}
    if maps:
        figs["basin_maps"] = figure_basin_maps(np.array(bas["a"]), np.array(bas["b"]), maps)
    curves, main = {}, {}
    for r in results["ramps"]["runs"]:
        key = (r["world"], r["kind"], int(np.sign(r["rate"])))
        curve = (label(r["design"], r["case"]) + (" + gait library" if r.get("library") else ""), r["speeds"], r["fell"])
        curves.setdefault(key, []).append(curve)
        if r["design"] in FIG4_MAIN.get(r["world"], ()) and not r.get("library"):
            main.setdefault(key, []).append(curve)
    units = {"force": "0.5 N", "slope": "1 deg"}
    figs["fig4_ramps"] = figure_ramps(main or curves, units, rows=("ideal", "physical"))
    figs["fig4_ramps_all_designs"] = figure_ramps(curves, units, rows=("ideal", "physical"))
    figs.update(_loop_figures(results, gait))
    mine = [p.name for p in save_figures(figs, outdir / "figures")]
    paths["report"] = [n for f in walks for n in f.result()] + mine
    return paths


def _loop_figures(results: dict, gait) -> dict:
    """s* against the control rate, and the drawn robots' settled speeds (the ``loops`` stage)."""
    from .plotting import figure_ensemble_speeds, figure_rate

    loops = results.get("loops")
    if not loops:
        return {}
    figs = {}
    curves, cont = {}, {}
    for name in loops["rates"]["designs"]:
        for case in (1, 2):
            lab = label(name, case)
            pts = []
            for key, v in loops["s_star"].items():
                who, variant = key.split("|")
                if who != f"{name}_case{case}":
                    continue
                rate, delay, sensed, _ = _variant(loops, variant)
                if delay == 1 and not sensed:
                    pts.append((rate, v["s_star"]))
            if pts:
                curves[lab] = pts
                cont[lab] = _s_star(results, name, case, "physical")
    if curves:
        figs["loops_s_star_rate"] = figure_rate(curves, cont, f"s* against the control rate ({loops['world']['label']}, "
                                                               "the exact model, one tick of delay)")
    groups = {f"{r['label'].replace(', ', chr(10), 1)}\n{v}": np.array([o["speed"] for o in e["outcomes"] if o["ok"]])
              for r in loop_rows(results) for v, e in r["share"].items()}
    if groups:
        figs["loops_drawn_robot_speeds"] = figure_ensemble_speeds(
            groups, gait.speed(), f"Settled speeds of {loops['robots']} drawn robots from the Fig. 2 errors "
                                  f"({loops['world']['label']})")
    return figs


def _spread_label(spread: dict) -> str:
    from .plants import ModelSpread

    return ModelSpread(**{k: spread[k] for k in ("mass", "com", "inertia", "armature")}).label()


def _variant(loops: dict, name: str):
    """(rate [Hz], delay [ticks], sensors, spread [%]) of a loop variant of the ``loops`` record
    (a rate of the rate sweep: one tick of delay, exact state, 20 %)."""
    v = loops["variants"].get(name)
    if v is None:
        return float(name.split()[0]), 1, False, 20.0
    return v["rate"], v["delay"], v["sensors"] is not None, 100.0 * v["spread"]["mass"]


def _animations(outdir: Path, results: dict, gait, log) -> list[str]:
    out = []
    try:
        from . import viz
        from .simulation import load_result
    except ImportError as exc:  # the viewer is optional
        log(f"  (no animations: {exc})")
        return out
    for w in results["convergence"]["walks"]:
        if w["case"] != 2 or w["design"] not in ("robust", "physical") or not Path(w["npz"]).exists():
            continue
        path = outdir / f"animation_{w['design']}_case2.html"
        try:
            viz.export_html(load_result(w["npz"]), path, robot=gait.robot, gait=gait, ghost=True)
            out.append(path.name)
        except Exception as exc:  # a broken animation must not lose the report
            log(f"  (animation of {w['design']} failed: {exc})")
    return out


# --------------------------------------------------------------------------- the page
def _table(header: list, rows: list[str]) -> str:
    return "<table><tr>" + "".join(f"<th>{h}</th>" for h in header) + "</tr>" + "".join(rows) + "</table>"


def write_report(outdir, results: dict, context, log=print, overview: bool = False, executor=None,
                 walk_figures=None) -> Path:
    """Write figures, the tables and ``index.html`` into ``outdir`` (``context``: the run's robot
    and gait); with ``overview``, also ``index.html`` one folder up, linking every robot's
    report found there (the layout ``results/reproduce/<robot>/``). ``executor``: where the
    walks' figures are drawn (default: here), or ``walk_figures``: their futures
    (:func:`submit_walk_figures`, e.g. as soon as the walks were made)."""
    outdir = Path(outdir)
    figs = _figures(outdir, results, context.gait, log, executor, walk_figures)
    anims = _animations(outdir, results, context.gait, log)
    g = results["gait"]["report"]
    paper = results["paper"]
    worlds = results["worlds"]
    ideal_label, phys_label = worlds["ideal"]["label"], worlds["physical"]["label"]

    # A: the paper's table (ideal world)
    a_rows = []
    for r in design_rows(results, ("paper", "robust")):
        p = paper[f"case{r['case']}"]
        a_rows.append(f"<tr><td>{r['label']}</td><td>{', '.join(_fmt(e, 3) for e in r['eigenvalues'])}</td>"
                      f"<td>{', '.join(_fmt(e) for e in p['eigenvalues'])}</td><td><b>{_fmt(r['lambda_s'], 4)}</b></td>"
                      f"<td>{_fmt(p['lambda_s'])}</td><td>{_fmt(r['s_ideal'])}</td><td>{_fmt(r['fig2'])}</td>"
                      f"<td>{_fmt(r['peak_torque'])}</td></tr>")
    table_a = _table(["design", "|eigenvalues| of the monodromy matrix (ours)", "paper", "lambda_s", "paper lambda_s",
                      "s* (ideal)", "Fig. 2 walk (ideal)", "peak |u| [N m]"], a_rows)
    # B: ideal and physical side by side
    all_rows = design_rows(results, tuple(n for n in results.get("design_order", FAMILY_LABELS)))
    b_rows = [f"<tr><td>{r['label']}</td><td>{_fmt(r['world'])}</td><td>{r['controller']}</td><td>{r['phase']}</td>"
              f"<td>{_fmt(r['Kp'])}</td><td>{_fmt(r['correction'])}</td><td>{_fmt(r['regulator'])}</td>"
              f"<td>{_fmt(r['lambda_s'], 4)}</td>"
              f"<td>{_fmt(r['s_ideal'])}</td><td><b>{_fmt(r['s_physical'])}</b></td><td>{_fmt(r['fig2'])}</td>"
              f"<td>{_fmt(r['peak_torque'])}</td><td>{_fmt(r['min_normal_force'])}</td>"
              f"<td>{_fmt(r['max_friction_ratio'])}</td></tr>" for r in all_rows]
    table_b = _table(["design", "walked in", "controller", "phase", "K_p", "correction [T]", "regulator k [s]", "lambda_s", "s* ideal",
                      "s* physical", "Fig. 2 walk", "peak |u| [N m]", "min F_n [N]", "max |F_t/F_n|"], b_rows)
    # C: ramps
    c_rows = [f"<tr><td>{r['label']}</td><td>{_fmt(r['world'])}</td>{_ramp_cells(r)}</tr>"
              for r in all_rows + library_rows(results) if r["ramps"]]
    table_c = _table(["design", "world", "falls at force + [N]", "force - [N]", "slope + [deg]", "slope - [deg]"], c_rows)
    # D: time phase vs state phase
    by = {(r["key"], r["case"]): r for r in all_rows}
    d_rows = []
    for time_key, state_key, world in (("robust", "robust_state", "ideal"), ("physical", "physical_state", "physical")):
        for case in (1, 2):
            for key in (time_key, state_key):
                r = by.get((key, case))
                if r is None:
                    continue
                d_rows.append(f"<tr><td>{r['label']}</td><td>{world}</td><td>{r['phase']}</td><td>{_fmt(r['lambda_s'], 4)}</td>"
                              f"<td>{_fmt(r['s_ideal'])}</td><td>{_fmt(r['s_physical'])}</td>{_ramp_cells(r)}"
                              f"<td>{_fmt(r['peak_torque'])}</td></tr>")
    table_d = _table(["design", "world", "phase", "lambda_s", "s* ideal", "s* physical", "force + [N]", "force - [N]",
                      "slope + [deg]", "slope - [deg]", "peak |u| [N m]"], d_rows)

    # E: the controller as a robot runs it
    e_rows, loops = [], results.get("loops")
    variants = list(loops["variants"]) if loops else []
    for r in loop_rows(results):
        cells = "".join(f"<td>{_fmt(r['s_star'].get(v))}</td><td>{_share_text(r['share'].get(v))}</td>" for v in variants)
        e_rows.append(f"<tr><td>{r['label']}</td><td>{_fmt(_s_star(results, r['key'], r['case'], 'physical'))}</td>{cells}</tr>")
    table_e = _table(["design", "s* continuous"] + [h for v in variants for h in (f"s* {html.escape(v)}",
                                                                                  f"drawn robots {html.escape(v)}")],
                     e_rows) if e_rows else "<p>(no loop studies)</p>"
    loop_text = ""
    if loops:
        loop_text = (f"<p>Every walk here: {html.escape(loops['world']['label'])}. Loops: "
                     + "; ".join(f"<b>{html.escape(v)}</b>: {html.escape(d['label'])}, drawn robots "
                                 f"{html.escape(_spread_label(d['spread']))}" for v, d in loops["variants"].items())
                     + f". s*: on the model, a walk of {results['plan']['walk_steps']} steps that settles (its last 5 step "
                       f"speeds within 2 %), section search to {results['plan']['loop_tol']:g}. Drawn robots: "
                       f"{loops['robots']} robots (seed {loops['seed']}) from the Fig. 2 errors; walked: every step and "
                       "settled (range of their settled speeds, the commonest reasons of the others).</p>")
        ramps = [r for r in loops["ramps"]]
        if ramps:
            by = {}
            for r in ramps:
                key = f"{r['kind']} {'+' if r['rate'] > 0 else '-'}"
                val = r["value_at_fall"]
                val = float(np.degrees(val)) if val is not None and r["kind"] == "slope" else val
                by.setdefault((r["design"], r["case"]), {})[key] = (val, r["fall_reason"], r["steps"])
            rows_r = [f"<tr><td>{label(d, c)}</td><td>{html.escape(ramps[0]['loop'])}</td>"
                      f"{_ramp_cells({'ramps': v})}</tr>" for (d, c), v in by.items()]
            loop_text += "<p>Fig. 4 ramps in the sampled loop (the exact model):</p>" + _table(
                ["design", "loop", "falls at force + [N]", "force - [N]", "slope + [deg]", "slope - [deg]"], rows_r)

    f_rows = ["<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>" for row in controller_rows(results)]
    table_f = _table(CONTROLLER_HEAD, f_rows) if f_rows else "<p>(no controllers compared)</p>"

    imgs = "\n".join(f'<figure><img src="figures/{n}" style="max-width:100%"><figcaption>{n}</figcaption></figure>'
                     for n in figs["report"] + figs["gait"])
    anim_links = "".join(f'<li><a href="{n}">{n}</a> (self-contained meshcat animation)</li>' for n in anims) or "<li>none</li>"
    others = "".join(f'<li><a href="../{p.parent.name}/index.html">{p.parent.name}</a></li>'
                     for p in sorted(outdir.parent.glob("*/index.html")) if p.parent != outdir) if overview else ""
    band = g.get("band", {})
    band_text = ", ".join(f"{f} T: impulse {m['normal_impulse']:.3g} N s, lift-off {m['liftoff_speed']:.3g} m/s"
                          for f, m in band.items())
    page = f"""<!doctype html><html><head><meta charset="utf-8"><title>biped_oc: Section IV reproduction ({html.escape(results['robot']['name'])})</title>
<style>body{{font-family:sans-serif;max-width:1500px;margin:auto}} table{{border-collapse:collapse;font-size:13px}}
td,th{{border:1px solid #bbb;padding:4px}} figure{{display:inline-block;margin:8px}}</style></head><body>
<h1>Reproduction of Section IV (Gu, Yao, Lee) on robot {html.escape(results['robot']['name'])}</h1>
<p>Two worlds. <b>Ideal</b>: {html.escape(ideal_label)}, as in the paper. <b>Physical</b>: {html.escape(phys_label)}.
Every number below says its world.</p>
<p>Gait ({html.escape(results['gait'].get('source', ''))}): {_fmt(g['speed'])} m/s, step {_fmt(g['step_length'])} m,
T = {_fmt(g['T'], 4)} s, peak torque {_fmt(g['peak_torque'])} N m, periodicity residual {_fmt(g['periodicity_residual'])},
least clearance over its window {_fmt(g.get('min_window_clearance'))} m, friction ratio at most {_fmt(g['max_friction_ratio'])};
landing margins if the ground met the foot early or late: {html.escape(band_text) or '-'}.</p>
<h2>Designs beside the paper (ideal world)</h2>{table_a}
<p>s*: the largest multiple of the Fig. 2 initial errors from which the robot walks {results['plan']['walk_steps']} steps
and converges: its last post-impact distance to the orbit is below {CONVERGED:g} or below {CONVERGED_FRACTION:g} of
its first (section search to {results['plan']['basin_tol']:g}).</p>
<h2>Ideal and physical worlds</h2>{table_b}
<p>The Fig. 2 walk of each design is made in the world of its row; s* is measured in both.</p>
<h2>Robustness ramps (Fig. 4): a COM force growing 0.5 N per step, a slope growing 1 deg per step, {results['plan']['ramp_steps']} steps</h2>
{table_c}
<h2>Time phase against state phase</h2>{table_d}
<h2>The controller as a robot runs it: sampled loops, sensors, drawn robots</h2>{table_e}{loop_text}
<h2>Three controllers on the same outputs, gait and limits: the IO law, the QP, the CLF-QP</h2>{table_f}
<p>{html.escape(controller_caption(results))} The CLF-QP has its own eps, correction, decay c and relaxation weight,
searched by the robot objective.</p>
<h2>Animations</h2><ul>{anim_links}</ul>
{f"<h2>Other robots</h2><ul>{others}</ul>" if others else ""}
<h2>Figures</h2>{imgs}
<p><small>versions: {html.escape(str(results['versions']))}</small></p></body></html>"""
    path = _atomic_write(outdir / "index.html", lambda fh: fh.write(page.encode()))
    _atomic_write(outdir / "table.md", lambda fh: fh.write(summary_markdown(results, all_rows).encode()))
    if overview:
        _write_overview(outdir.parent)
    log(f"report: {path}")
    return path


def _write_overview(root: Path) -> None:
    """``root/index.html``: a link to every robot's report found under ``root``."""
    items = "".join(f'<li><a href="{p.parent.name}/index.html">{html.escape(p.parent.name)}</a></li>'
                    for p in sorted(root.glob("*/index.html")))
    page = (f'<!doctype html><html><head><meta charset="utf-8"><title>biped_oc reproductions</title></head><body>'
            f"<h1>biped_oc: Section IV reproductions</h1><ul>{items}</ul></body></html>")
    _atomic_write(root / "index.html", lambda fh: fh.write(page.encode()))


# --------------------------------------------------------------------------- Markdown (docs)
def _md_table(header: list[str], rows: list[list]) -> str:
    cell = lambda x: str(x).replace("|", "\\|")  # noqa: E731  (a bar inside a cell is text)
    lines = ["| " + " | ".join(map(cell, header)) + " |", "|" + "---|" * len(header)]
    return "\n".join(lines + ["| " + " | ".join(map(cell, r)) + " |" for r in rows]) + "\n"


def _design_order(results: dict) -> tuple:
    return tuple(results.get("design_order", FAMILY_LABELS))


def summary_markdown(results: dict, rows: list[dict] | None = None) -> str:
    """The report's summary table (``table.md``): every design and its gait-library ramps, with
    lambda_s, s* in each world measured, the Fig. 2 walk, the peak torque and where each ramp fell."""
    rows = design_rows(results, _design_order(results)) if rows is None else rows
    lib = [dict(r, lambda_s=None, s_ideal=None, s_physical=None, fig2="-", peak_torque=None) for r in library_rows(results)]
    return _md_table(
        ["design", "world", "lambda_s", "s* ideal", "s* physical", "Fig. 2 walk", "peak |u| [N m]",
         "falls (force+ / force- N, slope+ / slope- deg)"],
        [[r["label"], _fmt(r["world"]), _fmt(r["lambda_s"], 4), _fmt(r["s_ideal"]), _fmt(r["s_physical"]), r["fig2"],
          _fmt(r["peak_torque"]), " / ".join(_ramp_text(r, k) for k in RAMP_KEYS)] for r in rows + lib])


def _ramp_md(r: dict) -> list[str]:
    """Where each ramp fell, with the reason: ``5.5 (no landing ...)``."""
    out = []
    for k in RAMP_KEYS:
        reason = r["ramps"].get(k, (None, "", 0))[1]
        out.append(_ramp_text(r, k) + (f" ({_short(reason)})" if reason else ""))
    return out


def _short(reason: str) -> str:
    """A fall's reason without its figures: ``A2 violated at landing`` (the report has them all)."""
    return reason.split(":")[0]


def results_markdown(results: dict) -> dict[str, str]:
    """The measured tables of a reproduction as Markdown blocks, by name: ``source`` (the run:
    plan, versions, stage times), ``gait``, ``table-a`` (designs beside the paper, ideal
    world), ``table-b`` (both worlds), ``table-c`` (the ramps), ``table-d`` (time against
    state phase), ``table-e`` (sampled loops and drawn robots), ``table-f`` (the IO law, the QP and
    the CLF-QP on the same outputs). Every number is read from
    ``results`` (a ``results.json``); every table says its world, loop and plant."""
    plan, worlds, g = results["plan"], results["worlds"], results["gait"]["report"]
    rows = design_rows(results, _design_order(results))
    times = ", ".join(f"{k} {v:.0f} s" for k, v in results.get("timing_s", {}).items())
    blocks = {"source": (
        f"Robot `{results['robot']['name']}` (`{results['robot']['urdf']}`, digest `{results['robot']['digest'][:12]}`); "
        f"gait: {results['gait'].get('source', '')}; walks of {plan['walk_steps']} steps, s* to {plan['basin_tol']:g}, "
        f"ramps of {plan['ramp_steps']} steps. Stage times (`timing_s`): {times}. "
        f"Versions: {', '.join(f'{k} {v}' for k, v in results['versions'].items() if k != 'platform')}.\n")}
    band = "; ".join(f"{f} T: normal impulse {m['normal_impulse']:.3g} N s, lift-off {m['liftoff_speed']:.3g} m/s"
                     for f, m in g.get("band", {}).items())
    win = g.get("clearance_window") or (None, None)
    blocks["gait"] = (
        f"{_fmt(g['speed'])} m/s, step {_fmt(g['step_length'])} m, T = {_fmt(g['T'], 4)} s, peak torque "
        f"{_fmt(g['peak_torque'])} N m, periodicity residual {_fmt(g['periodicity_residual'], 2)}, unactuated-dynamics "
        f"residual {_fmt(g['dynamics_residual'], 2)}, least normal force {_fmt(g['min_normal_force'])} N, friction ratio "
        f"<= {_fmt(g['max_friction_ratio'], 2)}, clearance >= {_fmt(100 * (g.get('min_window_clearance') or 0))} cm over "
        f"{_fmt(win[0])}-{_fmt(win[1])} T. Landing margins if the ground met the foot early or late: {band or '-'}.\n")
    paper = results["paper"]
    blocks["table-a"] = _md_table(
        ["design", "lambda_s (ours)", "paper", "s* (ideal)", "Fig. 2 walk (ideal)", "peak |u| [N m]"],
        [[r["label"], _fmt(r["lambda_s"], 4), _fmt(paper[f"case{r['case']}"]["lambda_s"]), _fmt(r["s_ideal"]),
          _short(r["fig2"].replace("fell: ", "fell, ")), _fmt(r["peak_torque"])]
         for r in rows if r["key"] in ("paper", "robust")])
    blocks["table-b"] = _md_table(
        ["design", "walked in", "controller, K_p, correction [T], regulator [s]", "phase", "lambda_s", "s* ideal",
         "s* physical", "Fig. 2 walk", "peak |u| [N m]", "least F_n [N]", "max |F_t/F_n|"],
        [[r["label"], _fmt(r["world"]), f"{r['controller'].upper()}, {_fmt(r['Kp'])}, {_fmt(r['correction'], 2)}, "
          f"{_fmt(r['regulator'])}", r["phase"], _fmt(r["lambda_s"], 4), _fmt(r["s_ideal"]), _fmt(r["s_physical"]),
          _short(r["fig2"].replace("fell: ", "fell, ")), _fmt(r["peak_torque"]), _fmt(r["min_normal_force"]),
          _fmt(r["max_friction_ratio"], 2)]
         for r in rows])
    ramp_head = ["falls at force + [N]", "force - [N]", "slope + [deg]", "slope - [deg]"]
    blocks["table-c"] = _md_table(["design", "world"] + ramp_head,
                                  [[r["label"], _fmt(r["world"])] + _ramp_md(r)
                                   for r in rows + library_rows(results) if r["ramps"]])
    by = {(r["key"], r["case"]): r for r in rows}
    blocks["table-d"] = _md_table(
        ["design", "world", "phase", "lambda_s", "s* ideal", "s* physical"] + ramp_head,
        [[r["label"], world, r["phase"], _fmt(r["lambda_s"], 4), _fmt(r["s_ideal"]), _fmt(r["s_physical"])] + _ramp_md(r)
         for time_key, state_key, world in (("robust", "robust_state", "ideal"), ("physical", "physical_state", "physical"))
         for case in (1, 2) for r in (by.get((time_key, case)), by.get((state_key, case))) if r is not None])
    loops = results.get("loops")
    if loops:
        variants = list(loops["variants"])
        cells = lambda e: "-" if e is None else f"{e['walked']}/{e['n']} settled"  # noqa: E731
        legend = "; ".join(f"**{v}**: {d['label']}, drawn robots {_spread_label(d['spread'])}"
                           for v, d in loops["variants"].items())
        blocks["table-e"] = (
            f"Every walk here: {loops['world']['label']}. Loops: {legend}. s*: on the exact model, a walk that settles "
            f"(its last 5 step speeds within 2 %), to {plan['loop_tol']:g}. Drawn robots: {loops['robots']} robots "
            f"(seed {loops['seed']}) from the Fig. 2 errors.\n\n" + _md_table(
                ["design", "s* continuous"] + [h for v in variants for h in (f"s* {v}", f"drawn robots, {v}")],
                [[r["label"], _fmt(_s_star(results, r["key"], r["case"], "physical"))]
                 + [c for v in variants for c in (_fmt(r["s_star"].get(v)), cells(r["share"].get(v)))]
                 for r in loop_rows(results)]))
        sampled = {}
        for r in loops.get("ramps", []):
            val = r["value_at_fall"]
            val = float(np.degrees(val)) if val is not None and r["kind"] == "slope" else val
            sampled.setdefault((r["design"], r["case"], r["loop"]), {"ramps": {}})["ramps"][
                f"{r['kind']} {'+' if r['rate'] > 0 else '-'}"] = (val, r["fall_reason"], r["steps"])
        if sampled:
            blocks["table-e"] += "\nFig. 4 ramps in the sampled loop (the exact model, physical world):\n\n" + _md_table(
                ["design", "loop"] + ramp_head, [[label(d, c), lp] + _ramp_md(v) for (d, c, lp), v in sampled.items()])
    else:
        blocks["table-e"] = "(this run has no loops stage)\n"
    f_rows = controller_rows(results)
    blocks["table-f"] = (controller_caption(results) + "\n\n" + _md_table(CONTROLLER_HEAD, f_rows)
                         if f_rows else "(this run compares no controllers)\n")
    return blocks


GENERATED = "<!-- generated: {name} (biped-oc docs-results; do not edit by hand) -->"
END_GENERATED = "<!-- end generated: {name} -->"


def write_results_page(results_path, page, title: str | None = None, only=None) -> Path:
    """Rewrite the generated blocks of the Markdown ``page`` from a reproduction's ``results.json``
    (:func:`results_markdown`): the text between ``<!-- generated: NAME ... -->`` and ``<!-- end
    generated: NAME -->`` is replaced, the hand-written text around the blocks is kept. A page
    that does not exist is made with every block under ``title``. ``only``: the names of the
    blocks to rewrite (the others are kept as they are, e.g. a larger run's tables).

    Raises:
        FileFormatError: ``results_path`` is not a reproduction's results, or the page names a block
            that does not exist."""
    import re

    from .exceptions import FileFormatError
    from .io import read_json

    results = read_json(results_path, "reproduction results")
    if not isinstance(results, dict) or "basins" not in results or "plan" not in results:
        raise FileFormatError(f"{results_path} is not the results.json of a reproduction (biped-oc reproduce)")
    blocks = results_markdown(results)
    page = Path(page)
    if page.exists():
        text = page.read_text()
    else:
        text = f"# {title or 'Results'}\n\n" + "\n".join(
            f"{GENERATED.format(name=n)}\n{END_GENERATED.format(name=n)}\n" for n in blocks)
    pattern = re.compile(r"<!-- generated: ([\w-]+) [^>]*-->\n.*?<!-- end generated: \1 -->", re.S)

    unknown = set(only or ()) - set(blocks)
    if unknown:
        raise FileFormatError(f"no generated blocks {sorted(unknown)}; the known ones are {', '.join(blocks)}")

    def fill(m):
        name = m.group(1)
        if name not in blocks:
            raise FileFormatError(f"{page} has a generated block {name!r}; the known ones are {', '.join(blocks)}")
        if only is not None and name not in only:
            return m.group(0)
        return f"{GENERATED.format(name=name)}\n\n{blocks[name].rstrip()}\n\n{END_GENERATED.format(name=name)}"

    return _atomic_write(page, lambda fh: fh.write(pattern.sub(fill, text).encode()))
