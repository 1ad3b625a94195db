"""MJX's constraint solver with a loop of known trip count (``SceneConfig.solver_loop="fixed"``).

MuJoCo MJX 3.17's ``solver.solve`` runs its CG / Newton iterations in a data-dependent
``lax.while_loop`` (stop after ``opt.iterations`` or once the cost's improvement or the gradient
is below ``opt.tolerance``). On a GPU, XLA copies such a loop's predicate to the host after every
iteration — a sync point that drains the stream — and the training loop's collection is
latency-bound (README, "Training-loop speed"). ``solve`` here is the same function with the loop
written as ``fori_loop(0, opt.iterations)`` whose body leaves the state unchanged once ``cond`` is
false: per environment exactly what the while loop computes (vmapped, a while loop also runs the
body for every env and keeps the finished ones by a select), with a trip count XLA knows. The
line search inside is already a fixed-length scan in MJX. ``tests/test_blocks.py`` checks the
two give the same trajectories; whether it is faster is for the GPU to say (``bench/mjx_latency.py
--solver-loop fixed``).

:func:`patched` swaps it in for the MJX calls traced inside the ``with`` block
(``envs_mjx.gripper.scene.GripperEnv.physics_step`` and ``physics_reset``); nothing changes outside it.
With it, a vmapped A2 training epoch on BlockStack has no data-dependent ``while`` left in its
jaxpr (MJX's loop: four, two in the steps of the collection and test rollouts, two in resets).
"""

import contextlib

import jax
import mujoco
from jax import numpy as jp
from mujoco.mjx._src import math
from mujoco.mjx._src import solver as mjx_solver
from mujoco.mjx._src.types import Data, DisableBit, Model, OptionJAX, SolverType

MJX_VERSION = "3.17.0"
"""the MJX whose ``solver.solve`` this copies (pyproject pins it)"""


def solve(m: Model, d: Data) -> Data:
    """``mujoco.mjx._src.solver.solve`` (MJX 3.17.0) with a fixed-trip-count, masked loop."""
    if not isinstance(m.opt._impl, OptionJAX):
        raise ValueError("solve requires JAX backend implementation.")
    S = mjx_solver

    def cond(ctx):
        improvement = S._rescale(m, d, ctx.prev_cost - ctx.cost)
        gradient = S._rescale(m, d, math.norm(ctx.grad))
        done = ctx.solver_niter >= m.opt.iterations
        done |= improvement < m.opt.tolerance
        done |= gradient < m.opt.tolerance
        return ~done

    def body(ctx):
        ctx = S._linesearch(m, d, ctx)
        prev_grad, prev_Mgrad = ctx.grad, ctx.Mgrad  # noqa: N806
        ctx = S._update_constraint(m, d, ctx)
        ctx = S._update_gradient(m, d, ctx)
        if m.opt.solver == SolverType.NEWTON:
            search = -ctx.Mgrad
        else:  # Polak-Ribière
            beta = jp.dot(ctx.grad, ctx.Mgrad - prev_Mgrad)
            beta = beta / jp.maximum(mujoco.mjMINVAL, jp.dot(prev_grad, prev_Mgrad))
            beta = jp.maximum(0, beta)
            search = -ctx.Mgrad + beta * ctx.search
        return ctx.replace(search=search, solver_niter=ctx.solver_niter + 1)

    def masked(_, ctx):
        go = cond(ctx)
        return jax.tree.map(lambda new, old: jp.where(go, new, old), body(ctx), ctx)

    qacc = d.qacc_smooth
    if not m.opt.disableflags & DisableBit.WARMSTART:
        warm = S.Context.create(m, d.replace(qacc=d.qacc_warmstart), grad=False)
        smth = S.Context.create(m, d.replace(qacc=d.qacc_smooth), grad=False)
        qacc = jp.where(warm.cost < smth.cost, d.qacc_warmstart, d.qacc_smooth)
    d = d.replace(qacc=qacc)

    ctx = S.Context.create(m, d)
    if m.opt.iterations == 1:
        ctx = body(ctx)
    else:
        ctx = jax.lax.fori_loop(0, m.opt.iterations, masked, ctx)
    return d.tree_replace({"qfrc_constraint": ctx.qfrc_constraint, "qacc": ctx.qacc,
                           "_impl.efc_force": ctx.efc_force})


@contextlib.contextmanager
def patched(enabled: bool = True):
    """While active (and ``enabled``), MJX calls :func:`solve` for its constraint solve."""
    if not enabled:
        yield
        return
    if mujoco.__version__ != MJX_VERSION:
        raise RuntimeError(f"solver_loop='fixed' copies MJX {MJX_VERSION}'s solver; this is "
                           f"mujoco {mujoco.__version__}: use solver_loop='while'")
    original = mjx_solver.solve
    mjx_solver.solve = solve
    try:
        yield
    finally:
        mjx_solver.solve = original
