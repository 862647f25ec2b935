"""Figures of a desired gait (PNG, matplotlib's Agg canvas).

Not imported by ``import biped_oc``: matplotlib is loaded only when this module is.
The figures are built on :class:`matplotlib.figure.Figure` objects with an Agg
canvas, never through ``pyplot``, so nothing touches a global backend or a display.

:func:`plot_gait` writes one PNG per quantity: joint angles, joint rates, torques,
ground reaction, swing-foot height and a stick-figure strip of the step.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .gait import Gait, GaitSamples
from .io import _atomic_write
from .model import GRAVITY, JOINT_NAMES

#: Colours of the stick figure.
STANCE_COLOR, SWING_COLOR, TORSO_COLOR = "tab:blue", "tab:red", "0.25"
DPI = 130


# --------------------------------------------------------------------------- helpers
def _figure(nrows: int = 1, ncols: int = 1, size=(7.5, 4.2), **kw):
    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    return fig, axes


def _phase_axis(ax, T: float) -> None:
    """Phase on the x axis, limited to the step, with a grid."""
    ax.set_xlim(0.0, T)
    ax.set_xlabel(r"phase $\rho$ [s]")
    ax.grid(True, alpha=0.3)


def _curves(ax, rho, Y, labels, ylabel: str, T: float, joints) -> None:
    """Columns of ``Y`` ``(N, k)`` against the phase, one labelled curve each (legend outside, right).

    ``joints`` are the joint indices of the columns: joint i always gets colour ``Ci``.
    """
    for y, label, j in zip(np.asarray(Y).T, labels, joints):
        ax.plot(rho, y, label=label, lw=1.6, color=f"C{j}")
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_ylabel(ylabel)
    _phase_axis(ax, T)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small", frameon=False)


def _curves_figure(s: GaitSamples, Y, joints, ylabel: str, title: str, T: float) -> Figure:
    """One axes of per-joint curves; ``joints`` indexes :data:`~biped_oc.model.JOINT_NAMES`."""
    fig, ax = _figure(size=(9.0, 4.2))
    _curves(ax[0, 0], s.rho, Y, [JOINT_NAMES[j] for j in joints], ylabel, T, joints)
    fig.suptitle(title)
    return fig


def _title(gait: Gait, what: str) -> str:
    return f"{what}: gait at {gait.speed():.3g} m/s, step {gait.step_length():.3g} m, T = {gait.T:.4g} s"


# --------------------------------------------------------------------------- panels
def figure_joint_angles(gait: Gait, s: GaitSamples) -> Figure:
    """(a) Desired joint angles q_d over a step."""
    return _curves_figure(s, s.q, range(5), r"joint angle $q_d$ [rad]", _title(gait, "Joint angles"), gait.T)


def figure_joint_rates(gait: Gait, s: GaitSamples) -> Figure:
    """(b) Desired joint rates dq_d over a step."""
    return _curves_figure(s, s.v, range(5), r"joint rate $\dot q_d$ [rad/s]", _title(gait, "Joint rates"), gait.T)


def figure_torques(gait: Gait, s: GaitSamples) -> Figure:
    """(c) Feed-forward torques u_d of the four actuated joints."""
    return _curves_figure(s, s.u, range(1, 5), r"torque $u_d$ [N m]", _title(gait, "Joint torques"), gait.T)


def figure_ground_reaction(gait: Gait, s: GaitSamples, mu: float) -> Figure:
    """(d) Normal ground force with the robot's weight, and the friction ratio with mu."""
    fig, ax = _figure(2, 1, size=(7.5, 5.4), sharex=True)
    weight = gait.robot.total_mass * GRAVITY
    top, bottom = ax[0, 0], ax[1, 0]
    top.plot(s.rho, s.F[:, 1], color="tab:green", lw=1.6, label=r"normal force $F_n$")
    top.axhline(weight, color="0.4", ls="--", lw=1, label=f"weight m g = {weight:.0f} N")
    top.axhline(0.0, color="k", lw=0.8)
    top.set_ylabel("normal force [N]")
    top.legend(loc="best", fontsize="small")
    _phase_axis(top, gait.T)
    top.set_xlabel("")
    with np.errstate(divide="ignore", invalid="ignore"):  # F_n = 0 (an invalid gait) gives inf
        ratio = np.abs(s.F[:, 0] / s.F[:, 1])
    bottom.plot(s.rho, ratio, color="tab:purple", lw=1.6, label=r"$|F_t / F_n|$")
    bottom.axhline(mu, color="tab:red", ls="--", lw=1.2, label=rf"friction coefficient $\mu$ = {mu:g}")
    bottom.set_ylim(0.0, 1.15 * max(mu, float(np.max(ratio, where=np.isfinite(ratio), initial=0.0))))
    bottom.set_ylabel("friction ratio [-]")
    bottom.legend(loc="best", fontsize="small")
    _phase_axis(bottom, gait.T)
    fig.suptitle(_title(gait, "Ground reaction on the stance foot"))
    return fig


