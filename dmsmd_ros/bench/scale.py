"""Accuracy and honest covariance beyond the paper's 8 agents: the networks users have.

Cells: random geometric graphs of 20, 50 and 200 agents (mean degree 6, graph seed 0), the 5 x 4 and
10 x 10 grids, the 15-agent binary tree and the 30-agent ring; noise ``R = b I2`` for b in {1, 5};
10 measurement seeds per cell (one stream per seed, shared by every option); relative positions,
anchor agent 0, ``alpha_t = 1`` (so the centralized run is the exact posterior); T = 2000 steps,
read at T = 500 and T = 2000 (the first 500 steps of a run are the run of 500 steps).  The weak
prior has information 1e-6 (standard deviation 1 km, beyond every network's extent): the package's
default 1e-2 (10 m) at the origin contradicts positions 100 m away and biases the exact posterior
itself on the larger networks (its NEES on the 10 x 10 grid, b = 5, T = 300, is 30 to 44), which
would hide what the estimators do.

Per option and cell: the gap of the agents' means to the exact posterior mean (% of the exact
posterior's error) and over the causal floor's gap with one exchange per step
(:mod:`dmsmd_ros.core.causal`; the floors with k = 1, 2, 3 are reported too), the error at T and
averaged over steps 1..T over the exact posterior's and over the floor's, the NEES of the
non-anchor agents at T with its chi-square interval (and the share of steps 10..T whose seed-mean
NEES is above the interval), and — the sharper honesty test — every agent's own-position covariance
against the exact posterior's at every step from 10 on: the overconfidence ``kappa = lambda_max(P_exact,
P)`` (the smallest ``1 + eps`` with ``P >= P_exact / (1 + eps)``) and ``tr(P_exact) / tr(P)``, for the worst
agent and the agent mean.  Information matrices are data-independent here, so these come from one
seed exactly (no Monte Carlo).  ``covariance: causal`` changes only the covariance: its figures come
from the same runs (the belief's covariance times its inflation).

Everything runs on the vectorized engine, every seed of a cell in one engine (the information
matrices do not depend on the data: :class:`~dmsmd_ros.core.vectorized.MarginalEngine` with one
information vector per stream), options and cells in parallel (``--workers``).
"""

from __future__ import annotations

import argparse
import functools
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..core import measurements as meas
from ..core.algorithms import centralized
from ..core.causal import inflation
from ..core.pooling import PAPER
from ..core.scenario import Prior, Scenario, make_scenario
from ..core.vectorized import MarginalEngine
from ..core.weights import fastest_mixing
from .causal import causal_floor
from .scale_grid import CAUSAL_SUFFIX, FLOOR_ROUNDS, GRAPHS, OPTION_LABELS, OPTIONS, Config, Option


def add_arguments(p: argparse.ArgumentParser) -> None:
    c = Config()
    p.add_argument("--graphs", nargs="+", default=list(c.graphs), choices=list(GRAPHS))
    p.add_argument("--noises", nargs="+", type=float, default=list(c.noises), help="noise levels b (R = b I2)")
    p.add_argument("--seeds", type=int, default=c.seeds, help="measurement seeds 0..S-1 (default %(default)s)")
    p.add_argument("--steps", type=int, default=c.steps, help="T (default %(default)s)")
    p.add_argument("--reads", nargs="+", type=int, default=list(c.reads),
                   help="steps at which the tables read the runs (default %(default)s; each <= T)")
    p.add_argument("--options", nargs="+", default=list(c.options), choices=list(OPTION_LABELS))
    p.add_argument("--workers", type=int, default=c.workers, help="processes (default %(default)s)")
    p.add_argument("--prior-information", type=float, default=c.prior_information,
                   help="the weak prior's information (default %(default)s)")


def config_from(ns: argparse.Namespace) -> Config:
    reads = tuple(sorted({r for r in ns.reads if 0 < r <= ns.steps} | {ns.steps}))
    return Config(graphs=tuple(ns.graphs), noises=tuple(ns.noises), seeds=ns.seeds, steps=ns.steps, reads=reads,
                  options=tuple(ns.options), workers=ns.workers, prior_information=ns.prior_information)


# ---------------------------------------------------------------------------------------------
# one cell's scenario, the exact posterior, the engine's readings


def cell_scenario(graph: str, noise: float, graph_seed: int = 0, prior_information: float = 1e-6) -> Scenario:
    kind, n = GRAPHS[graph]
    return make_scenario(kind, n, noise=noise, seed=graph_seed, pooling=PAPER, name=graph,
                         prior=Prior(information=prior_information))


