"""Communication and storage per agent, from the actual serialized wire messages.

For each graph and algorithm every agent is initialized and stepped once with the
per-agent step functions (exactly what the ROS nodes run); its outbox for the next
step is encoded with :func:`dmsmd_ros.ros.interfaces.wire.encode_message` — the CDR bytes that
go on the wire (``len`` = serialized size, equal to ``rclpy.serialization`` of the
same ``Float64MultiArray``) — and summed.  Floats stored per agent are the
algorithms' own ``stored_floats`` (symmetric information matrix + vector).
Message sizes do not depend on the step or on the values, so one step suffices.

Full-state DSMD at large n cannot be run here (n beliefs of (2n)^2 doubles; 32 GB at
n = 1000): above ``--full-direct-max`` agents its figures are computed from *one*
encoded message of one initialized agent (every DSMD message has the same size)
times each agent's degree; the table says which rows were computed so, and for the
sizes run both ways the two methods are compared.

Graphs: the six 8-agent benchmark graphs and random geometric graphs (mean degree 6).
Imports the ROS message packages (via the wire module) lazily.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..core import measurements as meas
from ..core.algorithms import ALGORITHMS, AgentContext
from ..core.graphs import BENCHMARK_GRAPHS
from ..core.scenario import Scenario, make_scenario
from ..core.simulation import agent_contexts, route

ALGS = ("marginal", "full", "gabp", "gabp_online", "cbp")
SIZES = (8, 16, 32, 64, 128, 256, 512, 1000)
COLUMNS = ("family", "graph", "n", "edges", "mean_degree", "algorithm", "method", "stored_floats_mean",
           "stored_floats_max", "floats_sent_mean", "bytes_mean", "bytes_max", "cdr_bytes_per_payload_byte",
           "bytes_vs_marginal", "stored_vs_marginal")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sizes", nargs="+", type=int, default=list(SIZES), help="random geometric graph sizes")
    p.add_argument("--graphs", nargs="+", default=list(BENCHMARK_GRAPHS), choices=list(BENCHMARK_GRAPHS))
    p.add_argument("--mean-degree", type=float, default=6.0)
    p.add_argument("--graph-seed", type=int, default=0)
    p.add_argument("--full-direct-max", type=int, default=128,
                   help="run DSMD agents directly up to this n; above, one encoded message x degree")


def _encoder() -> Callable[[Any, str], bytes]:
    from ..ros.interfaces.wire import encode_message  # ROS message packages: imported only here

    return encode_message


def direct(sc: Scenario, algorithm: str, encode: Callable[[Any, str], bytes]) -> dict[str, np.ndarray]:
    """Every agent stepped once; per agent: CDR bytes and floats of its next outbox, floats stored."""
    alg = ALGORITHMS[algorithm]
    opts = {"cbp_alpha": 0.8} if algorithm == "cbp" else {}
    ctxs = agent_contexts(sc, opts)
    inits = [alg.init(c) for c in ctxs]
    inboxes = route([o for _, o in inits], sc.n)
    z0 = meas.generate_step(sc, 0, 0)
    stepped = [alg.step(c, s, inboxes[i], meas.for_agent(sc, z0, i, 0))
               for i, (c, (s, _)) in enumerate(zip(ctxs, inits, strict=True))]
    return {
        "bytes": np.array([sum(len(encode(m, algorithm)) for m in out) for _, out in stepped]),
        "floats": np.array([sum(m.floats for m in out) for _, out in stepped]),
        "stored": np.array([alg.stored_floats(c, s) for c, (s, _) in zip(ctxs, stepped, strict=True)]),
    }


def full_from_one_message(sc: Scenario, encode: Callable[[Any, str], bytes]) -> dict[str, np.ndarray]:
    """DSMD figures from one initialized agent: every message is the whole belief over all n positions."""
    alg = ALGORITHMS["full"]
    ctx = AgentContext.from_scenario(sc, 0)
    state, out = alg.init(ctx)
    size, floats = len(encode(out[0], "full")), out[0].floats
    deg = np.array([len(nb) for nb in sc.neighbors])
    return {"bytes": deg * size, "floats": deg * floats, "stored": np.full(sc.n, alg.stored_floats(ctx, state))}


def _row(family: str, graph: str, sc: Scenario, algorithm: str, method: str, f: dict[str, np.ndarray]) -> dict:
    return {
        "family": family, "graph": graph, "n": sc.n, "edges": len(sc.edges),
        "mean_degree": 2 * len(sc.edges) / sc.n, "algorithm": algorithm, "method": method,
        "stored_floats_mean": float(f["stored"].mean()), "stored_floats_max": int(f["stored"].max()),
        "floats_sent_mean": float(f["floats"].mean()), "bytes_mean": float(f["bytes"].mean()),
        "bytes_max": int(f["bytes"].max()),
        "cdr_bytes_per_payload_byte": float(f["bytes"].sum() / (8 * f["floats"].sum())),
    }


def measure_graph(family: str, graph: str, sc: Scenario, full_direct_max: int,
                  encode: Callable[[Any, str], bytes]) -> tuple[list[dict], dict | None]:
    rows, check = [], None
    for a in ALGS:
        if a == "full" and sc.n > full_direct_max:
            rows.append(_row(family, graph, sc, a, "one message x degree", full_from_one_message(sc, encode)))
            continue
        f = direct(sc, a, encode)
        rows.append(_row(family, graph, sc, a, "all agents stepped", f))
        if a == "full":
            g = full_from_one_message(sc, encode)
            check = {"graph": graph, "n": sc.n, "identical": bool(np.array_equal(f["bytes"], g["bytes"])
                                                                   and np.array_equal(f["stored"], g["stored"]))}
    base = next(r for r in rows if r["algorithm"] == "marginal")
    for r in rows:
        r["bytes_vs_marginal"] = r["bytes_mean"] / base["bytes_mean"]
        r["stored_vs_marginal"] = r["stored_floats_mean"] / base["stored_floats_mean"]
    return rows, check


def run(ns: argparse.Namespace, out: Path, prov: dict[str, Any], log: Callable[[str], None]) -> list[Path]:
    from . import output, plots
    from .provenance import finish

    started = time.perf_counter()
    encode = _encoder()
    rows: list[dict] = []
    checks: list[dict] = []
    for g in ns.graphs:
        log(g)
        r, c = measure_graph("benchmark", g, make_scenario(g, 8), ns.full_direct_max, encode)
        rows += r
        checks += [c] if c else []
    for n in ns.sizes:
        log(f"geometric n={n}")
        sc = make_scenario("geometric", n, seed=ns.graph_seed, mean_degree=ns.mean_degree)
        r, c = measure_graph("geometric", f"geometric{n}", sc, ns.full_direct_max, encode)
        rows += r
        checks += [c] if c else []
    prov = finish(prov, time.perf_counter() - started)
    geo = [r for r in rows if r["family"] == "geometric"]
    series_b = {a: ([r["n"] for r in geo if r["algorithm"] == a], [r["bytes_mean"] for r in geo
                                                                   if r["algorithm"] == a]) for a in ALGS}
    series_s = {a: ([r["n"] for r in geo if r["algorithm"] == a], [r["stored_floats_mean"] for r in geo
                                                                   if r["algorithm"] == a]) for a in ALGS}
    files = [
        output.write_csv(out / "communication.csv", prov, rows, COLUMNS),
        output.write_json(out / "communication.json", prov, {"config": _cfg(ns), "rows": rows,
                                                            "full_method_checks": checks}),
        plots.loglog_figure(out / "communication.png", [
            ("CDR bytes sent per agent per step", "bytes / agent / step", series_b),
            ("floats stored per agent", "floats / agent", series_s)],
            prov, f"random geometric graphs, mean degree {ns.mean_degree:g} (DSMD above n={ns.full_direct_max}: "
                  "one encoded message x degree)"),
    ]
    files.append(output.write_markdown(out / "communication.md", "Communication and storage per agent", prov,
                                       _body(rows, checks, ns)))
    return files


def _cfg(ns: argparse.Namespace) -> dict[str, Any]:
    return {k: getattr(ns, k) for k in ("sizes", "graphs", "mean_degree", "graph_seed", "full_direct_max")}


def slope(rows: list[dict], algorithm: str, key: str) -> float:
    """Log-log slope of ``key`` vs n between the two largest geometric sizes."""
    pts = sorted((r["n"], r[key]) for r in rows if r["family"] == "geometric" and r["algorithm"] == algorithm)
    if len(pts) < 2:
        return float("nan")
    (n0, y0), (n1, y1) = pts[-2], pts[-1]
    return float(np.log(y1 / y0) / np.log(n1 / n0))


def _growth(rows: list[dict]) -> str:
    """Which algorithms' bytes per step grow with n (slope > 0.3) and which stay flat."""
    flat = [a for a in ALGS if abs(slope(rows, a, "bytes_mean")) <= 0.3]
    grow = [f"{a} (≈ n^{slope(rows, a, 'bytes_mean'):.1f})" for a in ALGS if slope(rows, a, "bytes_mean") > 0.3]
    return (f"Flat in n (set by the degree): {', '.join(flat) or 'none'}; growing: {', '.join(grow) or 'none'}.")


