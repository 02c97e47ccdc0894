"""Names the package makes up: a scenario's name from its graph, and file names from scenario names.

A generated name goes into file names (``results/<scenario>_<algorithm>_seed<k>.npz``), so it uses only
letters, digits, ``_``, ``-`` and ``.``: a colon or a comma in a file name breaks on some file systems
and tools (``circulant:1,2`` with 10 agents is ``circulant_1_2_n10``, not ``circulant:1,210``).
"""

from __future__ import annotations

import re

_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def safe_stem(text: str, fallback: str = "run") -> str:
    """``text`` with every run of characters other than letters, digits, ``_``, ``-`` and ``.`` replaced by
    one ``_`` (no leading ``.`` or ``_``, no trailing ``_``); ``fallback`` if nothing is left."""
    stem = _UNSAFE.sub("_", text).lstrip("._").rstrip("_")
    return stem or fallback


def scenario_name(graph: str, n: int) -> str:
    """The name of a scenario built from the graph spec ``graph`` with ``n`` agents: ``ring8``, and with an
    ``_n`` before the count where the graph's own name ends in a digit (``circulant_1_2_n10``)."""
    stem = safe_stem(graph, "graph")
    return f"{stem}_n{n}" if stem[-1].isdigit() else f"{stem}{n}"