def figure_swing_foot(gait: Gait, s: GaitSamples, clearance: float | None) -> Figure:
    """(e) Swing-foot height against the phase and against the position along the ground."""
    fig, ax = _figure(1, 2, size=(10.0, 4.0))
    left, right = ax[0, 0], ax[0, 1]
    height = s.foot[:, 1]
    mid = s.rho.size // 2
    for a in (left, right):
        a.axhline(0.0, color="k", lw=0.8)
    left.plot(s.rho, height, color="tab:red", lw=1.6, label="swing-foot height")
    right.plot(s.foot[:, 0], height, color="tab:red", lw=1.6, label="swing-foot path")
    if clearance is not None:
        left.axhline(clearance, color="0.4", ls="--", lw=1, label=f"required clearance {clearance:g} m")
        left.plot([s.rho[mid]], [height[mid]], "o", color="tab:red", ms=5, label=f"mid-step {height[mid]:.3f} m")
    left.set_ylabel("height above the ground [m]")
    _phase_axis(left, gait.T)
    right.set_xlabel("position along the ground, from the stance foot [m]")
    right.set_ylabel("height above the ground [m]")
    right.grid(True, alpha=0.3)
    lo, hi = min(float(height.min()), 0.0), max(float(height.max()), clearance or 0.0)
    for a in (left, right):
        a.legend(loc="upper right", fontsize="small")
        a.set_ylim(lo - 0.1 * (hi - lo), hi + 0.35 * (hi - lo))  # room for the legend
    fig.suptitle(_title(gait, "Swing foot"))
    return fig


def figure_stick_strip(gait: Gait, frames: int = 8) -> Figure:
    """(f) The robot drawn at ``frames`` phases of the step, each shifted forward along the ground.

    The stance foot of pose k is put at ``k * spacing`` along the ground, with the spacing
    wide enough for consecutive poses not to overlap much.
    """
    robot = gait.robot
    rho = np.linspace(0.0, gait.T, frames)
    poses = [robot.points(q) for q in gait.evaluate(rho)[0]]
    along = np.array([[robot.tangent @ xy for xy in p.values()] for p in poses])  # (frames, points)
    spacing = 1.1 * float(np.max(along.max(axis=1) - along.min(axis=1)))
    shifted = [{name: xy + k * spacing * robot.tangent for name, xy in p.items()} for k, p in enumerate(poses)]
    xy = np.array([v for p in shifted for v in p.values()])
    pad = 0.1
    (x0, z0), (x1, z1) = xy.min(axis=0) - pad, xy.max(axis=0) + pad
    z0 = min(z0, -0.25)
    height = 5.2  # [in]; the axes get ~1.4 in less (title, x label, legend), the width follows the data
    width = (height - 1.4) * (x1 - x0) / (z1 - z0) + 0.9
    fig, ax = _figure(size=(min(max(width, 6.0), 24.0), height))
    ax = ax[0, 0]
    for k, (r, p) in enumerate(zip(rho, shifted)):
        _draw_robot(ax, p, label=k == 0)
        ax.annotate(rf"$\rho$ = {r:.3f} s", p["stance_foot"], xytext=(0, -8), textcoords="offset points",
                    ha="center", va="top", fontsize="small")
    ground = np.array([x0, x1]) / robot.tangent[0]
    ax.plot(ground * robot.tangent[0], ground * robot.tangent[1], color="0.35", lw=1.5, zorder=0, label="ground")
    ax.set_aspect("equal")
    ax.set_xlim(x0, x1)
    ax.set_ylim(z0, z1)
    ax.set_xlabel(f"x [m] (pose k drawn {spacing:.2f} k m forward)")
    ax.set_ylabel("z [m]")
    fig.legend(loc="outside lower center", fontsize="small", ncols=5, frameon=False)
    fig.suptitle(_title(gait, f"The step at {frames} phases"))
    return fig