def _body(rows: list[dict], checks: list[dict], ns: argparse.Namespace) -> str:
    from .output import num, table

    def tab(family: str) -> str:
        keys = sorted({(r["n"], r["graph"]) for r in rows if r["family"] == family}, key=lambda k: (k[0], k[1]))
        if family == "benchmark":
            keys = [(8, g) for g in ns.graphs]
        header = ["graph", "n", "mean deg", *[f"{a} stored / bytes" for a in ALGS]]
        out = []
        for n, g in keys:
            rs = {r["algorithm"]: r for r in rows if r["graph"] == g and r["n"] == n}
            any_r = next(iter(rs.values()))
            cells = [f"{num(rs[a]['stored_floats_mean'])} / {num(rs[a]['bytes_mean'])}"
                     + (" *" if rs[a]["method"] != "all agents stepped" else "") for a in ALGS]
            out.append([g, str(n), num(any_r["mean_degree"]), *cells])
        return table(header, out)

    big = max((r["n"] for r in rows if r["family"] == "geometric"), default=None)
    lines = [
        "Per agent, mean over agents: **floats stored** (the algorithm's `stored_floats`: packed symmetric "
        "information matrix + information vector, plus BP's messages/factors) / **bytes sent per step** (sum of "
        "`len(wire.encode_message(m))` over the agent's outbox — serialized CDR of the `Float64MultiArray` "
        "marginal layout, header and 4-byte encapsulation included; DDS/RTPS packet overhead not included). "
        "`*` = DSMD computed from one encoded message × degree (not run: too large).",
        "",
        "Messages: DMSMD sends each neighbour j its marginal on S_ij = X_i ∩ X_j; DSMD its whole belief over all "
        "n positions; standard GaBP the joint Gaussian over (x_i, x_j) (its factor times the cavity, so the "
        "receiver can form the BP message without the measurements); GaBP online and circular BP the message "
        "m_ij(x_j) over x_j only.",
        "",
        "## The six 8-agent graphs",
        "",
        tab("benchmark"),
        "",
        f"## Random geometric graphs (mean degree ≈ {ns.mean_degree:g}, graph seed {ns.graph_seed})",
        "",
        tab("geometric"),
        "",
        "![bytes and storage vs n](communication.png)",
        "",
    ]
    if big is not None:
        at = {r["algorithm"]: r for r in rows if r["family"] == "geometric" and r["n"] == big}
        lines += [
            f"At n = {big}: " + "; ".join(
                f"{a} {num(at[a]['bytes_mean'])} B/step ({num(at[a]['bytes_vs_marginal'])} × DMSMD), "
                f"{num(at[a]['stored_floats_mean'])} floats stored" for a in ALGS) + ".",
            "",
            "Wire bytes per payload byte (8 × the floats of the Gaussians; the rest is the CDR header, the "
            "marginal layout's labels and header fields): " + "; ".join(
                f"{a} {num(at[a]['cdr_bytes_per_payload_byte'])}" for a in ALGS) + ".",
            "",
            "Log-log slope between the two largest sizes (bytes, storage): " + "; ".join(
                f"{a} {num(slope(rows, a, 'bytes_mean'), 2)}, {num(slope(rows, a, 'stored_floats_mean'), 2)}"
                for a in ALGS) + ". " + _growth(rows),
            "",
        ]
    if checks:
        ok = all(c["identical"] for c in checks)
        lines += [f"DSMD by both methods (stepped vs one message × degree) on {len(checks)} graphs: "
                  f"{'identical' if ok else 'DIFFERENT'} bytes and storage per agent.", ""]
    lines.append("Raw rows: `communication.csv` / `communication.json`.")
    return "\n".join(lines)