def exact_posterior(sc: Scenario, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The exact posterior (``alpha_t = 1``) at every data count: own means ``(S, T+1, n, d)`` of the
    streams ``z`` ``(S, T, E, d)`` and own covariances ``(T+1, n, d, d)``.  ``Lambda(t) = P0 + t J``: with
    ``W = P0^-1/2`` and ``W J W = U D U^T``, ``Lambda(t)^-1 = W U diag(1 / (1 + t D)) U^T W``."""
    n, d = sc.n, sc.d
    streams, steps = z.shape[0], z.shape[1]
    p0 = centralized.prior(sc)
    j_mat, _ = centralized.measurement_information(sc, np.zeros(z.shape[2:]), 1.0)
    w = 1.0 / np.sqrt(np.diag(p0.info))
    vals, vecs = np.linalg.eigh(w[:, None] * j_mat * w[None, :])
    wu = w[:, None] * vecs
    g = 1.0 / (1.0 + np.arange(steps + 1)[:, None] * np.clip(vals, 0.0, None)[None, :])  # (T+1, nd)
    e = sc.directed_edges
    pair = np.concatenate([e[:, :1] * d + np.arange(d), e[:, 1:] * d + np.arange(d)], axis=1)  # (E, 2d)
    scatter = sp.csr_matrix((np.ones(pair.size), (pair.ravel(), np.arange(pair.size))), shape=(n * d, pair.size))
    wz = np.einsum("eab,steb->stea", sc.noise_information, z)  # H^T W z on (x_i, x_j) is (-W z, W z)
    h = np.concatenate([-wz, wz], axis=-1).reshape(streams * steps, -1)
    etas = np.zeros((streams, steps + 1, n * d))
    etas[:, 0] = p0.eta
    etas[:, 1:] = p0.eta + np.cumsum((scatter @ h.T).T.reshape(streams, steps, n * d), axis=1)
    means = np.einsum("xk,tk,stk->stx", wu, g, etas @ wu, optimize=True).reshape(streams, steps + 1, n, d)
    blocks = wu.reshape(n, d, -1)
    covs = np.einsum("iak,tk,ibk->tiab", blocks, g, blocks, optimize=True)
    return means, covs


def run_option(sc: Scenario, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, int, float]:
    """One option on every stream ``z`` ``(S, T, E, d)`` at once (:class:`MarginalEngine` with S streams):
    own means ``(S, T+1, n, d)`` at every data count (read where the per-agent simulator reads), own
    covariances ``(T+1, n, d, d)`` (the same for every stream), the momentum fall-backs and the payload
    bytes per agent and step."""
    streams, steps = z.shape[0], z.shape[1]
    eng = MarginalEngine(sc, threads=1, streams=streams)
    n, d = sc.n, sc.d
    pooled = sc.pooling.estimate == "pooled"
    mus = np.zeros((streams, steps + 1, n, d))
    covs = np.zeros((steps + 1, n, d, d))

    def put(t: int) -> None:
        mu, covs[t] = eng.own_moments(True)
        mus[:, t] = mu.reshape(streams, n, d)

    if not pooled:
        put(0)
    for t in range(steps):
        for _ in range(eng.rounds):
            eng.combine()
        if pooled:
            put(t)
        eng.adapt(z[:, t] if streams > 1 else z[0, t], sc.alpha(t))
        if not pooled:
            put(t + 1)
    if pooled:
        for _ in range(eng.rounds):
            eng.combine()
        put(steps)
    return mus, covs, eng.momentum.fallbacks, 8.0 * float(eng.floats_per_agent.mean())


def option_scenario(sc: Scenario, option: Option, weights: dict[str, Any]) -> Scenario:
    out = sc.with_options(pooling=option.pooling)
    return out if option.weights == "metropolis" else out.with_weights(option.weights, weights[option.weights])


def _honesty(covs: np.ndarray, exact: np.ndarray, free: Sequence[int]) -> dict[str, np.ndarray]:
    """Per step: overconfidence ``kappa`` and ``tr(P_exact) / tr(P)`` of the worst agent and the agent mean,
    and ``tr(P) / tr(P_exact)`` (conservatism) of the agent mean and the most conservative agent."""
    p, q = covs[:, free], exact[:, free]
    kappa = _largest_eig(q, p)  # the smallest gamma with gamma P >= P_exact (< 1: conservative)
    tr = np.trace(q, axis1=-2, axis2=-1) / np.trace(p, axis1=-2, axis2=-1)
    return {"kappa_worst": kappa.max(axis=1), "kappa_mean": kappa.mean(axis=1),
            "trace_worst": tr.max(axis=1), "trace_mean": tr.mean(axis=1),
            "conservative_mean": (1.0 / tr).mean(axis=1), "conservative_worst": (1.0 / tr).max(axis=1)}


def _largest_eig(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``lambda_max(a, b)``: the largest generalized eigenvalue, ``(..., d, d)`` stacks."""
    c = np.linalg.cholesky(b)
    ci = np.linalg.inv(c)
    m = ci @ a @ np.swapaxes(ci, -1, -2)
    return np.linalg.eigvalsh(0.5 * (m + np.swapaxes(m, -1, -2)))[..., -1]


def _nees(mu: np.ndarray, covs: np.ndarray, truth: np.ndarray, free: Sequence[int]) -> np.ndarray:
    """``(T+1, len(free))`` NEES of every non-anchor agent's own position."""
    e = (mu - truth[None])[:, free]
    sol = np.linalg.solve(covs[:, free], e[..., None])[..., 0]
    return np.einsum("tna,tna->tn", e, sol)


# ---------------------------------------------------------------------------------------------
# tasks: a cell's floors (all seeds at once), a cell's seed (every option)


def _streams(sc: Scenario, seeds: int, steps: int) -> np.ndarray:
    return np.stack([meas.generate(sc, s, steps) for s in range(seeds)])


@functools.lru_cache(maxsize=1)
def _cell(graph: str, noise: float, seeds: int, steps: int, graph_seed: int,
          prior_information: float) -> tuple[Scenario, np.ndarray, np.ndarray, np.ndarray]:
    """One cell's scenario, streams and exact posterior, computed once per process for the cell's
    consecutive tasks (its floors and options share them; the arrays are read, never written)."""
    sc = cell_scenario(graph, noise, graph_seed, prior_information)
    z = _streams(sc, seeds, steps)
    exact_mu, exact_cov = exact_posterior(sc, z)
    for a in (z, exact_mu, exact_cov):
        a.flags.writeable = False
    return sc, z, exact_mu, exact_cov


def floor_task(args: tuple) -> dict[str, Any]:
    """The causal floor with k exchanges of one (graph, b): per seed the error and gap curves, the
    seed-mean NEES of its own covariance; for k = 1 the own covariances (the reference of
    ``covariance: causal``)."""
    graph, noise, seeds, steps, rounds, graph_seed, prior_information = args
    started = time.perf_counter()
    sc, z, exact_mu, exact_cov = _cell(graph, noise, seeds, steps, graph_seed, prior_information)
    mu, covs = causal_floor(sc, z, rounds)
    free = [i for i in range(sc.n) if i not in sc.anchors]
    truth = sc.positions
    out = {"graph": graph, "noise": noise, "rounds": rounds,
           "error": np.linalg.norm(mu - truth, axis=-1).mean(axis=-1),  # (S, T+1)
           "gap": np.linalg.norm(mu - exact_mu, axis=-1).mean(axis=-1),
           "nees": np.mean([_nees(mu[s], covs, truth, free).mean(axis=1) for s in range(seeds)], axis=0)}
    if rounds == 1:
        out["covariances"] = covs
        out["exact_nees"] = np.mean([_nees(exact_mu[s], exact_cov, truth, free).mean(axis=1) for s in range(seeds)],
                                    axis=0)
    out["seconds"] = time.perf_counter() - started
    return out


def option_task(args: tuple) -> dict[str, Any]:
    """One option on every seed of one (graph, b): per seed the error, gap and NEES curves; the honesty
    curves (data-independent) of the belief's covariance and, where the option has it, of the reading
    ``covariance: causal`` (``reference``: the causal floor's k = 1 covariances, its reference)."""
    graph, noise, label, seeds, steps, weights, reference, graph_seed, prior_information = args
    started = time.perf_counter()
    sc, z, exact_mu, exact_cov = _cell(graph, noise, seeds, steps, graph_seed, prior_information)
    free = [i for i in range(sc.n) if i not in sc.anchors]
    truth = sc.positions
    option = {o.label: o for o in OPTIONS}[label]
    mu, covs, fallbacks, payload = run_option(option_scenario(sc, option, weights), z)
    out: dict[str, Any] = {
        "graph": graph, "noise": noise, "option": label,
        "exact_error": np.linalg.norm(exact_mu - truth, axis=-1).mean(axis=-1),  # (S, T+1)
        "error": np.linalg.norm(mu - truth, axis=-1).mean(axis=-1),
        "gap": np.linalg.norm(mu - exact_mu, axis=-1).mean(axis=-1),
        "fallbacks": fallbacks, "bytes": payload,
    }
    nees = np.stack([_nees(mu[s], covs, truth, free) for s in range(seeds)])  # (S, T+1, free)
    out["nees"] = nees.mean(axis=2)
    out["honesty"] = _honesty(covs, exact_cov, free)
    if option.causal and reference is not None:
        gamma = inflation(covs, reference)  # (T+1, n): the reading's scale per agent and step
        out["nees_causal"] = (nees / gamma[None, :, free]).mean(axis=2)
        out["honesty_causal"] = _honesty(covs * gamma[..., None, None], exact_cov, free)
    out["seconds"] = time.perf_counter() - started
    return out


# ---------------------------------------------------------------------------------------------
# the run


def _map(fn: Callable, tasks: list, workers: int, progress: Callable[[str], None], what: str) -> list:
    from .workers import process_pool

    out = []
    if workers <= 1:
        for k, t in enumerate(tasks):
            out.append(fn(t))
            progress(f"{what} {k + 1}/{len(tasks)}")
        return out
    with process_pool(workers) as pool:
        for k, r in enumerate(pool.map(fn, tasks)):
            out.append(r)
            progress(f"{what} {k + 1}/{len(tasks)}")
    return out


def pooling_weights(cfg: Config, progress: Callable[[str], None]) -> dict[str, dict[str, Any]]:
    """Per graph the weight matrices the options ask for beyond Metropolis-Hastings (computed once)."""
    need = {OPTIONS[OPTION_LABELS.index(lab)].weights for lab in cfg.options} - {"metropolis"}
    out: dict[str, dict[str, Any]] = {}
    for g in cfg.graphs:
        sc = cell_scenario(g, 1.0, cfg.graph_seed, cfg.prior_information)
        out[g] = {}
        if "fastest" in need:
            t0 = time.perf_counter()
            out[g]["fastest"] = fastest_mixing(sc.n, sc.edges)
            progress(f"fastest-mixing weights of {g}: {time.perf_counter() - t0:.1f} s")
    return out


def run_cells(cfg: Config, progress: Callable[[str], None]) -> tuple[list[dict], list[dict], dict]:
    weights = pooling_weights(cfg, progress)
    floor_tasks = [(g, b, cfg.seeds, cfg.steps, k, cfg.graph_seed, cfg.prior_information)
                   for g in cfg.graphs for b in cfg.noises for k in FLOOR_ROUNDS]
    floors = _map(floor_task, floor_tasks, cfg.workers, progress, "floors")
    reference = {(f["graph"], f["noise"]): f.pop("covariances") for f in floors if f["rounds"] == 1}
    option_tasks = [(g, b, lab, cfg.seeds, cfg.steps, weights[g], reference[(g, b)], cfg.graph_seed,
                     cfg.prior_information)
                    for g in cfg.graphs for b in cfg.noises for lab in cfg.options]
    runs = _map(option_task, option_tasks, cfg.workers, progress, "runs")
    return floors, runs, weights


def run(ns: argparse.Namespace, out: Path, prov: dict[str, Any], log: Callable[[str], None]) -> list[Path]:
    from . import output, scale_report
    from .provenance import finish

    cfg = config_from(ns)
    started = time.perf_counter()
    floors, runs, _ = run_cells(cfg, log)
    cells = scale_report.aggregate(cfg, floors, runs)
    prov = finish(prov, time.perf_counter() - started)
    data = {"config": asdict(cfg), "options": [{"label": o.label, "options": o.pooling.to_dict(), "weights": o.weights,
                                                "covariance_causal_reading": o.causal} for o in OPTIONS
                                               if o.label in cfg.options],
            "cells": cells, "goals": scale_report.goals(cfg, cells), "seconds": scale_report.seconds(floors, runs)}
    files = [output.write_json(out / "scale.json", prov, data),
             output.write_csv(out / "scale.csv", prov, scale_report.raw_rows(cfg, floors, runs),
                              scale_report.RAW_COLUMNS)]
    files.append(output.write_markdown(out / "scale.md", "Accuracy and honest covariance beyond 8 agents", prov,
                                       scale_report.body(cfg, cells, data["goals"], data["seconds"], prov)))
    return files


__all__ = ["CAUSAL_SUFFIX", "GRAPHS", "OPTIONS", "Config", "Option", "cell_scenario", "exact_posterior",
           "floor_task", "option_task", "run", "run_option"]