def _draw_robot(ax, pt: dict, label: bool) -> None:
    """One pose: stance leg, swing leg and torso as polylines, the COM as a dot."""
    chains = (
        (("stance_foot", "stance_knee", "hip"), STANCE_COLOR, "stance leg"),
        (("hip", "swing_knee", "swing_foot"), SWING_COLOR, "swing leg"),
        (("hip", "torso_top"), TORSO_COLOR, "torso"),
    )
    for names, color, name in chains:
        xy = np.array([pt[n] for n in names])
        ax.plot(xy[:, 0], xy[:, 1], "-o", color=color, lw=2.2, ms=3, label=name if label else None)
    ax.plot(*pt["com"], "o", mfc="white", mec="k", ms=5, label="centre of mass" if label else None)


# --------------------------------------------------------------------------- entry point
def plot_gait(gait: Gait, outdir, *, mu: float | None = None, clearance: float | None = None,
              n: int = 400, frames: int = 8) -> list[Path]:
    """Write the figures of ``gait`` as PNG files into ``outdir`` (created if needed).

    Args:
        gait: the desired gait.
        outdir: output folder.
        mu: friction coefficient drawn on the friction-ratio plot (default: the one the
            gait was designed for, from ``gait.info['spec']``, else the robot's).
        clearance: required mid-step clearance [m] drawn on the swing-foot plot
            (default: from ``gait.info['spec']``, else none).
        n: phase samples on ``[0, T]``.
        frames: poses in the stick-figure strip.

    Returns:
        The paths written, in the order (a)-(f) of the module docstring.
    """
    spec = gait.info.get("spec", {}) if isinstance(gait.info, dict) else {}
    mu = float(spec.get("mu", gait.robot.mu)) if mu is None else float(mu)
    if clearance is None and "clearance" in spec:
        clearance = float(spec["clearance"])
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    s = gait.sample(n)
    figures = {
        "gait_joint_angles": figure_joint_angles(gait, s),
        "gait_joint_rates": figure_joint_rates(gait, s),
        "gait_torques": figure_torques(gait, s),
        "gait_ground_reaction": figure_ground_reaction(gait, s, mu),
        "gait_swing_foot": figure_swing_foot(gait, s, clearance),
        "gait_stick_figure": figure_stick_strip(gait, frames),
    }
    return save_figures(figures, outdir)


