"""Self-describing results files of the batch simulator (NumPy ``.npz``; README, "Results files").

Everything needed to recompute the exact posterior without this package is
stored as plain arrays: the scenario as run (edges, weights, true positions,
anchors, noise covariances, prior, per-step step sizes), every measurement, and
every estimator's mean and information matrix after every step.  The entry
``manifest`` (JSON) describes each array; ``scenario_yaml`` repeats the scenario
in the YAML schema.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from .algorithms import centralized
from .scenario import dump_scenario
from .simulation import SimulationResult

FORMAT = "dmsmd_results/1"


def _manifest(result: SimulationResult) -> dict[str, str]:
    m = {
        "format": "format tag, 'dmsmd_results/1'",
        "manifest": "this description (JSON)",
        "scenario_yaml": "the scenario as run, in the scenario YAML schema",
        "algorithm": "algorithm name",
        "seed": "measurement seed",
        "steps": "number of steps T",
        "options_json": "algorithm options (JSON)",
        "summary_json": "final figures (JSON), as printed by the command",
        "positions": "(n, d) true positions",
        "edges": "(E_u, 2) undirected communication edges i < j",
        "weights": "(K, 3) the non-zero entries of the doubly-stochastic pooling weights A: row i, column j, A_ij",
        "anchors": "(a,) anchor agent ids (their known position is their true position)",
        "prior": "[lambda0, anchor_information]: weak information on every position, strong on anchors",
        "prior_mean": "(n, d) the prior's mean of every position as run (the weak prior's, resolved from "
                      "prior.mean; an anchor's: its known position)",
        "prior_information": "(n,) the prior's information of every position as run (times I_d): lambda0, a "
                             "resolved initialization's per-variable value, anchor_information for an anchor",
        "directed_edges": "(E, 2) (observer i, target j) of each measurement column",
        "noise_cov": "(E, M, M) measurement noise covariance R_ij per directed edge (its model's m x m block)",
        "models": "(E,) measurement model of each directed edge (relative, range, bearing, range_bearing)",
        "step_sizes": "(T,) alpha_t used by the update from step t to t+1",
        "measurements": "(T, E, M) z_ij at each step (relative: x_j - x_i + v; range, bearing: see models), "
                        "v ~ N(0, R_ij)",
        "floats_sent": "(T, n) floats each agent sent at each step",
        "bytes_sent": "(T, n) bytes each agent sent at each step: the CDR sizes of its messages (msg_schemas/)",
        "stored_floats": "(n,) floats each agent stores at the end",
    }
    tr = result.trace
    if tr.means is not None:
        m["estimator_K_var_ids"] = ("variables held by estimator K: agent K in a distributed run; the one estimator "
                                    "0 of a centralized run is the centralized oracle")
        m["estimator_K_means"] = "(T+1, len(var_ids), d) mean after each step (index 0: the prior)"
        m["estimator_K_info"] = "(T+1, D, D) information matrix after each step, D = d * len(var_ids)"
    if tr.own_means is not None:
        m["own_means"] = "(T+1, n, d) each agent's mean of its own position"
        m["own_covs"] = "(T+1, n, d, d) each agent's covariance of its own position"
    return m


def save_results(result: SimulationResult, path: str | Path, summary: dict[str, Any] | None = None) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    sc = result.scenario
    joint = centralized.prior(sc)  # the prior the exact posterior starts from: diagonal, d x d blocks
    prior_information = np.diag(joint.info)[:: sc.d].copy()
    prior_mean = (joint.eta / np.diag(joint.info)).reshape(sc.n, sc.d)
    arrays: dict[str, Any] = {
        "format": np.array(FORMAT),
        "manifest": np.array(json.dumps(_manifest(result), indent=1)),
        "scenario_yaml": np.array(dump_scenario(sc)),
        "algorithm": np.array(result.algorithm),
        "seed": np.array(result.seed),
        "steps": np.array(result.steps),
        "options_json": np.array(json.dumps(result.options)),
        "summary_json": np.array(json.dumps(summary or {})),
        "positions": sc.positions,
        "edges": np.asarray(sc.edges, dtype=np.int64).reshape(-1, 2),
        "weights": _triplets(sc.weights),
        "anchors": np.asarray(sc.anchors, dtype=np.int64),
        "prior": np.array([sc.prior.information, sc.prior.anchor_information]),
        "prior_mean": prior_mean,
        "prior_information": prior_information,
        "directed_edges": sc.directed_edges,
        "noise_cov": sc.noise_cov,
        "models": np.array(sc.models, dtype=str),
        "step_sizes": np.array([sc.alpha(t) for t in range(result.steps)]),
        "measurements": result.measurements,
        "floats_sent": result.floats_sent,
        "bytes_sent": result.bytes_sent if result.bytes_sent is not None else np.zeros_like(result.floats_sent),
        "stored_floats": result.stored_floats,
    }
    tr = result.trace
    if tr.means is not None and tr.infos is not None:
        for k, v in enumerate(tr.var_ids):
            arrays[f"estimator_{k}_var_ids"] = np.asarray(v, dtype=np.int64)
            arrays[f"estimator_{k}_means"] = tr.means[k]
            arrays[f"estimator_{k}_info"] = tr.infos[k]
    if tr.own_means is not None:
        arrays["own_means"] = tr.own_means
        arrays["own_covs"] = tr.own_covs
    tmp = p.with_name(p.name + ".part")
    with open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)
    tmp.replace(p)
    return p


def _triplets(a) -> np.ndarray:
    coo = a.tocoo()
    return np.stack([coo.row.astype(float), coo.col.astype(float), coo.data], axis=1)


class ResultsFileError(ValueError):
    """A results file is missing, truncated or not a dmsmd results file."""


def load_results(path: str | Path, fmt: str = FORMAT) -> dict[str, Any]:
    """The arrays of a results file, after checking its format tag (``fmt``)."""
    try:
        with np.load(Path(path), allow_pickle=False) as data:
            out = {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise ResultsFileError(f"{path}: no such file") from None
    except (OSError, ValueError, EOFError) as exc:
        raise ResultsFileError(f"{path}: not a readable .npz results file ({exc})") from None
    if str(out.get("format", "")) != fmt:
        raise ResultsFileError(f"{path}: not a {fmt} file")
    return out
