"""Self-describing results files of a mapping run (NumPy ``.npz``; README, "Distributed mapping").

Everything needed to check the run without this package is stored as plain arrays: the
scenario as run (YAML), the walls, feature points and kernel, every robot's trajectory,
held weight ids, the sharing graph and its weights, every robot's training stream (in the
order it was used), verification, gap and edge sets, every estimator's mean and diagonal
information at every checkpoint (the dense information matrix for ``full_covariance``), the
score curves and the printed summary.  The entry ``manifest`` (JSON) describes each array.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from ..core.diagonal import DiagGaussian
from ..core.results import _triplets, load_results
from .data import MappingData
from .engine import KINDS, MapRun
from .scenario import dump_mapping_scenario

FORMAT = "dmsmd_mapping_results/1"


def _xyl(points) -> np.ndarray:
    return np.column_stack([points.xy, points.label])


def save_mapping_results(run: MapRun, data: MappingData, path: str | Path,
                         summary: dict[str, Any] | None = None) -> Path:
    sc = data.scenario
    lay = sc.layout
    k = lay.features.kernel
    man: dict[str, str] = {
        "format": f"format tag, {FORMAT!r}",
        "manifest": "this description (JSON)",
        "scenario_yaml": "the mapping scenario as run (YAML schema of the README)",
        "algorithm": "algorithm name", "seed": "data seed", "steps": "training steps T",
        "options_json": "estimation options that override the scenario's (JSON)",
        "summary_json": "final figures (JSON), as printed by the command",
        "walls": "(S, 4) wall segments x1, y1, x2, y2 (m)",
        "feature_points": "(M, 2) RBF centres x_s; weight id s < M is kernel s, id M is the bias",
        "kernel": "[gamma1, gamma2, cutoff]: k_s(x) = gamma1 exp(-gamma2 |x - x_s|^2), dropped below cutoff * gamma1",
        "xi": "probit constant: P(y = 1) = Phi(xi m / sqrt(1 + xi^2 s2)), m = phi^T mu, s2 = phi^T Sigma phi",
        "edges": "(E, 2) sharing graph: robots that share a kernel",
        "weights": "(K, 3) non-zero pooling weights A: row i, column j, A_ij",
        "gap_centers": "(n, 2) centre of each robot's gap disc (NaN: none); radius in the scenario (data.gap_radius)",
        "robot_K_trajectory": "(W, 2) robot K's waypoints",
        "robot_K_ids": "global weight ids robot K holds (sorted; the bias last)",
        "robot_K_training": "(N, 3) x, y, label of robot K's stream in the order used: step t uses rows "
                            "(t B + k) mod N, k < B",
        "robot_K_verification": "(V, 3) x, y, label of robot K's verification set",
        "robot_K_gap": "(G, 3) its verification points inside its gap disc",
        "robot_K_edge": "(H, 3) other robots' verification points behind walls at its support edge",
        "eval_steps": "(E,) steps at which the estimates were scored and kept",
        "estimator_K_ids": "weight ids of estimator K (robot K; the single centralized estimator is K = 0)",
        "estimator_K_means": "(E, k) mean after each checkpoint step",
        "estimator_K_info": "(E, k) diagonal information (full_covariance: (E, k, k) information matrices)",
        "estimator_K_eta": "full_covariance only: (E, k) information vectors (mean = info^-1 eta)",
        "curve_SET_l1": "(E, n) L1 = mean |y - P(y = 1 | x)| on each robot's SET (verification, gap, edge)",
        "curve_SET_nll": "(E, n) mean -log P(y | x)",
        "floats_stored": "(n,) floats each robot stores", "floats_sent": "(n,) floats each robot sends per step",
        "bytes_sent": "(n,) bytes each robot sends per step: its marginals' CDR sizes (msg_schemas/map_marginal.md)",
        "timings_json": "featurization, stepping and scoring seconds (JSON)",
    }
    arrays: dict[str, Any] = {
        "format": np.array(FORMAT), "manifest": np.array(json.dumps(man, indent=1)),
        "scenario_yaml": np.array(dump_mapping_scenario(sc)), "algorithm": np.array(run.algorithm),
        "seed": np.array(data.seed), "steps": np.array(run.steps), "options_json": np.array(json.dumps(run.options)),
        "summary_json": np.array(json.dumps(summary or {})), "walls": lay.floor.walls,
        "feature_points": lay.features.points, "kernel": np.array([k.gamma1, k.gamma2, k.cutoff]),
        "xi": np.array(run.contexts[0].xi), "edges": np.asarray(lay.edges, dtype=np.int64).reshape(-1, 2),
        "weights": _triplets(lay.weights),
        "gap_centers": np.array([rd.gap_center if rd.gap_center is not None else [np.nan, np.nan]
                                 for rd in data.robots]),
        "eval_steps": run.eval_steps, "floats_stored": run.floats_stored, "floats_sent": run.floats_sent,
        "bytes_sent": run.bytes_sent,
        "timings_json": np.array(json.dumps({"featurize_seconds": run.featurize_seconds,
                                             "step_seconds": run.step_seconds, "eval_seconds": run.eval_seconds})),
    }
    for r, rd in enumerate(data.robots):
        arrays[f"robot_{r}_trajectory"] = lay.trajectories[r].waypoints
        arrays[f"robot_{r}_ids"] = lay.holdings[r]
        for name, pts in (("training", rd.training), ("verification", rd.verification), ("gap", rd.gap),
                          ("edge", rd.edge)):
            arrays[f"robot_{r}_{name}"] = _xyl(pts)
    snaps = run.snapshots or [run.final]
    for e in range(len(run.final)):
        est = [s[e] for s in snaps]
        if isinstance(est[0], DiagGaussian):
            arrays[f"estimator_{e}_ids"] = est[0].ids
            arrays[f"estimator_{e}_means"] = np.stack([g.mean for g in est])
            arrays[f"estimator_{e}_info"] = np.stack([g.info for g in est])
        else:
            arrays[f"estimator_{e}_ids"] = np.asarray(est[0].var_ids, dtype=np.int64)
            arrays[f"estimator_{e}_eta"] = np.stack([g.eta for g in est])
            arrays[f"estimator_{e}_info"] = np.stack([g.info for g in est])
    if not run.snapshots:
        arrays["eval_steps"] = np.array([run.steps])
    for kind in KINDS:
        arrays[f"curve_{kind}_l1"] = run.curves[kind]["l1"]
        arrays[f"curve_{kind}_nll"] = run.curves[kind]["nll"]
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".part")
    with open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)
    tmp.replace(p)
    return p


def load_mapping_results(path: str | Path) -> dict[str, Any]:
    """The arrays of a mapping results file, after checking its format tag."""
    return load_results(path, FORMAT)