def save_figures(figures: dict, outdir) -> list[Path]:
    """Write ``{name: Figure}`` as ``outdir/name.png`` (atomically); return the paths."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    return [
        _atomic_write(outdir / f"{name}.png", lambda fh, fig=fig: fig.savefig(fh, format="png", dpi=DPI))
        for name, fig in figures.items()
    ]


# --------------------------------------------------------------------------- walks (Fig. 2-3 analogues)
def figure_walk_angles(result, gait: Gait, title: str) -> Figure:
    """Joint angles of a simulated walk against the desired gait q_d(rho) of each step."""
    fig, axes = _figure(5, 1, size=(9.0, 9.0), sharex=True)
    qd = gait.evaluate(np.clip(result.rho, 0.0, gait.rho_max))[0]
    for j in range(5):
        ax = axes[j, 0]
        ax.plot(result.t, result.q[:, j], color=f"C{j}", lw=1.4, label="actual")
        ax.plot(result.t, qd[:, j], color="k", lw=0.8, ls="--", label=r"desired $q_d(\rho)$")
        ax.set_ylabel(f"$q_{j}$ [rad]")
        ax.set_title(JOINT_NAMES[j], fontsize="small", loc="left")
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(loc="upper right", fontsize="small")
    axes[-1, 0].set_xlabel("time t [s]")
    fig.suptitle(title)
    return fig


def figure_walk_outputs(results: dict, title: str) -> Figure:
    """Outputs y(t) of each walk (one row per walk), log of ``|y|`` to show the decay."""
    fig, axes = _figure(len(results), 1, size=(9.0, 2.6 * len(results) + 0.6), sharex=True)
    for ax, (label, res) in zip(axes[:, 0], results.items()):
        for i in range(res.y.shape[1]):
            ax.semilogy(res.t, np.abs(res.y[:, i]) + 1e-16, lw=1.0, label=f"$|y_{i + 1}|$")
        ax.set_ylabel("|y|")
        ax.set_title(label, fontsize="small", loc="left")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize="small", ncol=4)
    axes[-1, 0].set_xlabel("time t [s]")
    fig.suptitle(title)
    return fig


def figure_walk_steps(results: dict, gait: Gait, title: str, lambdas: dict | None = None) -> Figure:
    """Walking speed per step and distance of the post-impact state to the orbit's, per step."""
    from .studies import predicted_decay, step_distances

    fig, axes = _figure(1, 2, size=(11.0, 4.2))
    for k, (label, res) in enumerate(results.items()):
        n = np.arange(1, len(res.steps) + 1)
        axes[0, 0].plot(n, res.speeds(), "o-", color=f"C{k}", label=label)
        d = step_distances(gait, res)
        axes[0, 1].semilogy(n, d, "o-", color=f"C{k}", label=f"{label}: simulation")
        if lambdas and label in lambdas and d.size:
            axes[0, 1].semilogy(n, predicted_decay(lambdas[label], d[0], d.size), "--", color=f"C{k}",
                                label=fr"{label}: $d_1 \lambda_s^{{k-1}}$, $\lambda_s$ = {lambdas[label]:.3g}")
    axes[0, 0].axhline(gait.speed(), color="k", lw=0.8, ls="--", label="gait speed")
    return _step_panels(fig, axes, title, ("walking speed [m/s]", "|x+ - x_d(0+)| [rad, rad/s]"))


def _step_panels(fig: Figure, axes, title: str, ylabels: tuple) -> Figure:
    """The two per-step panels of ``axes``' first row finished: step axis, ``ylabels``, grid,
    legends, the figure's ``title``."""
    for ax, ylabel in zip(axes[0], ylabels):
        ax.set(xlabel="step", ylabel=ylabel)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small")
    fig.suptitle(title)
    return fig


def figure_engine_steps(walks: dict, gait: Gait, title: str) -> Figure:
    """Step speed [m/s] and step length [m] per step of one walk in several engines: ``walks``
    maps a label to a record with ``speeds`` and ``lengths`` (``apps/engines.py``)."""
    fig, axes = _figure(1, 2, size=(11.0, 4.2))
    for k, (label, w) in enumerate(walks.items()):
        n = np.arange(1, len(w["speeds"]) + 1)
        axes[0, 0].plot(n, w["speeds"], "o-", color=f"C{k}", label=label)
        axes[0, 1].plot(n, w["lengths"], "o-", color=f"C{k}", label=label)
    axes[0, 0].axhline(gait.speed(), color="k", lw=0.8, ls="--", label="gait")
    axes[0, 1].axhline(gait.step_length(), color="k", lw=0.8, ls="--", label="gait")
    return _step_panels(fig, axes, title, ("step speed [m/s]", "step length [m]"))


