"""The report's crowded figures stay readable: Fig. 4's legends sit outside the axes, one colour per
design in a row; the basin maps' panel titles do not run into each other."""

from __future__ import annotations

import numpy as np
import pytest

from biped_oc.cli import main
from biped_oc.plotting import figure_basin_maps, figure_ramps

LONG = "Case 2, robot objective (QP, time phase; drawn robots in a sampled loop) (physical world)"


def _ramp_curves(n: int) -> dict:
    rng = np.random.default_rng(0)
    curves = {}
    for kind in ("force", "slope"):
        for sign in (1, -1):
            curves[("physical", kind, sign)] = [(f"design {i}", list(0.6 + 0.01 * rng.normal(size=5)), i % 3 == 0)
                                                for i in range(n) if not (kind == "slope" and i == 1)]
    return curves


@pytest.mark.parametrize("n", [2, 12])
def test_fig4_has_one_legend_per_row_outside_its_axes(n):
    fig = figure_ramps(_ramp_curves(n), {"force": "0.5 N", "slope": "1 deg"}, rows=("physical",))
    fig.canvas.draw()
    axes = fig.axes
    legends = [ax.get_legend() for ax in axes if ax.get_legend() is not None]
    assert len(legends) == 1 and legends[0] is axes[-1].get_legend()
    assert len(legends[0].get_texts()) == n  # every design once, though one is missing from a panel
    r = fig.canvas.get_renderer()
    assert legends[0].get_window_extent(r).x0 >= max(ax.get_window_extent(r).x1 for ax in axes) - 1
    colours = {}
    for ax in axes:
        for line in ax.get_lines():
            if not line.get_label().startswith("_"):
                colours.setdefault(line.get_label(), set()).add(str(line.get_color()))
    assert all(len(c) == 1 for c in colours.values()), colours
    assert len({next(iter(c)) for c in colours.values()}) == n  # and no two designs share one


def test_basin_map_titles_do_not_overlap():
    a, b = np.linspace(0, 3.5, 8), np.linspace(-0.06, 0.06, 7)
    maps = {LONG.replace("Case 2", f"Case {i}"): np.ones((7, 8)) for i in range(4)}
    fig = figure_basin_maps(a, b, maps)
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    boxes = [ax.title.get_window_extent(r) for ax in fig.axes]
    for left, right in zip(boxes, boxes[1:]):
        assert left.x1 < right.x0, "two panel titles run into each other"
    assert "8 x 7 grid" in fig.get_suptitle()


def test_reproduce_refuses_a_basin_grid_of_one(capsys, tmp_path):
    assert main(["reproduce", "--quick", "--basin-grid", "1", "--out", str(tmp_path)]) == 2
    assert "--basin-grid must be at least 2" in capsys.readouterr().err
