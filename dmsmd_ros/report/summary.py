"""The report's ``summary.md`` (short, human) and ``summary.json`` (the same numbers, for tools)."""

from __future__ import annotations

import json
from pathlib import Path


def _fmt(v: object, spec: str = ".4g") -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        return format(v, spec)
    return str(v)


def _by_step(v: dict[str, object]) -> str:
    """The spread of the marginal bytes per agent over the message steps, where they differ (lost or
    delayed messages, async mode); nothing where every step sent the same."""
    span = v.get("bytes_per_agent_by_step")
    if not span or span[0] == span[1]:  # type: ignore[index]
        return ""
    lo, hi = span  # type: ignore[misc]
    return f" (by message step: {lo:.0f} to {hi:.0f})"


def _flags(v: dict[str, object]) -> str:
    flagged = v.get("flagged_agents")
    own = list(v.get("flagged_in_status") or [])  # type: ignore[call-overload]
    text = ("no agent flagged" if not flagged else f"**agents {', '.join(map(str, flagged))} do not fit their own "  # type: ignore[call-overload]
            "measurements**: folded or not converged") if flagged is not None else "not run"
    return text + (f"; flagged in their own status: {', '.join(map(str, own))}" if own else "")


def _network(v: dict[str, object]) -> str:
    p = float(v["network_fit_p"])  # type: ignore[arg-type]
    return (f"**the network does not fit its measurements** (p = {p:.2g}): a fold spread over many agents, or not "
            "converged") if v.get("network_fit_warning") else f"fits (p = {p:.2g})"


def markdown(values: dict[str, object], figures: list[Path]) -> str:
    v = values
    state = "complete" if v["complete"] else f"**incomplete** — {v['problem'] or 'no footer'}"
    roles = ", ".join(f"{k} {n}" for k, n in dict(v["messages_by_role"]).items())  # type: ignore[call-overload]
    lines = [
        f"# dmsmd run report: {Path(str(v['file'])).name}",
        "",
        "| | |",
        "|---|---|",
        f"| file | `{v['file']}` ({state}) |",
        f"| scenario | {v['scenario'] or '—'} ({v['agents']} agents, {_fmt(v['edges'])} edges) |",
        f"| algorithm | {v['algorithm']} |",
        f"| namespace / source | `{v['namespace']}` / {v['source'] or '—'} |",
        f"| steps recorded | {v['last_step']} (estimate steps: {v['step_mapping']}) |",
        f"| messages | {v['messages']} ({roles}) |",
        f"| duration | {_fmt(v['duration_s'], '.2f')} s |",
        f"| final error (mean over agents) | {_fmt(v['final_error'])} |",
        f"| centralized error (exact posterior; GVI for nonlinear models) | {_fmt(v['central_final_error'])} |",
        f"| gap to centralized | {_fmt(v['gap_to_central'], '.3e')} |",
        *([f"| batch MAP error (the best achievable) | {_fmt(v['map_final_error'])} |"]
          if v.get("map_final_error") is not None else []),
        f"| consensus gap (last step) | {_fmt(v['consensus_gap'], '.3e')} |",
        f"| bytes per agent per step | {_fmt(v['bytes_per_agent_step'], '.0f')}{_by_step(v)} |",
        *([f"| fold test (χ² of each agent's own residuals, p < 1e-3) | {_flags(v)} |"]
          if v.get("flagged_agents") is not None or v.get("flagged_in_status") else []),
        *([f"| network fit (χ² of every residual, p < 1e-3) | {_network(v)} |"]
          if v.get("network_fit_p") is not None else []),
        *([f"| marginals missed by the recorder | {v['missing_marginals_line']} |"]
          if v.get("missing_marginals_line") else []),
    ]
    if v["undecodable_messages"]:
        lines.append(f"| undecodable messages | {v['undecodable_messages']} |")
    notes = list(v["notes"])  # type: ignore[call-overload]
    if notes:
        lines += ["", "Notes:", ""] + [f"- {n}" for n in notes]
    lines += ["", "Figures:", ""] + [f"- ![{f.stem}]({f.name})" for f in figures]
    return "\n".join(lines) + "\n"


def write(out: Path, values: dict[str, object], figures: list[Path]) -> list[Path]:
    md = out / "summary.md"
    md.write_text(markdown(values, figures))
    js = out / "summary.json"
    js.write_text(json.dumps(values, indent=2, sort_keys=True) + "\n")
    return [md, js]