def figure_controllers(walks: dict, gait: Gait, title: str, torque_limit: float | None = None) -> Figure:
    """Several controllers' walks side by side, one row per case: ``walks`` maps ``"Case c"`` to
    ``{controller label: result}``. Left: the post-impact distance to the orbit per step; right:
    the largest joint torque ``max_i |u_i|`` [N m] against time (the motor bound when given)."""
    from .studies import step_distances

    fig, axes = _figure(len(walks), 2, size=(11.0, 3.6 * len(walks)))
    for row, (case, by) in enumerate(walks.items()):
        for k, (label, res) in enumerate(by.items()):
            d = step_distances(gait, res)
            axes[row, 0].semilogy(np.arange(1, d.size + 1), d, "o-", ms=3, color=f"C{k}", label=label)
            if res.t.size:
                axes[row, 1].plot(res.t, np.abs(res.u).max(axis=1), lw=0.9, color=f"C{k}", label=label)
        if torque_limit is not None:
            axes[row, 1].axhline(torque_limit, color="tab:red", ls="--", lw=1.0, label=f"motor bound {torque_limit:g} N m")
        axes[row, 0].set(xlabel="step", ylabel="|x+ - x_d(0+)| [rad, rad/s]", title=f"{case}: distance to the orbit")
        axes[row, 1].set(xlabel="time t [s]", ylabel="max_i |u_i| [N m]", title=f"{case}: largest joint torque")
        axes[row, 1].set_yscale("log")
        for ax in axes[row]:
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize="small")
    fig.suptitle(title)
    return fig


# --------------------------------------------------------------------------- studies (basin maps, Fig. 4 ramps)
def figure_basin_maps(a: np.ndarray, b: np.ndarray, maps: dict) -> Figure:
    """Walk success (1 green, 0 red) on the grid ``a`` (multiples of the Fig. 2 errors, columns) x
    ``b`` (extra error of q0 [rad], rows), one panel per ``{label: (len(b), len(a)) array}``: the
    labels as short wrapped panel titles, what the colours mean in the figure's title."""
    import textwrap

    fig, axes = _figure(1, len(maps), size=(4.6 * len(maps), 4.6))
    for ax, (label, m) in zip(axes[0], maps.items()):
        ax.pcolormesh(a, b, m, cmap="RdYlGn", vmin=0, vmax=1, shading="nearest")
        ax.set(xlabel="multiple a of the Fig. 2 errors", ylabel=r"extra error b of $q_0$ [rad]")
        ax.set_title("\n".join(textwrap.wrap(label, 34)), fontsize="small")
    fig.suptitle(f"Basin maps on a {len(a)} x {len(b)} grid: green walks, red falls")
    return fig


def figure_ramps(curves: dict, units: dict, rows: tuple = ("",)) -> Figure:
    """Walking speed per step on the Fig. 4 ramps.

    Args:
        curves: ``{(row, kind, sign): [(label, speeds, fell), ...]}`` with kind "force" or
            "slope", sign +1 / -1 (the direction of growth) and ``row`` one of ``rows`` (e.g.
            the world: one row of panels each).
        units: growth per step of each kind, as text (``{"force": "0.5 N", "slope": "1 deg"}``).
        rows: the row keys, top to bottom.

    A design has one colour in every panel of its row, and each row one legend, outside the
    axes on the right.
    """
    panels = (("force", 1), ("force", -1), ("slope", 1), ("slope", -1))
    fig, axes = _figure(len(rows), len(panels), size=(22.0, 4.2 * len(rows)))
    for row, line in zip(rows, axes):
        _ramp_row(line, {(k, sg): v for (r, k, sg), v in curves.items() if r == row}, units, panels, row)
    return fig


