"""The candidate pipeline step by step in NumPy, as a test's reference for the fused C++ stages
(`_core.solve_candidates`, `Polisher.candidates`, the `Solver`'s one call): polish, the rescue of failing targets
(refinement, then uniform restarts, in chunks), the selection of the most accurate in-spec candidate and its
final polish. Every DLS step is the C++ `Polisher`'s; only the bookkeeping is here, written independently of
pipeline.cpp, so a fault in the fused bookkeeping shows up as a difference."""
from __future__ import annotations

import numpy as np


def most_accurate(score: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Column per row of `score (B,S)`: the lowest score among `ok` candidates, else the lowest overall."""
    return np.argmin(np.where(ok, score, score + 1e12), axis=1)


def refine(solver, theta, ep, eo, Tc, rng) -> None:
    """The rescue of targets that no seed reached (in place, on `(B,S,...)` arrays): more DLS on their best few
    seeds, then uniform restarts for those still failing; in chunks, nearest to spec first, the next chunk only
    while the last one paid (`SolverOptions.restart_targets`, `restart_share`, `restart_yield`)."""
    opt, pol = solver.options, solver.polisher
    failing = np.flatnonzero(~pol.in_spec(ep, eo).any(axis=1))
    if not failing.size:
        return
    best = pol.score(ep[failing], eo[failing]).min(axis=1)
    order = failing[np.argsort(best, kind="stable")]
    cap = max(1, opt.restart_targets, int(np.ceil(opt.restart_share * theta.shape[0])))
    for lo in range(0, order.size, cap):
        chunk = np.sort(order[lo:lo + cap])
        _refine(solver, theta, ep, eo, Tc, chunk)
        still = chunk[~pol.in_spec(ep[chunk], eo[chunk]).any(axis=1)]
        if opt.restarts > 0 and still.size:
            _restart(solver, theta, ep, eo, Tc, rng, still)
        if pol.in_spec(ep[chunk], eo[chunk]).any(axis=1).sum() < opt.restart_yield * chunk.size:
            break


def _refine(solver, theta, ep, eo, Tc, failing) -> None:
    """`refine_steps` more DLS steps on the best `refine_candidates` seeds of the targets `failing` (in place)."""
    opt, pol = solver.options, solver.polisher
    if opt.refine_steps <= 0 or not failing.size:
        return
    k = min(opt.refine_candidates, theta.shape[1])
    rows = np.repeat(failing, k)
    cols = np.argsort(pol.score(ep[failing], eo[failing]), axis=1)[:, :k].ravel()
    th, e_p, e_o = pol(theta[rows, cols], Tc[rows], opt.refine_steps)
    theta[rows, cols], ep[rows, cols], eo[rows, cols] = th, e_p, e_o


def _restart(solver, theta, ep, eo, Tc, rng, failing) -> None:
    """Up to `restart_rounds` rounds of uniform restarts on the targets `failing` (in place); the best S of the
    candidates and the starts are kept."""
    opt, pol = solver.options, solver.polisher
    for _ in range(opt.restart_rounds if opt.restarts > 0 else 0):
        if not failing.size:
            break
        k, S = opt.restarts, theta.shape[1]
        starts = solver.uniform(Tc[failing], k, rng).reshape(-1, solver.chain.n)
        th, e_p, e_o = pol(starts, Tc[np.repeat(failing, k)], opt.restart_steps)
        th, e_p, e_o = th.reshape(failing.size, k, -1), e_p.reshape(failing.size, k), e_o.reshape(failing.size, k)
        pool_th = np.concatenate([theta[failing], th], axis=1)
        pool_ep, pool_eo = np.concatenate([ep[failing], e_p], axis=1), np.concatenate([eo[failing], e_o], axis=1)
        keep = np.sort(np.argsort(pol.score(pool_ep, pool_eo), axis=1, kind="stable")[:, :S], axis=1)
        r = np.arange(failing.size)[:, None]
        theta[failing], ep[failing], eo[failing] = pool_th[r, keep], pool_ep[r, keep], pool_eo[r, keep]
        failing = failing[~pol.in_spec(ep[failing], eo[failing]).any(axis=1)]


def select(solver, theta, ep, eo, ok, Tc, polish_steps):
    """The most accurate in-spec candidate per target, then `final_steps` DLS steps kept where they improve it (a
    best effort far from spec, out of it by a score over 10, at most 5): (theta (B,n), position errors,
    orientation errors, converged)."""
    pol, B = solver.polisher, theta.shape[0]
    pick = most_accurate(pol.score(ep, eo), ok)
    r = np.arange(B)
    th, e_p, e_o, k = theta[r, pick], ep[r, pick], eo[r, pick], ok[r, pick]
    if polish_steps > 0 and solver.options.final_steps > 0:
        steps = np.full(B, solver.options.final_steps)
        steps[~k & (pol.score(e_p, e_o) > 10.0)] = min(solver.options.final_steps, 5)
        th2, ep2, eo2 = th.copy(), e_p.copy(), e_o.copy()
        for s in np.unique(steps):
            m = steps == s
            th2[m], ep2[m], eo2[m] = pol(th[m], Tc[m], int(s), early_stop=False)
        spec = pol.in_spec(ep2, eo2)
        better = (pol.score(ep2, eo2) < pol.score(e_p, e_o)) & (spec | ~k)
        th[better], e_p[better], e_o[better], k[better] = th2[better], ep2[better], eo2[better], spec[better]
    return th, e_p, e_o, k
