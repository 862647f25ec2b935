# %% [markdown]
# # Tutorial: your own output function
#
# The controller of the paper imposes linear dynamics on four *outputs* `y` of the robot's
# state and the gait's phase (eq. 5-6). This library takes any output that implements the
# `OutputFunction` protocol: its derivatives up to the relative degree and their partial
# Jacobians. In this tutorial you write one by hand, walk it, compute its monodromy matrix,
# compare it with a shipped design, tune it briefly and play the walk back in a browser.
#
# This file is an executable script in the "percent" cell format (`# %%` cells, as jupytext
# reads them): run it with `python docs/tutorial/own_output.py`, or open it as a notebook
# with jupytext. The test suite runs it (`tests/test_tutorial.py`) and the documentation's page is
# made from it at every build, so the page is what the script does. It writes its files into
# the folder named by the environment variable `BIPED_OC_TUTORIAL_OUT` (default
# `tutorial_out/`).

# %%
import os
import time
from pathlib import Path

import numpy as np

from biped_oc import Controller, Gait, load_robot, monodromy, simulate
from biped_oc.outputs import OutputFunction, OutputJacobian
from biped_oc.studies import E_Q, E_V

OUT = Path(os.environ.get("BIPED_OC_TUTORIAL_OUT", "tutorial_out"))
OUT.mkdir(parents=True, exist_ok=True)
started = time.perf_counter()
robot = load_robot("paper")  # the paper's robot (Table I)
gait = Gait.default(robot)  # the shipped exact periodic orbit
print(robot, f"T = {gait.T:.4f} s")

# %% [markdown]
# ## 1. An output with a velocity term
#
# The output below tracks the absolute angles (from the vertical) of the stance thigh, the
# torso, the swing thigh and the swing shin. The absolute angle of link `i` is
# `q[0] + ... + q[i]`, so the four rows are `A = tril(ones(5, 5))[1:]`. To the position error
# it adds the velocity error, row `i` weighted by `k[i]` [s], which makes it an output of
# relative degree 1, a *nonholonomic* virtual constraint as in the paper's Case 2:
#
# `y = A (q - q_d) + K A (dq - dq_d)`,  `dy/dt = A (dq - dq_d) + K A (ddq - ddq_d)`,  `K = diag(k)`.
#
# The Jacobians with respect to the phase `rho` come from the gait's derivatives (the
# reference carries `q_d, dq_d, ddq_d, dddq_d` as `ref.q, ref.v, ref.a, ref.j`).


# %%
class LeanAndSwing(OutputFunction):
    """y = A e + diag(k) A de/dt with e = q - q_d, A the absolute angles of links 1-4, (4,) [rad]."""

    relative_degree = 1
    A = np.tril(np.ones((5, 5)))[1:]  # (4, 5)

    def __init__(self, k=0.05):
        self.k = np.broadcast_to(np.asarray(k, dtype=float), (4,))[:, None]  # (4, 1) [s]: k * A scales the rows

    def derivatives(self, ref, q, v, a):
        A, k = self.A, self.k
        return [A @ (q - ref.q) + k * A @ (v - ref.v), A @ (v - ref.v) + k * A @ (a - ref.a)]

    def jacobians(self, ref, q, v, a):
        A, k, Z = self.A, self.k, np.zeros((4, 5))
        return [OutputJacobian(rho=-A @ ref.v - k * A @ ref.a, q=A, v=k * A, a=Z),
                OutputJacobian(rho=-A @ ref.a - k * A @ ref.j, q=Z, v=A, a=k * A)]


# %% [markdown]
# Hand-written Jacobians deserve a check against finite differences; the package's
# `biped_oc.numdiff.jacobian` does central differences.

# %%
from biped_oc.numdiff import jacobian
from biped_oc.outputs import Reference

out = LeanAndSwing(k=0.05)
rng = np.random.default_rng(0)
ref = Reference(0.2, *gait.evaluate(0.2, order=3))
q, v, a = ref.q + 0.05 * rng.normal(size=5), ref.v + 0.2 * rng.normal(size=5), rng.normal(size=5)
J = out.jacobians(ref, q, v, a)
for k_der in range(2):
    fd_q = jacobian(lambda x: out.derivatives(ref, x, v, a)[k_der], q)
    fd_v = jacobian(lambda x: out.derivatives(ref, q, x, a)[k_der], v)
    fd_a = jacobian(lambda x: out.derivatives(ref, q, v, x)[k_der], a)
    err = max(np.abs(J[k_der].q - fd_q).max(), np.abs(J[k_der].v - fd_v).max(), np.abs(J[k_der].a - fd_a).max())
    print(f"y^({k_der}): Jacobians against finite differences: {err:.1e}")
    assert err < 1e-6