def _ramp_row(axes, curves, units, panels, row) -> None:
    labels = list(dict.fromkeys(label for v in curves.values() for label, _, _ in v))
    from matplotlib import colormaps

    tab20 = colormaps["tab20"]
    colour = {lab: (f"C{i}" if len(labels) <= 10 else tab20(i % 20)) for i, lab in enumerate(labels)}
    for ax, (kind, sign) in zip(axes, panels):
        for label, speeds, fell in curves.get((kind, sign), []):
            if speeds:
                ax.plot(np.arange(1, len(speeds) + 1), speeds, "o--" if fell else "o-", ms=3, color=colour[label],
                        label=label)
                if fell:
                    ax.plot(len(speeds), speeds[-1], "x", ms=8, color=colour[label])
        pm = "+" if sign > 0 else "-"
        ax.set(xlabel=f"step (the {kind} grows by {pm}{units[kind]} per step)", ylabel="walking speed [m/s]",
               title=f"Fig. 4 analogue: {kind} ramp {pm}" + (f" ({row})" if row else ""))
        ax.ticklabel_format(axis="y", useOffset=False)
        lo, hi = ax.get_ylim()
        if hi - lo < 0.01:  # one or two points: a readable span around them, not 1e-11 m/s
            mid = 0.5 * (lo + hi)
            ax.set_ylim(mid - 0.01, mid + 0.01)
        ax.grid(True, alpha=0.3)
    handles = {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab, h)
    if handles:
        axes[-1].legend(handles.values(), handles.keys(), fontsize="x-small", loc="upper left",
                        bbox_to_anchor=(1.02, 1.0), title="x: where it fell", title_fontsize="x-small")


def figure_contact(result, title: str, torque_limit: float | None = None, mu: float | None = None) -> Figure:
    """Torques, normal ground force and friction ratio of a walk against time (the physical
    world's limits drawn when given)."""
    fig, axes = _figure(3, 1, size=(9.0, 8.0), sharex=True)
    t = result.t
    for j in range(result.u.shape[1]):
        axes[0, 0].plot(t, result.u[:, j], lw=1.0, color=f"C{j + 1}", label=JOINT_NAMES[j + 1])
    if torque_limit is not None:
        for sgn in (1, -1):
            axes[0, 0].axhline(sgn * torque_limit, color="tab:red", ls="--", lw=1.0,
                               label=f"motor bound +-{torque_limit:g} N m" if sgn > 0 else None)
    axes[0, 0].set_ylabel("torque u [N m]")
    axes[0, 0].legend(loc="upper right", fontsize="x-small", ncol=3)
    F = result.F
    axes[1, 0].plot(t, F[:, 1], color="tab:green", lw=1.2, label=r"normal force $F_n$")
    axes[1, 0].axhline(0.0, color="k", lw=0.8)
    axes[1, 0].set_ylabel("normal force [N]")
    axes[1, 0].legend(loc="upper right", fontsize="small")
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.abs(F[:, 0] / F[:, 1])
    axes[2, 0].plot(t, ratio, color="tab:purple", lw=1.2, label=r"$|F_t / F_n|$")
    if mu is not None:
        axes[2, 0].axhline(mu, color="tab:red", ls="--", lw=1.0, label=fr"friction coefficient $\mu$ = {mu:g}")
    axes[2, 0].set_ylim(0.0, 1.2 * max(mu or 0.0, float(np.nanmax(np.where(np.isfinite(ratio), ratio, np.nan), initial=0.1))))
    axes[2, 0].set_ylabel("friction ratio [-]")
    axes[2, 0].set_xlabel("time t [s]")
    axes[2, 0].legend(loc="upper right", fontsize="small")
    for ax in axes[:, 0]:
        ax.grid(True, alpha=0.3)
    fig.suptitle(title)
    return fig


def figure_rate(curves: dict, continuous: dict, title: str) -> Figure:
    """s* against the control rate.

    Args:
        curves: ``{label: [(rate [Hz], s*), ...]}`` (sampled loops, one tick of delay).
        continuous: ``{label: s*}`` of the continuous loop, drawn as a dashed level of the same colour.
    """
    fig, axes = _figure(1, 1, size=(8.0, 4.6))
    ax = axes[0, 0]
    for k, (label, pts) in enumerate(curves.items()):
        pts = sorted(pts)
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", color=f"C{k}", label=label)
        if continuous.get(label) is not None:
            ax.axhline(continuous[label], color=f"C{k}", ls="--", lw=1.0, label=f"{label}: continuous loop")
    ax.set_xscale("log")
    ax.set(xlabel="control rate [Hz] (one tick of delay)", ylabel="s* (multiple of the Fig. 2 errors)", title=title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="x-small")
    return fig