# %% [markdown]
# ## 2. Walk it
#
# `Controller` builds the input-output linearizing law of eq. (7)-(15) on any output
# function; with relative degree 1 it imposes `dy/dt = -K_p y`. The walk starts from a
# quarter of the paper's Fig. 2 initial errors, in the *ideal* world (the paper's: stance
# foot glued, unlimited torque) and the *continuous* loop on the exact model (the defaults).

# %%
ctrl = Controller(robot, gait, LeanAndSwing(k=0.05), Kp=30.0)
q0, v0, _ = gait.evaluate(0.0)
res = simulate(ctrl, q0 + 0.25 * E_Q, v0 + 0.25 * E_V, steps=4)
print("fell:", res.fell, res.fall_reason or "")
for s in res.steps:
    print(f"step {s.index}: {s.duration:.3f} s, {s.step_length:.3f} m, {s.speed:.3f} m/s, peak |u| {s.peak_torque:.1f} N m")
assert not res.fell

# %% [markdown]
# ## 3. Its monodromy matrix
#
# `monodromy` integrates the variational equations of the closed loop along the gait and
# applies the impact's saltation jump (eq. 21). `lambda_s`, the largest modulus of the
# step-to-step map, is the paper's stability measure: the orbit is stable when it is below 1
# (with the criterion's A1-A3).

# %%
mine = monodromy(ctrl)
print(f"lambda_s = {mine.lambda_s:.4f}, stable: {mine.stable}")
print("step-map eigenvalue moduli:", np.round(np.sort(np.abs(mine.step_eigenvalues))[::-1][:6], 4))

# %% [markdown]
# ## 4. Beside a shipped design
#
# The shipped designs of the paper's robot are in `biped_oc/data/designs/paper.json`.
# `Controller.from_design(robot, gait, 2, "paper")` is the paper's own Case 2 controller
# (IO law, `K_p = 40000`, the outputs the paper objective found). Both numbers are
# ideal-world monodromies.

# %%
paper = Controller.from_design(robot, gait, 2, "paper")
print(f"this output: lambda_s = {mine.lambda_s:.4f}; shipped 'paper' Case 2 design: {monodromy(paper).lambda_s:.4f}")

# %% [markdown]
# ## 5. Tune it briefly
#
# The library's `biped_oc.optimization` searches the paper's linear outputs (eq. 6) with
# CMA-ES. A user's output has its own parameters: here the four velocity weights `k` are
# tuned with `lambda_s` as the objective (the paper's), by scipy's Nelder-Mead on a budget
# of 40 monodromies (a second or two).

# %%
from scipy.optimize import minimize


def objective(k):
    return monodromy(Controller(robot, gait, LeanAndSwing(k=k), Kp=30.0)).lambda_s


best = minimize(objective, x0=np.full(4, 0.05), method="Nelder-Mead", options={"maxfev": 40})
k_best = best.x
print(f"{best.nfev} monodromies: k = {np.round(k_best, 4)} s, lambda_s {mine.lambda_s:.4f} -> {best.fun:.4f}")
assert best.fun <= mine.lambda_s

# %% [markdown]
# ## 6. Play it back in the browser
#
# `biped_oc.viz` (not imported by `import biped_oc`) draws the robot with meshcat.
# `export_html` writes one self-contained HTML file of the walk that any browser plays
# offline; `ghost=True` adds the desired gait as a transparent robot. (For a live viewer:
# `viz.Player()`, or `biped-oc animate walk.npz` on a walk saved with `res.save`.)

# %%
from biped_oc import viz

tuned = Controller(robot, gait, LeanAndSwing(k=k_best), Kp=30.0)
walk = simulate(tuned, q0 + 0.25 * E_Q, v0 + 0.25 * E_V, steps=4)
page = viz.export_html(walk, OUT / "own_output.html", robot=robot, gait=gait, ghost=True)
print(f"wrote {page} ({Path(page).stat().st_size / 1e6:.1f} MB); the tutorial took {time.perf_counter() - started:.0f} s")