def figure_ensemble_speeds(groups: dict, nominal: float, title: str) -> Figure:
    """The settled walking speeds of drawn robots, one box per design and loop.

    Args:
        groups: ``{label: speeds [m/s]}`` (the robots that walked and settled).
        nominal: the gait's speed [m/s] (a dashed line).
    """
    fig, axes = _figure(1, 1, size=(max(6.0, 1.3 * len(groups) + 2.0), 4.6))
    ax = axes[0, 0]
    labels = list(groups)
    data = [np.asarray(groups[k], dtype=float) for k in labels]
    shown = [i for i, d in enumerate(data) if d.size]
    if shown:
        ax.boxplot([data[i] for i in shown], positions=[i + 1 for i in shown], widths=0.5)
    ax.axhline(nominal, color="tab:red", ls="--", lw=1.0, label=f"the gait's speed {nominal:.3g} m/s")
    ax.set_xticks(range(1, len(labels) + 1))
    ax.set_xticklabels(labels, rotation=30, ha="right", fontsize="x-small")
    ax.set(ylabel="settled walking speed [m/s]", title=title)
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize="x-small")
    return fig


def figure_terrain_walks(walks: dict, robot, title: str) -> Figure:
    """Walks on terrains, one panel each: the terrain profile, the swing foot's path and each
    landing's foothold in the world's (x, z) plane, and where and why the walk fell.

    Args:
        walks: ``{label: SimulationResult}`` of walks with a terrain (``settings["terrain"]``).
        robot: the walks' robot (its geometry gives the swing foot and the footholds).
    """
    from .terrain import Terrain

    fig, axes = _figure(len(walks), 1, size=(9.0, 2.3 * len(walks) + 0.6))
    for ax, (label, res) in zip(axes[:, 0], walks.items()):
        T = Terrain.from_dict(res.settings["terrain"])
        foot = (np.array([f + robot.points(q)["swing_foot"] for f, q in zip(res.stance_foot, res.q)])
                if res.q.size else np.zeros((0, 2)))
        holds = np.array([s.stance_foot + robot.points(s.q_minus)["swing_foot"] for s in res.steps]).reshape(-1, 2)
        xs = np.r_[0.0, holds[:, 0], foot[:, 0]]
        segs = T.segments(float(xs.min()) - 0.3, float(xs.max()) + 0.3)
        px, pz = np.r_[segs[:, 0, 0], segs[-1, 1, 0]], np.r_[segs[:, 0, 1], segs[-1, 1, 1]]
        ax.fill_between(px, pz, pz.min() - 0.03, color="0.85")
        ax.plot(px, pz, color="0.3", lw=1.5, label=f"terrain: {T.name}")
        for k in np.unique(res.step):  # one path per step (the swing leg changes at each landing)
            sel = res.step == k
            ax.plot(foot[sel, 0], foot[sel, 1], color="tab:blue", lw=0.9, label="swing foot" if k == res.step[0] else None)
        if holds.size:
            ax.plot(holds[:, 0], holds[:, 1], "v", color="tab:green", ms=5, label="footholds (landings)")
        end = "walked all its steps" if not res.fell else f"fell: {res.fall_reason[:70]}"
        if res.fell and foot.size:
            ax.plot(foot[-1, 0], foot[-1, 1], "x", color="tab:red", ms=9, mew=2, label="fall")
        ax.set(ylabel="z [m]", title=f"{label}: {len(res.steps)} steps, {end}")
        ax.title.set_fontsize("small")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="x-small", loc="upper right", ncols=4)
        ax.set_ylim(pz.min() - 0.03, max(pz.max(), foot[:, 1].max() if foot.size else 0.0) + 0.06)
    axes[-1, 0].set_xlabel("world x [m]")
    fig.suptitle(title, fontsize="medium")
    return fig
